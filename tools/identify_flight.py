"""The automatic identification manoeuvre of ``gsq identify --connect``.

On a connected vehicle (ArduCopter in GUIDED_NOGPS with GUID_OPTIONS bit 3, or PX4 in
OFFBOARD), over :class:`mavbridge.link.Link`, paced on the **vehicle's clock**
(ATTITUDE.time_boot_ms, so ArduCopter's ``--speedup`` shortens it), at 50 Hz of vehicle time:

1. stream level setpoints at zero thrust, switch mode, arm (each retried once a second);
2. climb to ``height`` (m) and hold it: a climb-rate loop (0.1 thrust per m/s, hover +- 0.15)
   under a height loop (1 /s, -1..1.5 m/s), a PD on the horizontal position (tilt <= 8 deg)
   for roll and pitch;
3. per axis a doublet of ``amplitude`` (roll: +A for ``step`` s, -A for ``step`` s, level; the
   same for pitch; yaw: +2A for 2 ``step``, back), each followed by ``settle`` s of hold; then a
   thrust doublet of +-``thrust_step`` with the height loop open;
4. then, or at once when any limit is crossed (tilt above ``amplitude`` + 15 deg, height
   outside ``height +- band`` after the climb, more than ``max_distance`` m from the take-off
   point, ``max_time`` s of vehicle time, no ATTITUDE for 2 s of wall time, Ctrl-C), it
   hands the vehicle back to the autopilot's own LAND mode (ArduCopter LAND, DO_SET_MODE
   custom mode 9; PX4 AUTO.LAND, DO_SET_MODE 1, 4, 6) and waits until the vehicle disarms.

What was sent (vehicle time of sending, MAVLink roll, pitch, yaw, thrust) and what came back
(ATTITUDE, LOCAL_POSITION_NED on their ``time_boot_ms``) are returned as a
:class:`gs_core.identify.IdentifyData` in the model frame. The fitted delay is therefore from
the setpoint leaving us to the attitude being measured on the vehicle: uplink latency plus the
autopilot's own delay, not the telemetry's downlink latency.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from gs_core.identify import IdentifyData
from mavwire import frames
from mavbridge.link import Link, mavlink as M
from mavwire.modes import ARDUCOPTER, px4_mode

__all__ = ["ManoeuvreConfig", "ManoeuvreError", "fly_manoeuvre"]

G = 9.81
_RATE = 50.0


class ManoeuvreError(RuntimeError):
    """The manoeuvre could not start or was aborted before it produced data."""


@dataclass(frozen=True)
class ManoeuvreConfig:
    """Limits and sizes of the manoeuvre (module docstring); SI units, angles in degrees."""

    height: float = 5.0
    amplitude: float = 10.0
    step: float = 1.0
    settle: float = 3.0
    thrust_step: float = 0.05
    band: float = 3.0
    max_distance: float = 15.0
    max_time: float = 120.0
    arm_timeout: float = 90.0
    land_timeout: float = 90.0
    speedup: float = 1.0
    hover_guess: float | None = None

    def __post_init__(self) -> None:
        for k in ("height", "amplitude", "step", "settle", "thrust_step", "band", "max_distance",
                  "max_time", "arm_timeout", "land_timeout", "speedup"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"identify: {k.replace('_', '-')} must be a number > 0, got {v!r}")
        if self.amplitude > 20.0:
            raise ValueError(f"identify: amplitude {self.amplitude} deg is beyond the 20 deg this "
                             "manoeuvre allows")
        if self.thrust_step > 0.15:
            raise ValueError(f"identify: thrust-step {self.thrust_step} is beyond 0.15")
        if self.height < 2.0:
            raise ValueError(f"identify: height {self.height} m is below the 2 m safe minimum")
        if self.band >= self.height:
            raise ValueError(f"identify: band {self.band} m must be below the height {self.height} m")
        if self.hover_guess is not None and not 0.05 < self.hover_guess < 0.95:
            raise ValueError(f"identify: hover guess must be in (0.05, 0.95), got {self.hover_guess}")


def _program(cfg: ManoeuvreConfig):
    """[(name, duration s, roll deg, pitch deg, yaw offset deg, thrust offset or None)] after
    the climb; ``None`` angles mean "position hold", ``None`` thrust "height hold"."""
    A, T, S = cfg.amplitude, cfg.step, cfg.settle
    return [("hold", S, None, None, 0.0, None),
            ("roll+", T, A, 0.0, 0.0, None), ("roll-", T, -A, 0.0, 0.0, None),
            ("level", 0.5, 0.0, 0.0, 0.0, None), ("hold", S, None, None, 0.0, None),
            ("pitch+", T, 0.0, A, 0.0, None), ("pitch-", T, 0.0, -A, 0.0, None),
            ("level", 0.5, 0.0, 0.0, 0.0, None), ("hold", S, None, None, 0.0, None),
            ("yaw+", 2 * T, 0.0, 0.0, 2 * A, None), ("yaw0", 2 * T, 0.0, 0.0, 0.0, None),
            ("hold", S, None, None, 0.0, None),
            ("thrust+", 0.8 * T, 0.0, 0.0, 0.0, cfg.thrust_step),
            ("thrust-", 0.8 * T, 0.0, 0.0, 0.0, -cfg.thrust_step),
            ("hold", S, None, None, 0.0, None)]


class _Vehicle:
    """The vehicle as the telemetry shows it, and its clock."""

    def __init__(self, speedup: float) -> None:
        self.speedup = speedup
        self.autopilot = None
        self.armed = False
        self.custom_mode = None
        self.t_ms = None          # last ATTITUDE / LOCAL_POSITION_NED time_boot_ms
        self.t_mono = None        # when it arrived
        self.att = None           # (roll, pitch, yaw) rad NED
        self.pos = None           # (x, y, z) NED
        self.vel = None
        self.params: dict = {}
        self.texts: list[str] = []
        self.rec_att: list = []
        self.rec_pos: list = []

    def now(self) -> float | None:
        """Vehicle time now, s (the newest stamp advanced by the wall clock x speedup)."""
        if self.t_ms is None:
            return None
        return self.t_ms / 1000.0 + (time.monotonic() - self.t_mono) * self.speedup

    def take(self, msg) -> None:
        t = msg.get_type()
        if t == "HEARTBEAT":
            if self.autopilot is None:
                self.autopilot = msg.autopilot
            self.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            self.custom_mode = msg.custom_mode
        elif t == "ATTITUDE":
            self._stamp(msg.time_boot_ms)
            self.att = (msg.roll, msg.pitch, msg.yaw)
            self.rec_att.append((msg.time_boot_ms / 1000.0, msg.roll, msg.pitch, msg.yaw))
        elif t == "LOCAL_POSITION_NED":
            self._stamp(msg.time_boot_ms)
            self.pos = (msg.x, msg.y, msg.z)
            self.vel = (msg.vx, msg.vy, msg.vz)
            self.rec_pos.append((msg.time_boot_ms / 1000.0, msg.x, msg.y, msg.z))
        elif t == "PARAM_VALUE":
            pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            self.params[pid.rstrip("\x00")] = float(msg.param_value)
        elif t == "STATUSTEXT":
            self.texts.append(str(msg.text))

    def _stamp(self, ms: int) -> None:
        if self.t_ms is None or ms >= self.t_ms:
            self.t_ms = ms
            self.t_mono = time.monotonic()


def _quat(roll: float, pitch: float, yaw: float):
    th, ph, ps = frames.model_euler_from_mavlink(roll, pitch, yaw)
    return [float(v) for v in frames.quat_ned_frd_from_model(th, ph, ps)]


def _increasing(rows):
    """The rows whose time (column 0) is later than every earlier row's: the setpoints' times are
    the vehicle clock extrapolated by the wall clock, which runs ahead of a loaded SITL and steps
    back at its next stamp, by more than one sample (a filter against the previous row only
    let such runs through, and the identification refused the times)."""
    t = rows[:, 0]
    before = np.maximum.accumulate(np.concatenate([[-np.inf], t[:-1]]))
    return rows[t > before]


def fly_manoeuvre(connect: str, cfg: ManoeuvreConfig, *, tlog: str | None = None,
                  say=print) -> tuple[IdentifyData, dict]:
    """Fly the manoeuvre (module docstring) and return the recorded data and a summary.

    Raises
    ------
    ManoeuvreError
        No vehicle, refused mode or arming, GUID_OPTIONS without bit 3, or an abort before
        any step was flown. An abort after some steps returns what was recorded (the summary
        says why it ended).
    """
    link = Link(connect, source_system=255, source_component=190, tlog=tlog)
    v = _Vehicle(cfg.speedup)
    summary: dict = {"connect": connect, "aborted": None, "phases": []}
    sent: list = []
    try:
        _fly(link, v, cfg, sent, summary, say)
    finally:
        link.close()
    if len(sent) < 20 or len(v.rec_att) < 20:
        raise ManoeuvreError(f"too little data recorded ({len(sent)} setpoints, "
                             f"{len(v.rec_att)} ATTITUDE): {summary.get('aborted') or 'no flight'}")
    s = np.array(sent, dtype=float)
    a = np.array(v.rec_att, dtype=float)
    a, s = _increasing(a), _increasing(s)
    th_s, ph_s, ps_s = frames.model_euler_from_mavlink(s[:, 1], s[:, 2], s[:, 3])
    th_a, ph_a, ps_a = frames.model_euler_from_mavlink(a[:, 1], a[:, 2], a[:, 3])
    t_pos = pos = None
    if len(v.rec_pos) >= 20:
        p = np.array(v.rec_pos, dtype=float)
        p = _increasing(p)
        t_pos, pos = p[:, 0], frames.ned_to_enu(p[:, 1:4])
    win = summary.get("window")
    data = IdentifyData(t_att=a[:, 0], att=np.column_stack([th_a, ph_a, ps_a]), t_sp=s[:, 0],
                        sp=np.column_stack([th_s, ph_s, ps_s]), thrust=s[:, 4], t_pos=t_pos,
                        pos=pos, window=tuple(win) if win else None)
    return data, summary


def _fly(link: Link, v: _Vehicle, cfg: ManoeuvreConfig, sent: list, summary: dict, say) -> None:
    def pump(timeout: float = 0.0) -> None:
        link.wait_readable(timeout)
        for r in link.poll():
            v.take(r.msg)
        link.heartbeat(time.monotonic())

    # -- find the vehicle ----------------------------------------------------------
    end = time.monotonic() + 15.0
    while v.autopilot is None or v.t_ms is None:
        if time.monotonic() > end:
            raise ManoeuvreError(f"no vehicle with ATTITUDE on {link.connect} within 15 s")
        if v.autopilot is not None:
            for mid in (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
                link.set_message_interval(mid, _RATE)
        pump(0.3)
    for mid in (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
        link.set_message_interval(mid, _RATE)
    px4 = v.autopilot == M.MAV_AUTOPILOT_PX4
    ardu = v.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    if not (px4 or ardu):
        raise ManoeuvreError(f"autopilot {v.autopilot} is neither PX4 (12) nor ArduPilot (3)")
    summary["autopilot"] = "px4" if px4 else "ardupilot"
    hover_name = "MPC_THR_HOVER" if px4 else "MOT_THST_HOVER"
    want = [hover_name] + ([] if px4 else ["GUID_OPTIONS"])
    end = time.monotonic() + 5.0
    while any(n not in v.params for n in want) and time.monotonic() < end:
        for n in want:
            if n not in v.params:
                link.mav.param_request_read_send(link.target_system, link.target_component,
                                                 n.encode(), -1)
        pump(0.5)
    if ardu:
        go = v.params.get("GUID_OPTIONS")
        if go is None:
            raise ManoeuvreError("ArduPilot did not answer GUID_OPTIONS")
        if not int(go) & 8:
            raise ManoeuvreError(f"ArduPilot GUID_OPTIONS = {int(go)}: bit 3 (value 8) is not set, "
                                 "so thrust would be read as a climb rate; set GUID_OPTIONS to "
                                 "include 8")
    hover = cfg.hover_guess or v.params.get(hover_name) or 0.5
    summary["hover_guess"] = hover
    say(f"gsq identify: {summary['autopilot']} (sysid {link.target_system}); hover guess "
        f"{hover:.3f}; mode, arm, climb to {cfg.height:g} m")
    mode_cmd = ((M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0) if px4 else
                (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUCOPTER["GUIDED_NOGPS"]))
    mode_ok = ((lambda: (v.custom_mode or 0) & 0x00FF0000 == px4_mode("OFFBOARD")) if px4 else
               (lambda: v.custom_mode == ARDUCOPTER["GUIDED_NOGPS"]))
    land_cmd = ((M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 6) if px4 else
                (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUCOPTER["LAND"]))
    land_ok = ((lambda: v.custom_mode == px4_mode("AUTO", "LAND")) if px4 else
               (lambda: v.custom_mode == ARDUCOPTER["LAND"]))
    period = 1.0 / _RATE
    yaw0 = v.att[2]
    state = {"phase": "arm", "t0": v.now(), "i": -1, "p0": None, "z_ref": None, "flown": 0}
    program = _program(cfg)
    last_cmd = -math.inf
    t_start = v.now()
    next_send = time.monotonic()
    aborted = None
    error = None
    try:
        while True:
            pump(max(0.0, next_send - time.monotonic()))
            if time.monotonic() < next_send:
                continue
            next_send += period / cfg.speedup
            if time.monotonic() - v.t_mono > 2.0:
                aborted = "no telemetry for 2 s"
                break
            now = v.now()
            ph = state["phase"]
            roll = pitch = 0.0
            yaw = yaw0
            thrust = 0.0
            if ph == "arm":
                if now - state["t0"] > cfg.arm_timeout:
                    raise ManoeuvreError(f"mode/arming not accepted within {cfg.arm_timeout:g} s "
                                         f"(vehicle time); last texts: {v.texts[-3:]}")
                if time.monotonic() - last_cmd > 1.0 and now - t_start > 1.0:
                    last_cmd = time.monotonic()
                    if not mode_ok():
                        link.command_long(M.MAV_CMD_DO_SET_MODE, *mode_cmd)
                    elif not v.armed:
                        link.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                if mode_ok() and v.armed and v.pos is not None:
                    state.update(phase="climb", t0=now, p0=v.pos)
                    say("gsq identify: armed, climbing")
            else:
                h = -v.pos[2] + state["p0"][2]
                vz = -v.vel[2]
                dist = math.hypot(v.pos[0] - state["p0"][0], v.pos[1] - state["p0"][1])
                tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(v.att[0]) * math.cos(v.att[1])))))
                why = None
                if tilt > cfg.amplitude + 15.0:
                    why = f"tilt {tilt:.1f} deg above {cfg.amplitude + 15.0:g}"
                elif dist > cfg.max_distance:
                    why = f"{dist:.1f} m from the take-off point (limit {cfg.max_distance:g})"
                elif now - t_start > cfg.max_time:
                    why = f"{cfg.max_time:g} s of vehicle time"
                elif ph != "climb" and abs(h - cfg.height) > cfg.band:
                    why = f"height {h:.2f} m outside {cfg.height:g} +- {cfg.band:g} m"
                elif ph == "climb" and now - state["t0"] > 30.0:
                    why = f"no climb to {cfg.height:g} m in 30 s (height {h:.2f} m)"
                if why:
                    aborted = why
                    break
                if ph == "climb":
                    thrust = _height_hold(hover, cfg.height, h, vz)
                    roll, pitch = _hold_tilt(v, state["p0"], yaw0)
                    if h >= cfg.height - 0.3:
                        state.update(phase="prog", t0=now, i=0, z_ref=cfg.height)
                        summary["window"] = [now, None]
                else:
                    name, dur, r_d, p_d, y_d, dthr = program[state["i"]]
                    if now - state["t0"] >= dur:
                        state["i"] += 1
                        state["t0"] = now
                        summary["phases"].append((name, now))
                        state["flown"] += 1
                        if state["i"] >= len(program):
                            break
                        name, dur, r_d, p_d, y_d, dthr = program[state["i"]]
                    if r_d is None:
                        roll, pitch = _hold_tilt(v, state["p0"], yaw0)
                    else:
                        roll, pitch = math.radians(r_d), math.radians(p_d)
                    yaw = yaw0 + math.radians(y_d)
                    if dthr is None:
                        thrust = _height_hold(hover, cfg.height, h, vz)
                    else:
                        thrust = hover + dthr
            link.mav.set_attitude_target_send(int(now * 1000) & 0xFFFFFFFF, link.target_system,
                                              link.target_component, 7, _quat(roll, pitch, yaw),
                                              0.0, 0.0, 0.0, float(thrust))
            if state["phase"] != "arm":
                sent.append((now, roll, pitch, yaw, thrust))
    except KeyboardInterrupt:
        aborted = "interrupted (Ctrl-C)"
    except Exception as e:   # whatever went wrong, a flying vehicle is handed back first
        error = e
        aborted = str(e) if isinstance(e, ManoeuvreError) else f"internal error: {e!r}"
    if "window" in summary:
        summary["window"][1] = v.now()
    summary["aborted"] = aborted
    if aborted:
        say(f"gsq identify: ABORT: {aborted}; handing back to the autopilot's LAND mode")
    else:
        say("gsq identify: manoeuvre done; LAND")
    if v.armed:
        _land(link, v, cfg, land_cmd, land_ok, pump, summary, say)
    summary["texts"] = v.texts[-10:]
    if error is not None:
        raise error if isinstance(error, ManoeuvreError) else ManoeuvreError(aborted)


def _height_hold(hover: float, h_ref: float, h: float, vz: float) -> float:
    """Thrust of a climb-rate loop (0.1 per m/s) on a height loop (1 /s, -1..1.5 m/s)."""
    vz_ref = min(max(1.0 * (h_ref - h), -1.0), 1.5)
    return min(max(hover + 0.1 * (vz_ref - vz), hover - 0.15), min(hover + 0.15, 0.95))


def _hold_tilt(v: _Vehicle, p0, yaw0: float) -> tuple[float, float]:
    """(roll, pitch) rad of a PD on the horizontal position about ``p0`` (NED), <= 8 deg."""
    an = -0.6 * (v.pos[0] - p0[0]) - 1.2 * v.vel[0]
    ae = -0.6 * (v.pos[1] - p0[1]) - 1.2 * v.vel[1]
    c, s = math.cos(yaw0), math.sin(yaw0)
    fwd, right = c * an + s * ae, -s * an + c * ae
    lim = math.radians(8.0)
    return (min(max(right / G, -lim), lim), min(max(-fwd / G, -lim), lim))


def _land(link, v, cfg, land_cmd, land_ok, pump, summary, say) -> None:
    t0 = v.now()
    last = -math.inf
    while v.armed:
        pump(0.05)
        now = v.now()
        if time.monotonic() - v.t_mono > 10.0:
            summary["landing"] = "telemetry lost while landing"
            say("gsq identify: telemetry lost while landing: check the vehicle")
            return
        if now - t0 > cfg.land_timeout:
            summary["landing"] = f"still armed {cfg.land_timeout:g} s after LAND"
            say(f"gsq identify: still armed {cfg.land_timeout:g} s after LAND: check the vehicle")
            return
        if not land_ok() and time.monotonic() - last > 1.0:
            last = time.monotonic()
            link.command_long(M.MAV_CMD_DO_SET_MODE, *land_cmd)
    summary["landing"] = f"disarmed {v.now() - t0:.1f} s after LAND"
    say(f"gsq identify: {summary['landing']}")
