"""``gsq vehicle``: the simulated vehicle on its MAVLink endpoints, in real time or lockstep.

Real time (default)
    Simulated time follows the wall clock (monotonic). Each loop iteration advances the
    simulation to "now", stopping at every step where a stream is due to send it with the
    state of that instant, then reads and handles what arrived, then does the wall-clock chores
    (HEARTBEAT at 1 Hz, delayed packets, STATUSTEXT). If the process falls more than 0.25 s
    behind (a stall), simulated time slips instead of racing to catch up (``slips``).
Lockstep (``--lockstep``)
    Simulated time starts at 0 and stands still. Every *accepted* SET_ATTITUDE_TARGET (one that
    passes the checks of :mod:`sim.vehicle.setpoints` and targets us) advances it by exactly
    ``lockstep_period`` (the plant integrates period * plant_rate steps), then the vehicle sends,
    on every link, the streams due at the new time in :data:`sim.vehicle.streams.ORDER`
    (LOCAL_POSITION_NED before ATTITUDE) and always exactly one ATTITUDE last: the tick. A
    rejected setpoint advances nothing and gets no tick. The state messages of a tick
    (LOCAL_POSITION_NED, ODOMETRY, ATTITUDE_QUATERNION, ATTITUDE) go out in one UDP datagram
    (``bundle_datagrams = "auto"``), so a client that reads what is available always sees the
    whole state of a tick (no race between position and attitude). HEARTBEAT runs on the wall clock at
    1 Hz; while no setpoint arrived for a second (and at start) the vehicle re-sends its
    current LOCAL_POSITION_NED and ATTITUDE (same values, same time stamps) once a wall-clock
    second, so a late client gets a first sample.
    Setpoint-stream rules (OFFBOARD freshness, COM_OF_LOSS_T, GUID_TIMEOUT) use the wall clock
    in lockstep. When the vehicle is armed and no setpoint came for that timeout, simulated
    time *free-runs* at wall-clock rate (like real-time mode) so the failsafe can hold, land
    and disarm; free-running ends when a setpoint arrives (lockstep resumes) or the vehicle is
    disarmed (time stands still again).

Messages handled: HEARTBEAT (peer discovery), SET_ATTITUDE_TARGET, COMMAND_LONG and
COMMAND_INT (ARM_DISARM 400, DO_SET_MODE 176, NAV_LAND 21, NAV_RETURN_TO_LAUNCH 20,
SET_MESSAGE_INTERVAL 511, GET_MESSAGE_INTERVAL 510, REQUEST_MESSAGE 512,
REQUEST_AUTOPILOT_CAPABILITIES 520, GET_HOME_POSITION 410; any other command, e.g.
REQUEST_PROTOCOL_VERSION 519 (pymavlink's common dialect has no PROTOCOL_VERSION), is
answered MAV_RESULT_UNSUPPORTED), SET_MODE, PARAM_REQUEST_LIST,
PARAM_REQUEST_READ, PARAM_SET, MISSION_REQUEST_LIST (answered with an empty mission),
TIMESYNC. Every COMMAND_LONG / COMMAND_INT addressed to us gets a COMMAND_ACK.

Addressing: a message with a target_system must target our system id (SET_ATTITUDE_TARGET:
exactly; commands, parameters and modes: ours or 0 = broadcast) and component 0 or 1, else it
is ignored and counted ``wrong_target``. With ``gcs_sysids`` set, untargeted messages from
other system ids are ignored (``foreign_sysid``). A message claiming our own system and
component id is counted ``own_sysid``.
"""
from __future__ import annotations

import json
import math
import os
import select
import signal
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from .config import STREAM_NAMES, VehicleConfig
from .core import Vehicle
from .faults import Faults
from .link import Link
from .streams import MIN_INTERVAL_US, STATE_GROUP, StreamScheduler

__all__ = ["VehicleServer", "run"]

M = mavlink
COMPID = M.MAV_COMP_ID_AUTOPILOT1
FORCE_MAGIC = 21196
_STREAM_IDS = {getattr(M, f"MAVLINK_MSG_ID_{n}"): n for n in STREAM_NAMES}
_MAX_SLIP = 0.25
_IDLE_RESEND = 1.0


