"""The bridge: telemetry -> measurement -> ``ControlLoop.tick`` -> command -> setpoint, safely.

One :class:`Bridge` flies one flight plan (take-off, mission, landing; see
:func:`gs_core.flight_plan.flight_plan`) on one vehicle over a :class:`~mavbridge.link.Link`:

``connect``    our HEARTBEAT, lock onto the vehicle, request LOCAL_POSITION_NED, ATTITUDE,
               EXTENDED_SYS_STATE and ATTITUDE_TARGET, wait for the first position and yaw; build
               the plan and check it (:func:`gs_core.feasibility.check_reference`): a reference
               below the ground or beyond the speed, acceleration and tilt limits is refused
               before take-off, with the first offending time;
``handshake``  stream idle setpoints (level, zero thrust) while the profile switches mode and arms;
``fly``        the :class:`gs_core.loop.ControlLoop` decides each control period (step on a
               sample's arrival, predict when it is late, stale / refused / diverged);
``touchdown``  once the vehicle is on the ground: idle setpoints, disarm, wait for the HEARTBEAT;
``handover``   the failsafe (:class:`~mavbridge.handover.Handover`): stop streaming, command the
               autopilot's own LAND (or hold, then LAND) mode and watch it land and disarm.

The failsafe is entered on: stale position telemetry (every timing mode, on the monotonic clock
too), a telemetry fault (non-finite or implausible samples), a refused step, an estimate beyond
the loop's bounds (tracking error, tilt), a second controller (:mod:`mavbridge.crosscheck`), a
plan that ends with the vehicle still in the air, or a stop request (SIGINT/SIGTERM). The bridge
never cuts thrust in the air, sends its HEARTBEAT at 1 Hz or more in every state and answers a
stop request within one control period; a second stop request during the hand-over exits at once
(the autopilot keeps control). Outcomes: :mod:`mavbridge.outcome`.

Timing (``BridgeConfig.timing``): the loop's clock is the monotonic clock (``rate``) or the
vehicle's own timestamps (``event``, the mode for a lockstep vehicle and for SITL with
``--speedup``); in both, a tick runs as soon as the position sample for its control period
arrives (within half a period of the nominal tick) and predicts when none came by half a period
after it (docs/bridge.md).
"""
from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from gs_core.feasibility import ReferenceLimits, check_reference
from gs_core.flatness import full_reference
from gs_core.flight_plan import FlightPlan
from gs_core.loop import ControlLoop, LoopBounds
from gs_core.model import IPSI, NX

from .config import BridgeConfig
from .crosscheck import CrossCheck
from .ground import ThrustShortfall
from .ground_offset import GroundOffset
from .flightlog import FlightLog
from .handover import Handover, mode_command
from .link import Link, mavlink
from .outcome import judge
from .outcome_check import touchdown_speed
from .profiles import HandshakeError, make_handshake
from .setpoint import AttitudeSetpoint, SetpointMapping, attitude_setpoint, profile_setpoint
from .telemetry import Telemetry, acquire

__all__ = ["Bridge", "FlightResult", "BridgeError"]

#: the fixed-rate loop busy-waits this long before a deadline (select() wakes late under load)
SPIN_S = 0.001
#: longest single wait, s: stop requests, HEARTBEATs and wall-clock checks are never later
MAX_WAIT_S = 0.05
#: event timing: repeat the last setpoint when the vehicle's clock did not move for this long
#: (starts a lockstep vehicle, recovers a lost packet, keeps PX4's offboard stream above 2 Hz)
KEEPALIVE_S = 0.25
#: on the ground: still (|vz| below this, m/s) for GROUND_STILL_S s, less than GROUND_HEIGHT_M
#: above the take-off ground or with the reference PRESS_MARGIN_M below the vehicle
GROUND_STILL_MPS = 0.15
GROUND_STILL_S = 0.5
GROUND_HEIGHT_M = 0.15
PRESS_MARGIN_M = 0.2
#: how long past the plan's end the reference goes on pressing the vehicle down before the bridge
#: hands over ("airborne-at-end"), s: long enough for the thrust-shortfall rule
#: (mavbridge.ground) when the height estimate follows the reference below the ground
PLAN_END_WAIT_S = 5.0
#: after a disarm on the ground, how long to wait for the land detector to say ON_GROUND, s
LAND_REPORT_WAIT_S = 2.0
#: after the autopilot refused the disarm on the ground and was put in its LAND mode there, how
#: long its land detector may take to confirm the landing and disarm, s: PX4 SIH took 8.0 s
#: from the LAND command to ON_GROUND and disarmed 2.0 s later (COM_DISARM_LAND) after a helix
#: (docs/bridge.md, "touchdown")
GROUND_LAND_WAIT_S = 15.0
#: position samples kept for judging the touchdown (10 min at 50 Hz)
TRACK_SAMPLES = 30000


class BridgeError(RuntimeError):
    """The flight could not start (reason in the message); the vehicle did not take off."""


class _Stopped(Exception):
    """A stop request before take-off."""


@dataclass
class FlightResult:
    """What happened, for the summary, the metrics JSON and the tests."""

    outcome: str = "not started"
    failsafe_reason: str = ""
    failsafe_kind: str = ""       # stale | implausible | refused | diverged | second-controller |
                                  # airborne-at-end | stop
    touchdown: str = ""
    touchdown_speed: float | None = None  # largest descent speed at the end of the last descent, m/s (Bridge._judge_touchdown)
    took_off: bool = False
    disarmed: bool = False
    disarm_refused: bool = False
    link_lost: bool = False
    user_exit: bool = False       # a second stop request ended the watch of the hand-over
    handover_stage: str = ""
    steps: int = 0
    ticks: dict = field(default_factory=dict)
    wall_s: float = 0.0
    period_jitter_us: list = field(default_factory=list)
    latency_us: list = field(default_factory=list)
    overruns: int = 0
    log: FlightLog = field(default_factory=FlightLog)
    messages: list = field(default_factory=list)


class Bridge:
    """Fly ``plan_factory(start_position, start_yaw) -> FlightPlan`` with ``controller``.

    Parameters
    ----------
    cfg : BridgeConfig
    link : Link
    controller : gs_core.Controller
        Output feedback (y = position and yaw from telemetry); its dt must be 1 / cfg.rate_hz.
    plan_factory : callable
        Builds the flight plan from the vehicle's ground position (ENU, m) and yaw (rad).
    feedforward : bool
        Regulate to the flatness reference (x_ref, u_ref) instead of x_ref = C^T r.
    clock : callable
        Monotonic clock, s.
    echo : callable
        Where progress lines go.
    """

    def __init__(self, cfg: BridgeConfig, link: Link, controller, plan_factory, *,
                 feedforward: bool = False, clock=time.monotonic, echo=print) -> None:
        if abs(controller.dt - cfg.dt) > 1e-9:
            raise ValueError(f"the table's dt ({controller.dt} s) does not match the bridge rate "
                             f"({cfg.rate_hz} Hz); design the table for {cfg.dt} s or set rate_hz")
        if controller.feedback != "output":
            raise ValueError("the bridge flies output feedback (position and yaw telemetry)")
        self.cfg, self.link, self.ctl = cfg, link, controller
        # a table designed for the vehicle's inner loop (gs_core.profile_model): its command is
        # the attitude setpoint itself, its observer also reads roll and pitch, and with
        # preview the reference is evaluated ahead by the vehicle's delay
        self.profile = controller.table.profile if getattr(controller, "profile_model", False) else None
        self._preview = float(getattr(controller, "preview_s", 0.0)) if getattr(
            controller, "preview", False) else 0.0
        self.plan_factory = plan_factory
        self.feedforward = feedforward
        self.clock, self.echo = clock, echo
        self.telem = Telemetry()
        self.mapping = SetpointMapping(hover_thrust=cfg.hover_thrust, g=controller.params.g,
                                       max_tilt=math.radians(cfg.max_tilt_deg),
                                       max_rate=math.radians(cfg.max_rate_dps),
                                       thrust_min=cfg.thrust_min, thrust_max=cfg.thrust_max)
        self.loop = ControlLoop(controller, LoopBounds(
            stale_timeout=cfg.stale_timeout, max_track_error=cfg.max_track_error,
            max_tilt=math.radians(cfg.max_est_tilt_deg)),
            grace=0.0 if cfg.timing == "event" else 0.5)
        self.crosscheck = CrossCheck()
        self.result = FlightResult()
        self._stop = ""
        self._stops = 0
        self.plan: FlightPlan | None = None
        self._ground_z = 0.0
        self._start_xy = (0.0, 0.0)  # the plan's start, (x, y) m ENU, as reported at connect
        self._ground_offset: GroundOffset | None = None  # the take-off from the estimate at the start
        # (vehicle time s, vertical speed m/s up) of every position
        # sample from the take-off on: the touchdown is judged from it (_judge_touchdown)
        self._track: deque = deque(maxlen=TRACK_SAMPLES)
        self._still_since: float | None = None  # _on_ground: standing still since (loop clock s)
        self._carry = ThrustShortfall(self.ctl.params.g)  # _on_ground: less thrust than hover, not falling
        self._target_seen = 0

    # -- helpers -----------------------------------------------------------------
    def request_stop(self, why: str = "stop requested") -> None:
        """Ask the bridge to hand the vehicle to its autopilot and finish (signal handlers call
        this); a second request during the hand-over exits at once."""
        self._stop = why
        self._stops += 1

    def _say(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        self.result.messages.append(text)
        self.echo(f"gsq fly: {text}")
        try:
            self.link.statustext(f"gsq: {text}", severity)
        except Exception:  # a dead link must not mask the message
            pass

    def _pump(self, timeout: float) -> list:
        """Wait up to ``timeout`` (at most MAX_WAIT_S) for input, take it all, keep our HEARTBEAT
        going; returns the positions accepted [(t_mono, vehicle s)]."""
        self.link.wait_readable(min(max(timeout, 0.0), MAX_WAIT_S))
        positions = []
        telem = self.telem
        for rx in self.link.poll():
            kind = telem.update(rx)
            if kind == "position":
                positions.append((rx.t_mono, telem.pos_time))
                if self.result.took_off:
                    self._track.append((telem.pos_time, float(telem.vel[2])))
        self.link.heartbeat(self.clock(), period=0.5)  # 2 Hz: 1 Hz with margin on the wire
        return positions

    def _judge_touchdown(self) -> None:
        """The touchdown speed, by the rule the outcome checker applies to the tlog
        (:func:`mavbridge.outcome_check.touchdown_speed`: the largest descent speed in the last
        half second of the last descent), from the telemetry the bridge received."""
        if not self._track:
            return
        t, vz = (np.array(c, dtype=float) for c in zip(*self._track))
        self.result.touchdown_speed = touchdown_speed(t, vz)[0]

    def _measure(self) -> np.ndarray:
        """The controller's measurement from the latest telemetry."""
        return self.telem.measurement(attitude=self.profile is not None)

    def _reference(self, plan, t: float) -> np.ndarray:
        """The reference at plan time ``t``; past the plan's end its last leg (the touchdown's
        constant-speed descent) goes on at its end velocity, so a vehicle whose height estimate
        sits below the plan's last point is still pressed onto the ground (PX4 SIH's EKF
        height dipped 0.6 m at a touchdown: the reference stopped above it and the vehicle
        stood on the ground at hover thrust until the bridge handed over)."""
        tp = min(t, plan.duration)
        s = plan.flat(tp)
        if self._ground_offset is not None:
            s = self._ground_offset.apply(s, tp)
        r = full_reference(s, self.ctl.params, self.ctl.drag_quadratic) if self.feedforward \
            else np.array([*s.p.tolist(), s.psi])
        if t > tp:
            r[:3] += (t - tp) * plan.flat(plan.duration).v
        return r

    def _references(self, plan, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The reference at plan time ``t`` and the one the controller gets (ahead by the
        preview, if any)."""
        r = self._reference(plan, t)
        return r, (r if not self._preview else self._reference(plan, t + self._preview))

    def _setpoint(self, u: np.ndarray) -> AttitudeSetpoint:
        """The core's command as SET_ATTITUDE_TARGET (mavbridge.setpoint)."""
        if self.profile is not None:
            return profile_setpoint(u, self.profile, self.mapping)
        return attitude_setpoint(u, self.ctl.x_hat, self.mapping)

    def _idle(self) -> AttitudeSetpoint:
        x = np.zeros(NX)
        x[IPSI] = self.telem.euler[2]
        return attitude_setpoint(np.zeros(4), x, self.mapping)

    def _send(self, sp: AttitudeSetpoint) -> None:
        now = self.clock()
        self.link.send_setpoint(sp, int(now * 1000.0))
        self.crosscheck.sent(now, sp.q, sp.thrust)
        self.result.steps += 1

    def _on_ground(self, now: float | None = None, pressing: bool = False, carried: bool = False) -> bool:
        """The vehicle's land detector says ON_GROUND; or the vehicle has stood still (vertical
        speed below GROUND_STILL_MPS) for GROUND_STILL_S, near the take-off ground or while the
        reference presses it down (``pressing``: then its height estimate may be off); or,
        given less thrust than it hovers with, it does not fall (``carried``: the verdict of
        :class:`mavbridge.ground.ThrustShortfall`). Without ``now``: the instant check, for
        telling where a vehicle disarmed itself."""
        t = self.telem
        if t.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
            return True
        vz = float(t.vel[2])
        still = abs(vz) < GROUND_STILL_MPS and (
            pressing or t.pos[2] - self._ground_z < GROUND_HEIGHT_M)
        if now is None:
            return still
        if not still:
            self._still_since = None
            return carried
        if self._still_since is None:
            self._still_since = now
        return carried or now - self._still_since >= GROUND_STILL_S

    # -- phases --------------------------------------------------------------------
    def connect(self) -> None:
        cfg, link = self.cfg, self.link
        streams = {mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: cfg.telemetry_hz,
                   mavlink.MAVLINK_MSG_ID_ATTITUDE: cfg.telemetry_hz,
                   mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
                   mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0}
        try:
            acquire(link, self.telem, streams, timeout=cfg.connect_timeout, clock=self.clock,
                    stop=lambda: bool(self._stop))
        except TimeoutError as e:
            raise BridgeError(str(e)) from None
        if self._stop:
            raise _Stopped(self._stop)
        if self.telem.armed:  # somebody flies it: never stream our idle (zero-thrust) setpoints
            raise BridgeError(
                f"the vehicle is already armed (custom_mode {self.telem.custom_mode:#x}): another "
                "controller or a pilot has it; gsq fly takes control of a disarmed vehicle only")
        self._say(f"connected to system {link.target_system} component {link.target_component}; "
                  f"position ({', '.join(f'{v:.2f}' for v in self.telem.pos)}) m ENU")
        self._make_plan()

    def _make_plan(self) -> None:
        """Build the plan from where the vehicle stands and refuse an unflyable one."""
        cfg = self.cfg
        self._ground_z = float(self.telem.pos[2])
        self._start_xy = (float(self.telem.pos[0]), float(self.telem.pos[1]))
        plan = self.plan_factory(self.telem.pos.copy(), float(self.telem.euler[2]))
        lim = ReferenceLimits(min_height=cfg.min_height, max_speed=cfg.max_speed,
                              max_accel=cfg.max_accel, max_tilt=math.radians(cfg.max_tilt_deg))
        try:
            check_reference(plan, dt=max(cfg.dt, 0.02), ground_z=self._ground_z, g=self.ctl.params.g, limits=lim,
                            airborne=(plan.leg_start("hold"), plan.leg_start("land")),
                            pressing=(plan.leg_start("touchdown"), plan.duration))
        except ValueError as e:
            raise BridgeError(f"flight plan refused before take-off: {e}") from None
        self.plan = plan

    def run(self) -> FlightResult:
        """Connect, take control, fly the plan, land, disarm; on any failsafe hand the vehicle
        to its autopilot. Sets ``result.outcome`` on every path (:func:`mavbridge.outcome.judge`)."""
        res = self.result
        t_start = self.clock()
        try:
            self.connect()
            hs = self._handshake()
            self._fly(hs)
        except HandshakeError as e:
            res.outcome = "aborted"
            raise BridgeError(str(e)) from None
        except BridgeError:
            res.outcome = "aborted"
            raise
        except _Stopped as e:
            self._say(f"{e} before take-off")
            res.failsafe_kind = "stop"
            res.outcome = "aborted"
        finally:
            res.wall_s = self.clock() - t_start
            res.ticks = dict(self.loop.counts)
        if res.outcome == "not started":
            self._judge_touchdown()
            res.outcome = judge(res)
        return res

    def _handshake(self):
        cfg = self.cfg
        hs = make_handshake(cfg.profile, self.link, self.telem, rate_hz=cfg.rate_hz,
                            timeout=cfg.handshake_timeout, clock=self.clock)
        event = cfg.timing == "event"
        next_t = self.clock()
        sent_vt = -math.inf  # vehicle time of the last idle setpoint (event timing)
        while True:
            self._pump(next_t - self.clock())
            if self._stop:
                if self.telem.armed:
                    hs.disarm()
                raise _Stopped(self._stop)
            now = self.clock()
            if event:  # one setpoint per period of vehicle time (a lockstep vehicle stays in step)
                vt = self.telem.vehicle_time
                if vt < sent_vt + cfg.dt - 1e-6 and now < next_t:
                    continue
                sent_vt, next_t = vt, now + KEEPALIVE_S
            else:
                if now < next_t:
                    continue
                next_t += cfg.dt
                if now - next_t > 5 * cfg.dt:
                    next_t = now + cfg.dt
            self._send(self._idle())
            if hs.update() == "done":
                self._say(f"{cfg.profile} handshake done; flying a {self.plan.duration:.1f} s plan")
                return hs

    # -- the flight ------------------------------------------------------------------
    def _take_off_ground(self, plan: FlightPlan) -> GroundOffset | None:
        """The spool and take-off legs moved to the position estimate now, faded out over the
        take-off (mavbridge.ground_offset); None when the plan does not start with them.
        Raises ValueError when the estimate moved too far since the plan was checked."""
        names = [n for n, _ in plan.legs]
        if "takeoff" not in names or plan.phase(0.0) not in ("spool", "takeoff"):
            return None
        t_fade = plan.leg_start("takeoff")
        t_end = t_fade + plan.legs[names.index("takeoff")][1].duration
        pos = self.telem.pos
        return GroundOffset(float(pos[2]) - self._ground_z, t_fade, t_end,
                            dxy=(float(pos[0]) - self._start_xy[0], float(pos[1]) - self._start_xy[1]))

    def _fly(self, hs) -> None:
        cfg, loop, telem, res = self.cfg, self.loop, self.telem, self.result
        dt = cfg.dt
        event = cfg.timing == "event"
        plan = self.plan
        loop.reset()
        try:
            self._ground_offset = self._take_off_ground(plan)
        except ValueError as e:
            self._say(f"take-off refused: {e}; disarming on the ground")
            self._touchdown(hs, done="disarmed on the ground")  # idle stream, disarm until it shows
            raise BridgeError(f"take-off refused: {e}") from None
        # start the estimate from the latest sample. Event timing: the first slot is one period
        # after the vehicle's time now, where the handshake's last setpoint takes a lockstep
        # vehicle (so it is one period ahead after each setpoint, never more); rate: now
        if event:
            loop.offer(self._measure(), telem.pos_time)
            loop.next_t = telem.vehicle_time + dt
        else:
            loop.offer(self._measure(), self.clock())
        t0 = None
        ended_at = None           # plan time when the plan ended (settling on the ground)
        last_send = self.clock()
        keepalive = KEEPALIVE_S
        res.took_off = True
        last_sp = self._idle()
        self._fly_t0 = self.clock()
        r_next = None   # (slot, r, r_ahead) of the next slot, computed after the last send

        while True:
            # ---- wait for the next tick, taking telemetry as it comes -------------------
            if event:
                # the vehicle's clock may have passed more than one slot (SITL sends ATTITUDE and
                # LOCAL_POSITION_NED at 50 Hz, the core steps at 100): catch up at once, one tick
                # per pass, instead of waiting for the next message (which lost 30 % of the steps)
                wait = 0.0 if loop.due(telem.vehicle_time) else keepalive - (self.clock() - last_send)
            else:
                nt = loop.next_t
                wait = 0.0 if math.isnan(nt) else (nt + 0.5 * dt) - self.clock() - SPIN_S
                if loop.pending:
                    wait = min(wait, (nt - 0.5 * dt) - self.clock())
            for t_mono, t_veh in self._pump(wait):
                loop.offer(self._measure(), t_veh if event else t_mono)
            mono = self.clock()

            # ---- reasons to hand over (checked on every wake-up) ------------------------
            why, kind = self._failsafe_reason(mono)
            if not why and telem.armed and not hs.in_control() and mono - self._fly_t0 > 1.0:
                why, kind = (f"the autopilot left the offboard mode (custom_mode "
                             f"{telem.custom_mode:#x}): its own failsafe or a pilot took over",
                             "autopilot-took-over")
            if why:
                self._handover(why, kind)
                return
            if self._stop:
                self._handover(self._stop, "stop")
                return

            if not telem.armed and mono - self._fly_t0 > 1.0:  # it disarmed on its own
                res.disarmed = True
                res.touchdown = "the vehicle disarmed itself" + (
                    "" if self._on_ground() else " in the air")
                self._say(res.touchdown)
                return

            now = telem.vehicle_time if event else mono
            if not loop.due(now):
                if event and mono - last_send > keepalive:  # wake a lockstep vehicle
                    self._send(last_sp)
                    last_send = mono
                continue
            slot = loop.slot(now)
            if t0 is None:
                t0 = slot
            t = slot - t0
            if r_next is not None and r_next[0] == slot:
                r, r_ahead = r_next[1], r_next[2]
            else:
                r, r_ahead = self._references(plan, t)
            tick = loop.tick(now, r_ahead)
            if not tick.ok:
                kind = "diverged" if tick.kind == "diverged" else tick.kind
                self._handover(f"{tick.kind}: {tick.reason}", kind)
                return
            u = tick.u
            sp = self._setpoint(u)
            self._send(sp)
            last_sp, last_send = sp, self.clock()
            new = tick.y is not None
            lat = (last_send - telem.pos_mono) * 1e6 if new else float("nan")
            if new:
                res.latency_us.append(lat)
            if not event:
                res.period_jitter_us.append((mono - slot) * 1e6)
            phase = plan.phase(t) if t <= plan.duration else "ground"
            r4 = r if r.shape[0] == 4 else r[[0, 1, 2, 5]]
            res.log.append(t=t, phase=phase, new_meas=new,
                           step_time=slot if event else telem.vehicle_time,
                           meas=telem.measurement(), meas_time=telem.pos_time,
                           ref=plan.scored_output(t) if phase in plan.scored else r4, plan=r4, u=u,
                           sector=self.ctl.sector, switches=self.ctl.switches, sigma=self.ctl.sigma,
                           x_hat=self.ctl.x_hat, sp=sp, latency_us=lat)
            # the next slot's references now, off the path from a sample to its setpoint
            r_next = (loop.next_t, *self._references(plan, loop.next_t - t0))
            # the touchdown leg presses the vehicle onto the ground (gs_core.flight_plan.flight_plan):
            # look for the ground once its reference is below it
            below = phase in ("touchdown", "ground") and r[2] < self._ground_z
            carried = self._carry.update(now, float(telem.vel[2]), float(u[0]), armed=below)
            if below:
                if self._on_ground(now, pressing=r[2] < telem.pos[2] - PRESS_MARGIN_M, carried=carried):
                    res.touchdown = ("plan complete, on the ground" if t >= plan.duration
                                     else "on the ground")
                    self._touchdown(hs)
                    return
            if t >= plan.duration:
                if ended_at is None:
                    ended_at = t
                if t - ended_at > PLAN_END_WAIT_S:
                    self._handover("the plan ended but the vehicle is not on the ground",
                                   "airborne-at-end")
                    return
        # not reached

    def _failsafe_reason(self, mono: float) -> tuple[str, str]:
        cfg, telem = self.cfg, self.telem
        if telem.fault:
            return f"{telem.fault} telemetry", "implausible"
        age = mono - telem.pos_mono
        if age > cfg.stale_timeout:
            return f"position telemetry stale for {age:.2f} s (stale_timeout {cfg.stale_timeout:g} s)", "stale"
        airborne = telem.armed and telem.pos[2] - self._ground_z > cfg.min_height
        if cfg.crosscheck and airborne:
            why = self.crosscheck.foreign(self.link.stats.get("rx_foreign_setpoint", 0))
            if not why and telem.target_count > self._target_seen:
                self._target_seen = telem.target_count
                q, thrust, t_arr = telem.target
                if t_arr > self._fly_t0 + 1.0:  # not a report from before the take-off
                    why = self.crosscheck.target(t_arr, q, thrust)
            if why:
                return why, "second-controller"
        return "", ""

    def _touchdown(self, hs, done: str = "landed; disarmed") -> None:
        """On the ground: idle setpoints and disarm until the HEARTBEAT shows it. An autopilot
        that refuses the disarm (ArduCopter under attitude setpoints with thrust: its land
        detector needs a descent demanded of its own position controller, so it never sees the
        landing) is put in its own LAND mode, on the ground, whose land detector confirms the
        landing and disarms it: still a normal landing. If it is still armed 5 s after the
        touchdown began (with the LAND mode: ``GROUND_LAND_WAIT_S`` after the switch to LAND),
        hand over (``disarm-refused``)."""
        res = self.result
        t0 = self.clock()
        last = -math.inf
        idle = self._idle()
        ground_land: Handover | None = None
        disarmed_at: float | None = None
        arm_cmd = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
        while True:
            self._pump(self.cfg.dt)
            now = self.clock()
            if ground_land is None:
                self._send(idle)
            else:
                ground_land.update(now)
            if self.telem.armed:
                disarmed_at = None
            elif disarmed_at is None:
                disarmed_at = now
            # disarmed: done once its land detector says ON_GROUND too (it may lag the disarm;
            # its report is what the outcome check reads), or LAND_REPORT_WAIT_S later
            if (disarmed_at is not None and now - t0 > 0.5
                    and (self.telem.landed_state in (mavlink.MAV_LANDED_STATE_ON_GROUND,
                                                     mavlink.MAV_LANDED_STATE_UNDEFINED)
                         or now - disarmed_at > LAND_REPORT_WAIT_S)):
                res.disarmed = True
                self._say(done + ("" if ground_land is None else " by its LAND mode"))
                return
            refused = self.link.acks.get(arm_cmd) not in (None, mavlink.MAV_RESULT_ACCEPTED,
                                                           mavlink.MAV_RESULT_IN_PROGRESS)
            if ground_land is None and refused and mode_command(self.telem.autopilot, "land") is not None:
                self._say(f"the autopilot refused the disarm (result {self.link.acks.get(arm_cmd)}) on the "
                          "ground: its LAND mode confirms the landing and disarms")
                res.touchdown += "; disarmed by the autopilot's LAND mode on the ground"
                ground_land = Handover(self.link, self.telem, action="land", now=now)
            elif ground_land is None and now - t0 > 0.5 and now - last >= 0.5:
                hs.disarm()
                last = now
            if self._stop and self._stops > 1:
                self._say("stopped on the ground before the disarm was confirmed")
                return
            if ground_land is None and now - t0 > 5.0:
                why = "the vehicle did not confirm disarming on the ground within 5 s"
            elif ground_land is not None and now - ground_land.t0 > GROUND_LAND_WAIT_S:
                why = (f"the vehicle's LAND mode did not disarm it on the ground within "
                       f"{GROUND_LAND_WAIT_S:g} s")
            else:
                continue
            res.disarm_refused = True
            self._handover(why, "disarm-refused")
            return

    def _handover(self, why: str, kind: str) -> None:
        """Stop streaming and let the autopilot land (module docstring)."""
        cfg, res, telem = self.cfg, self.result, self.telem
        if not res.failsafe_kind:
            res.failsafe_reason, res.failsafe_kind = why, kind
        level = mavlink.MAV_SEVERITY_INFO if kind == "stop" else mavlink.MAV_SEVERITY_CRITICAL
        self._say(f"{'FAILSAFE: ' if kind != 'stop' else ''}{why}: handing the vehicle to the "
                  f"autopilot ({cfg.failsafe_action})", level)
        stops0 = self._stops
        ho = Handover(self.link, telem, action=cfg.failsafe_action, hold_s=cfg.hold_s,
                      now=self.clock())
        if ho.stage == "unsupported":
            self._say("the vehicle's autopilot type is unknown: no landing mode to command; "
                      "relying on its own offboard-loss failsafe", mavlink.MAV_SEVERITY_CRITICAL)
        t0 = self.clock()
        deadline = t0 + cfg.land_timeout
        said = ""
        while True:
            self._pump(MAX_WAIT_S)
            now = self.clock()
            res.handover_stage = ho.update(now)
            if ho.log and ho.log[-1] != said:
                said = ho.log[-1]
                self._say(said)
            if not telem.armed and now - t0 > 0.2:
                res.disarmed = True
                res.touchdown = res.touchdown or f"the autopilot landed and disarmed ({ho.stage})"
                self._say("the autopilot landed the vehicle; disarmed")
                return
            if now - telem.hb_mono > cfg.link_timeout:
                res.link_lost = True
                self._say(f"no HEARTBEAT from the vehicle for {cfg.link_timeout:g} s: the link is lost; "
                          "the autopilot's own offboard-loss failsafe must bring it down "
                          "(docs/bridge.md)", mavlink.MAV_SEVERITY_EMERGENCY)
                return
            if self._stops > stops0:
                res.user_exit = True
                self._say("stop requested again: exiting; the autopilot keeps control")
                return
            if now > deadline:
                self._say(f"the vehicle is still armed {cfg.land_timeout:g} s after the hand-over",
                          mavlink.MAV_SEVERITY_ERROR)
                return