def _p(v) -> float:
    """A command parameter, NaN for 'unused'."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def _int_param(v: float, lo: int, hi: int) -> int | None:
    """A command parameter that carries an integer (message id, mode number) in the float
    field: the integer if it is finite, integral and in [lo, hi], else None (the command is
    then DENIED: NaN, inf, 1e30 or 0.5 are not message ids)."""
    if not math.isfinite(v) or v != int(v) or not lo <= v <= hi:
        return None
    return int(v)


class VehicleServer:
    """The vehicle with its links and clock (module docstring).

    Parameters
    ----------
    cfg : VehicleConfig
    out : text stream for the ready line and the statistics line (default stdout).
    """

    def __init__(self, cfg: VehicleConfig, *, out=None) -> None:
        self.cfg = cfg
        self.out = sys.stdout if out is None else out
        self.lockstep = cfg.lockstep
        self.wall0 = time.monotonic()
        self.vehicle = Vehicle(cfg, link_clock=self._wall if cfg.lockstep else None)
        v = self.vehicle
        self.stats = v.stats
        self.personality = v.personality
        self.telemetry = v.telemetry
        key = None
        if cfg.signing_key:
            from mavwire.signing import load_key
            key = load_key(cfg.signing_key)
        self.tlog = None
        if cfg.log:
            from mavwire.tlog import TlogWriter
            try:
                self.tlog = TlogWriter(cfg.log)
            except OSError as e:
                raise ValueError(f"cannot write tlog {cfg.log}: {e}") from None
        self.faults = Faults(loss_in=cfg.loss_in, loss_out=cfg.loss_out, latency=cfg.latency,
                             seed=cfg.seed)
        self.links: list[Link] = []
        #: HIL: the CAN bus of the motor commands and its RawCommand reader
        self.can_bus = None
        self.motor_reader = None
        try:
            if cfg.motor_input:
                from mavwire.can_bus import MotorCommandReader, open_bus
                self.can_bus = open_bus(cfg.motor_input)
                self.motor_reader = MotorCommandReader(
                    self.can_bus, source_node_id=cfg.motor_node or None)
            self.links.append(Link("main", cfg.connect, cfg.sysid, COMPID, faults=self.faults,
                                   stats=self.stats, tlog=self.tlog, key=key, link_id=0,
                                   bundle=cfg.bundle))
            if cfg.gcs:
                self.links.append(Link("gcs", cfg.gcs, cfg.sysid, COMPID, faults=self.faults,
                                       stats=self.stats, tlog=self.tlog, key=key, link_id=1,
                                       index=1, bundle=cfg.bundle))
        except BaseException:
            self.close()
            raise
        min_us = MIN_INTERVAL_US["px4" if self.personality.autopilot == M.MAV_AUTOPILOT_PX4
                                 else "ardupilot"]
        self.sched = {id(l): StreamScheduler(self.personality.default_rates, cfg.plant_rate,
                                             cfg.rates, min_interval_us=min_us)
                      for l in self.links}
        self._next_hb = {id(l): 0.0 for l in self.links}
        self.period_steps = cfg.period_steps
        self.stop_requested = False
        self.slips = 0
        self.errors = 0
        self._rt_anchor = (time.monotonic(), 0)
        self._free_run = False
        self._last_sp_wall = -math.inf
        self._next_idle = 0.0
        self._next_stats = time.monotonic() + cfg.stats_interval
        self._stats_version = 0
        self.ticks = 0
        self._rx_more = False
        self._lat_fds = None   # the link sockets (wire latency: input waiting?)

    # -- clocks ------------------------------------------------------------------
    def _wall(self) -> float:
        return time.monotonic() - self.wall0

    def _steps_at(self, mono: float) -> int:
        w0, s0 = self._rt_anchor
        return s0 + int((mono - w0) * self.cfg.plant_rate)

    def _wall_of_step(self, step: int) -> float:
        w0, s0 = self._rt_anchor
        return w0 + (step - s0) / self.cfg.plant_rate

    # -- sending -----------------------------------------------------------------
    def _send_all(self, msg, now: float) -> None:
        for l in self.links:
            l.send(msg, now)

    def _emit_due(self, now: float, *, tick: bool = False) -> None:
        v = self.vehicle
        step = v.steps
        # wire latency: when this instant's LOCAL_POSITION_NED is handed to the kernel (just
        # before the send: a client woken inside our sendto may answer before it returns)
        pos_t = None
        pending = False
        for l in self.links:
            names = self.sched[id(l)].due(step)
            if tick and (not names or names[-1] != "ATTITUDE"):
                names.append("ATTITUDE")
            if not names:
                continue
            snap = v.snapshot()
            pos_here = False
            for n in names:   # the state group travels together, status messages alone
                msg = self.telemetry.build(n, snap)
                if n == "LOCAL_POSITION_NED" and pos_t is None:
                    pos_here = True
                    if not l.bundle:
                        pending, pos_t = self._input_waiting(), time.monotonic()
                l.send(msg, now, group=n in STATE_GROUP)
            if pos_here and pos_t is None:   # bundled: it leaves with the flush
                pending, pos_t = self._input_waiting(), time.monotonic()
            l.flush()
        if pos_t is not None:
            if v.commander.armed:
                self.stats.latency.sent(pos_t, ambiguous=pending)
            else:
                self.stats.latency.cancel()

    def _input_waiting(self) -> bool:
        """Input already waits (read and not yet handled, or on a socket): a sample sent now
        is ambiguous for the wire latency."""
        if self._rx_more:
            return True
        fds = self._lat_fds
        if fds is None:
            fds = [fd for fd in (l.fileno() for l in self.links) if fd is not None]
            if all(l.udp for l in self.links):   # a TCP link's socket changes on reconnect
                self._lat_fds = fds
        try:
            return bool(fds) and bool(select.select(fds, [], [], 0)[0])
        except (OSError, ValueError):
            return False

    def _flush_commander(self, now: float) -> None:
        c = self.vehicle.commander
        if c.changed:
            c.changed = False
            hb = self.telemetry.heartbeat()
            # the landed state goes with it: a lockstep flight that ends at the disarm would
            # otherwise leave the last EXTENDED_SYS_STATE (a 1 Hz stream) from before the landing
            ess = None
            for l in self.links:
                sched = self.sched[id(l)]
                if sched.enabled("HEARTBEAT"):
                    l.send(hb, now)
                if sched.enabled("EXTENDED_SYS_STATE"):
                    if ess is None:
                        ess = self.telemetry.build("EXTENDED_SYS_STATE", self.vehicle.snapshot())
                    l.send(ess, now)
        for sev, text in c.pop_events():
            self._send_all(self.telemetry.statustext(sev, text), now)

    # -- time advance ------------------------------------------------------------
    def _advance_to(self, target: int, now: float) -> None:
        """Real-time / free-run: advance to ``target``, emitting streams at their steps."""
        v = self.vehicle
        self._emit_due(now)
        while v.steps < target:
            nd = None
            for l in self.links:
                d = self.sched[id(l)].next_due_step()
                if d is not None and (nd is None or d < nd):
                    nd = d
            stop = target if nd is None else min(target, max(nd, v.steps + 1))
            v.advance(stop - v.steps)
            self._emit_due(now)
        self._flush_commander(now)

    def _real_time(self, now: float) -> None:
        v = self.vehicle
        target = self._steps_at(now)
        if (target - v.steps) > _MAX_SLIP * self.cfg.plant_rate:
            self.slips += 1
            self._rt_anchor = (now, v.steps)
            target = v.steps
        self._advance_to(target, now)

    def _lockstep_tick(self, now: float) -> None:
        v = self.vehicle
        v.advance(self.period_steps)
        self.ticks += 1
        self._emit_due(now, tick=True)
        self._flush_commander(now)
        self._flush_links()

    def _flush_links(self) -> None:
        for l in self.links:
            l.flush()

    def _lockstep_idle(self, now: float) -> None:
        """Free-run after the setpoint timeout while armed; idle re-sends."""
        v = self.vehicle
        c = v.commander
        timeout = c.tun.loss_timeout if c.px4 else c.tun.guid_timeout
        idle = now - self._last_sp_wall
        if not self._free_run and c.armed and idle > timeout:
            self._free_run = True
            self._rt_anchor = (now, v.steps)
        if self._free_run:
            if not c.armed:
                self._free_run = False
            else:
                self._real_time(now)
        if idle >= _IDLE_RESEND and now >= self._next_idle:
            self._next_idle = now + _IDLE_RESEND
            snap = v.snapshot()
            for l in self.links:
                s = self.sched[id(l)]
                for n in ("LOCAL_POSITION_NED", "ATTITUDE"):
                    if s.enabled(n):
                        l.send(self.telemetry.build(n, snap), now, group=True)
                l.flush()

    # -- wall-clock chores -------------------------------------------------------
    def _chores(self, now: float) -> None:
        for l in self.links:
            s = self.sched[id(l)]
            period = s.period_s("HEARTBEAT")
            if period is not None and now >= self._next_hb[id(l)]:
                self._next_hb[id(l)] = now + period
                l.send(self.telemetry.heartbeat(), now)
            l.flush_due(now)
        if now >= self._next_stats:
            self._next_stats = now + self.cfg.stats_interval
            if self.stats.version != self._stats_version:
                self._stats_version = self.stats.version
                self._send_all(self.telemetry.statustext(M.MAV_SEVERITY_NOTICE,
                                                         self.stats.short()), now)

    def _next_wakeup(self, now: float) -> float:
        t = now + (0.1 if self.lockstep and not self._free_run else 0.02)
        for l in self.links:
            t = min(t, self._next_hb[id(l)])
            r = l.next_release()
            if r is not None:
                t = min(t, r)
        if not self.lockstep or self._free_run:
            for l in self.links:
                d = self.sched[id(l)].next_due_step()
                if d is not None:
                    t = min(t, self._wall_of_step(d))
        elif self._last_sp_wall > -math.inf:
            t = min(t, self._last_sp_wall + _IDLE_RESEND)
        return t

    # -- receiving ---------------------------------------------------------------
    def _receive_motors(self) -> None:
        """HIL: take the motor commands waiting on the CAN bus (the newest one counts)."""
        cmd = self.motor_reader.poll(0.0)
        if cmd is not None:
            self.vehicle.motor.accept(cmd.throttles, self.vehicle.t)

    def _can_fileno(self):
        try:
            fd = self.can_bus.fileno()
        except (NotImplementedError, AttributeError, OSError):
            return None
        return fd if isinstance(fd, int) and fd >= 0 else None

    def _receive(self, now: float) -> None:
        if self.motor_reader is not None:
            self._receive_motors()
        for l in self.links:
            msgs = l.poll(now)
            last = len(msgs) - 1
            for i, msg in enumerate(msgs):
                self._rx_more = i < last   # read, not yet handled (wire latency)
                try:
                    tick = self._handle(msg, l, now)
                except Exception as e:  # never let one message stop the vehicle
                    self.errors += 1
                    self.stats.reject("internal_error")
                    if self.errors <= 3:
                        print(f"gsq vehicle: internal error handling {msg.get_type()}: {e!r}",
                              file=sys.stderr, flush=True)
                    tick = False
                if tick and self.lockstep:
                    self._free_run = False
                    self._lockstep_tick(now)
            self._rx_more = False
            self._flush_commander(now)

    def _handle(self, msg, link: Link, now: float) -> bool:
        """Dispatch one valid message. Returns True when it was an accepted setpoint."""
        v = self.vehicle
        cfg = self.cfg
        mtype = msg.get_type()
        self.stats.received(mtype)
        src, srcc = msg.get_srcSystem(), msg.get_srcComponent()
        if src == cfg.sysid and srcc == COMPID:
            self.stats.reject("own_sysid")
            return False
        ts = getattr(msg, "target_system", None)
        targeted = False
        if ts is not None:
            tc = getattr(msg, "target_component", 0)
            if mtype == "SET_ATTITUDE_TARGET":
                ok = ts == cfg.sysid and tc in (0, COMPID)
            else:
                ok = ts in (0, cfg.sysid) and tc in (0, COMPID)
            if not ok:
                self.stats.reject("wrong_target")
                return False
            targeted = ts == cfg.sysid
        if cfg.gcs_sysids and src not in cfg.gcs_sysids and not targeted:
            self.stats.reject("foreign_sysid")
            return False
        h = getattr(self, "_on_" + mtype.lower(), None)
        if h is None:
            self.stats.ignore(mtype if not mtype.startswith("UNKNOWN") else "unknown_message")
            return False
        return bool(h(msg, link, now))

    # -- handlers ----------------------------------------------------------------
    def _on_heartbeat(self, msg, link, now) -> bool:
        return False

    def _on_set_attitude_target(self, msg, link, now) -> bool:
        from .setpoints import decode_setpoint
        v = self.vehicle
        c = v.commander
        tgt, reason = decode_setpoint(msg, self.personality, max_body_rate=self.cfg.max_body_rate,
                                      reference=c.ref)
        if reason is not None:
            self.stats.reject(reason)
            return False
        self._last_sp_wall = now
        if not c.px4 and c.mode.behaviour != "setpoint":
            self.stats.ignore("setpoint_not_guided")
            return True
        self.stats.latency.answered(time.monotonic())
        c.on_setpoint(tgt, v.t, v.link_t())
        v.refresh()
        return True

    def _ack(self, link, msg, command: int, result: int, now: float, result_param2: int = 0) -> None:
        link.send(self.telemetry.command_ack(command, result, msg.get_srcSystem(),
                                             msg.get_srcComponent(), result_param2), now)

    def _on_command_long(self, msg, link, now) -> bool:
        ps = [_p(getattr(msg, f"param{i}")) for i in range(1, 8)]
        self._command(msg, link, now, int(msg.command), ps)
        return False

    def _on_command_int(self, msg, link, now) -> bool:
        ps = [_p(msg.param1), _p(msg.param2), _p(msg.param3), _p(msg.param4),
              float(msg.x), float(msg.y), _p(msg.z)]
        self._command(msg, link, now, int(msg.command), ps)
        return False

    def _command(self, msg, link, now, cmd: int, p: list[float]) -> None:
        follow: list = []
        self._result_param2 = 0
        try:
            res = self._command_result(link, now, cmd, p, follow)
        except Exception as e:  # still acknowledged: the sender must not wait forever
            self.errors += 1
            self.stats.reject("internal_error")
            if self.errors <= 3:
                print(f"gsq vehicle: internal error in command {cmd}: {e!r}", file=sys.stderr,
                      flush=True)
            res, follow = M.MAV_RESULT_FAILED, []
        self._ack(link, msg, cmd, res, now, self._result_param2)
        for m in follow:
            link.send(m, now)
        self.vehicle.refresh()
        self._flush_commander(now)

    def _command_result(self, link, now, cmd: int, p: list[float], follow: list) -> int:
        v = self.vehicle
        c = v.commander
        af = v.airframe
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                res = c.arm(af._x, af.on_ground, v.t, v.link_t())
            elif p[0] == 0.0:
                res = c.disarm(af.on_ground, force=p[1] == FORCE_MAGIC)
            else:
                res = M.MAV_RESULT_DENIED
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            # base mode a uint8, custom (sub) modes uint32 values carried in floats; NaN is
            # MAVLink's "unused" (0); inf, 1e30, -1 or 0.5 are no mode: DENIED
            ints = [0 if v != v else _int_param(v, 0, hi)
                    for v, hi in zip(p[:3], (255, 2 ** 32 - 1, 2 ** 32 - 1))]
            mode = None if None in ints else self.personality.mode_from_do_set_mode(*ints)
            res = M.MAV_RESULT_DENIED if mode is None else c.set_mode(mode, af._x, v.t, v.link_t())
        elif cmd == M.MAV_CMD_NAV_LAND:
            res = c.set_mode(self.personality.mode(self.personality.land_mode), af._x, v.t,
                             v.link_t())
        elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            rtl = "AUTO.RTL" if c.px4 else "RTL"
            res = c.set_mode(self.personality.mode(rtl), af._x, v.t, v.link_t())
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid = _int_param(p[0], 0, 2 ** 24 - 1)
            name = None if mid is None else _STREAM_IDS.get(mid)
            s = self.sched[id(link)]
            applied = s.applied_us(p[1])
            ok = name is not None and s.set_interval_us(name, p[1], v.steps)
            if ok and name == "HEARTBEAT":
                self._next_hb[id(link)] = now
            res = M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED
            if ok and applied not in (-1, 0) and applied != p[1]:  # clamped: say so
                self._result_param2 = int(applied)
                self.stats.ignore("message_interval_clamped")
                follow.append(self.telemetry.statustext(
                    M.MAV_SEVERITY_INFO, f"{name} interval {p[1]:.6g} us clamped to {applied:.0f} us"))
        elif cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = _int_param(p[0], 0, 2 ** 16 - 1)  # MESSAGE_INTERVAL.message_id is a uint16
            if mid is None:
                res = M.MAV_RESULT_DENIED
            else:
                name = _STREAM_IDS.get(mid)
                iv = 0 if name is None else self.sched[id(link)].interval_us(name)
                res = M.MAV_RESULT_ACCEPTED
                follow.append(self.telemetry.message_interval(mid, iv))
        elif cmd in (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                     M.MAV_CMD_GET_HOME_POSITION):
            mid = {M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                   M.MAV_CMD_GET_HOME_POSITION: M.MAVLINK_MSG_ID_HOME_POSITION}.get(
                cmd, _int_param(p[0], 0, 2 ** 24 - 1))
            m = None if mid is None else self._requested(mid)
            if m is None:
                res = M.MAV_RESULT_DENIED
                self.stats.ignore(f"request_message_{mid if mid is not None else 'invalid'}")
            else:
                res = M.MAV_RESULT_ACCEPTED
                follow.append(m)
        else:
            res = M.MAV_RESULT_UNSUPPORTED
            self.stats.reject("unsupported_command")
        return res

    def _requested(self, mid: int):
        t = self.telemetry
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return t.autopilot_version()
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return t.heartbeat()
        name = _STREAM_IDS.get(mid)
        if name is not None:
            return t.build(name, self.vehicle.snapshot())
        return None

    def _on_set_mode(self, msg, link, now) -> bool:
        v = self.vehicle
        c = v.commander
        mode = None
        if msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            mode = self.personality.mode_by_custom(int(msg.custom_mode))
        res = M.MAV_RESULT_DENIED if mode is None else c.set_mode(mode, v.airframe._x, v.t,
                                                                  v.link_t())
        cmd = M.MAV_CMD_DO_SET_MODE if c.px4 else M.MAVLINK_MSG_ID_SET_MODE
        self._ack(link, msg, cmd, res, now)
        v.refresh()
        self._flush_commander(now)
        return False

    def _param_value(self, name: str):
        st = self.vehicle.param_store
        val, ptype = st.encode(name)
        return self.telemetry.param_value(name, val, ptype, len(st), st.index(name))

    def _on_param_request_list(self, msg, link, now) -> bool:
        for name in self.vehicle.param_store.names:
            link.send(self._param_value(name), now)
        return False

    def _on_param_request_read(self, msg, link, now) -> bool:
        st = self.vehicle.param_store
        name = None
        if msg.param_index >= 0:
            if msg.param_index < len(st):
                name = st.names[msg.param_index]
        else:
            pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")
            if st.index(pid) is not None:
                name = pid
        if name is None:
            self.stats.reject("bad_param")
            return False
        link.send(self._param_value(name), now)
        return False

    def _on_param_set(self, msg, link, now) -> bool:
        st = self.vehicle.param_store
        pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")
        why = st.set(pid, float(msg.param_value))
        if why == "unknown":
            self.stats.reject("bad_param")
            return False
        if why is not None:
            self.stats.reject("bad_param")
            link.send(self.telemetry.statustext(M.MAV_SEVERITY_WARNING, f"Param {pid}: {why}"), now)
            link.send(self._param_value(pid), now)
            return False
        self._send_all(self._param_value(pid), now)
        self.vehicle.refresh()
        return False

    def _on_mission_request_list(self, msg, link, now) -> bool:
        mt = getattr(msg, "mission_type", 0)
        link.send(mavlink.MAVLink_mission_count_message(msg.get_srcSystem(),
                                                        msg.get_srcComponent(), 0, mt, 0), now)
        return False

    def _on_timesync(self, msg, link, now) -> bool:
        if msg.tc1 == 0:
            link.send(mavlink.MAVLink_timesync_message(int(self.vehicle.t * 1e9) or 1, msg.ts1,
                                                       msg.get_srcSystem(),
                                                       msg.get_srcComponent()), now)
        return False

    # -- run ---------------------------------------------------------------------
    def ready_info(self) -> dict:
        c = self.vehicle.commander
        return {"pid": os.getpid(), "endpoints": [l.bound for l in self.links],
                "port": self.links[0].port,
                "gcs_port": self.links[1].port if len(self.links) > 1 else None,
                "autopilot": self.personality.name, "sysid": self.cfg.sysid,
                "mode": c.mode_name, "armed": c.armed, "lockstep": self.lockstep,
                "lockstep_period": self.cfg.lockstep_period,
                "motor_input": self.cfg.motor_input}

    def ready_line(self) -> str:
        i = self.ready_info()
        clock = (f"lockstep {self.cfg.lockstep_period:g} s per setpoint" if self.lockstep
                 else "real time")
        if self.cfg.motor_input:
            clock += f", motor input on CAN {self.cfg.motor_input}"
        return (f"gsq vehicle: ready on {', '.join(i['endpoints'])}; personality {i['autopilot']}, "
                f"mode {i['mode']}, {'armed' if i['armed'] else 'disarmed'}, sysid {i['sysid']}, "
                f"{clock}")

    def _install_signals(self) -> None:
        def stop(signum, frame):
            self.stop_requested = True
        for s in (signal.SIGINT, signal.SIGTERM):
            try:
                signal.signal(s, stop)
            except ValueError:  # not the main thread (tests)
                pass

    def run(self, *, install_signals: bool = True) -> int:
        """Serve until a signal, ``duration`` or :attr:`stop_requested`. Returns 0."""
        if install_signals:
            self._install_signals()
        cfg = self.cfg
        start = time.monotonic()
        self._rt_anchor = (start, self.vehicle.steps)
        self._next_idle = start
        self.vehicle.snapshot()   # the step-0 sample (and its noise) is always drawn first
        self._chores(start)   # first HEARTBEAT now (also binds udpout sockets)
        self._flush_links()
        print(self.ready_line(), file=self.out, flush=True)
        if cfg.ready_file:
            p = Path(cfg.ready_file)
            tmp = p.with_name(p.name + ".tmp")
            tmp.write_text(json.dumps(self.ready_info()) + "\n")
            os.replace(tmp, p)
        try:
            while not self.stop_requested:
                now = time.monotonic()
                if cfg.duration and now - start >= cfg.duration:
                    break
                if self.lockstep:
                    self._receive(now)
                    self._lockstep_idle(time.monotonic())
                else:
                    self._real_time(now)
                    self._receive(now)
                now = time.monotonic()
                self._chores(now)
                self._flush_commander(now)
                self._flush_links()
                timeout = max(0.0, self._next_wakeup(now) - time.monotonic())
                if cfg.duration:
                    timeout = min(timeout, max(0.0, start + cfg.duration - time.monotonic()))
                fds = [fd for fd in (l.fileno() for l in self.links) if fd is not None]
                polled = any(not l.udp for l in self.links)
                if self.can_bus is not None:
                    cfd = self._can_fileno()
                    if cfd is None:
                        timeout = min(timeout, 0.001)
                    else:
                        fds.append(cfd)
                if polled:
                    timeout = min(timeout, 0.005)
                if timeout > 0:
                    try:
                        select.select(fds, [], [], timeout)
                    except (OSError, ValueError):
                        time.sleep(min(timeout, 0.005))
        finally:
            motors = ""
            if self.motor_reader is not None:
                c = self.motor_reader.counters
                motors = (f"; motor commands {c['ok']} (frames {c['frames']}, stale {c['stale']}, "
                          f"malformed {c['malformed']}, ignored {c['ignored']}), "
                          f"timeouts {self.vehicle.motor.timeouts}")
            print(f"gsq vehicle: stats: {self.stats.line()}; sim {self.vehicle.t:.3f} s, "
                  f"ticks {self.ticks}, slips {self.slips}{motors}", file=self.out, flush=True)
            if cfg.stats_file:
                self._write_stats_file(cfg.stats_file)
            self.close()
        return 0

    def _write_stats_file(self, path: str) -> None:
        d = self.stats.as_dict()
        d.update(sim_s=self.vehicle.t, ticks=self.ticks, slips=self.slips, errors=self.errors)
        p = Path(path)
        try:
            tmp = p.with_name(p.name + ".tmp")
            tmp.write_text(json.dumps(d, indent=1) + "\n")
            os.replace(tmp, p)
        except OSError as e:
            print(f"gsq vehicle: cannot write stats file {path}: {e}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.can_bus is not None:
            self.can_bus.shutdown()
            self.can_bus = None
        for l in self.links:
            l.close()   # flushes what is queued
        if self.tlog is not None:
            self.tlog.flush()
            self.tlog.close()
            self.tlog = None


def run(cfg: VehicleConfig) -> int:
    """Build and run a :class:`VehicleServer` (the ``gsq vehicle`` entry point)."""
    return VehicleServer(cfg).run()
