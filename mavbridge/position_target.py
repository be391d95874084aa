"""Fly a reference with the autopilot's *own* position controller (SET_POSITION_TARGET_LOCAL_NED).

The comparison path for the bridge: the same flight plan (:func:`gs_core.flight_plan.flight_plan`:
take-off, hold, mission, settle) given to ArduCopter's GUIDED or PX4's OFFBOARD position
controller as position targets at a fixed rate of *vehicle* time, then the autopilot's own
landing mode. Frames through :mod:`mavwire.frames` (ENU -> NED, model yaw -> MAVLink yaw).

Targets (:func:`position_target`), MAV_FRAME_LOCAL_NED:

- ``feedforward=False``: position and yaw (``TYPE_MASK_POS_YAW``: velocity, acceleration and
  yaw rate ignored): the autopilot's position controller alone;
- ``feedforward=True``: position, velocity, acceleration, yaw and yaw rate (``type_mask`` 0).

A flight (:class:`PositionTargetFlight`):

``connect``    our HEARTBEAT, lock onto the vehicle, LOCAL_POSITION_NED and ATTITUDE at 50 Hz
               and EXTENDED_SYS_STATE at 2 Hz (:func:`mavbridge.telemetry.acquire`);
``handshake``  PX4: targets holding the ground position streamed first, then OFFBOARD, then arm
               (:class:`mavbridge.profiles.PX4Handshake`); ArduCopter: GUIDED (mode 4), arm
               (:class:`ArduCopterGuidedHandshake`), then MAV_CMD_NAV_TAKEOFF to the height of
               the mission's first point (ArduCopter ignores position targets on the ground);
``plan``       one target per period of vehicle time (``rate_hz``, 50 Hz) from the plan's
               take-off, hold, mission and settle legs; plan time is vehicle time;
``land``       DO_SET_MODE to LAND (ArduCopter 9) / AUTO.LAND (PX4) until the HEARTBEAT shows
               it, then wait until the HEARTBEAT shows the vehicle disarmed (both disarm
               themselves after touching down).

Every timeout is in vehicle time (ArduCopter's ``--speedup`` and PX4's speed factor shorten a
flight), except the staleness watchdog, which is on the wall clock: position telemetry older
than ``stale_timeout`` wall seconds while flying hands the vehicle to its landing mode at once.
A stop request (SIGINT, :meth:`PositionTargetFlight.request_stop`) does the same.

``silence=(t, duration)`` stops streaming at plan time ``t`` for ``duration`` seconds of vehicle
time (a dead companion computer), recording what the autopilot does on its own (phase
``silent``), and then lands: the failsafe test.

The flight writes the usual ``BASE.tlog`` (through :class:`~mavbridge.link.Link`) and a
``BASE.csv`` with the first columns of the bridge's CSV (``t, phase, step_time, new_meas,
meas_*, meas_time, ref_*``) plus velocities, the mode and the arming state, so that
:mod:`mavbridge.outcome_check` reads both alike.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gs_core.flight_plan import flight_plan
from gs_core.reference import FlatSample, Trajectory
from gs_core.step_shaping import STEP_ACCEL
from mavwire import frames
from mavwire.modes import ARDUCOPTER, arducopter_mode_name, px4_mode, px4_mode_name

from .flightlog import COLUMNS as BRIDGE_COLUMNS
from .flightlog import write_csv
from .link import Link, mavlink
from .profiles import Handshake, HandshakeError, make_handshake
from .telemetry import Telemetry, acquire

__all__ = ["PositionTarget", "position_target", "TYPE_MASK_POS_YAW", "TYPE_MASK_FULL",
           "ArduCopterGuidedHandshake", "FlyConfig", "FlightRecord", "PositionTargetFlight",
           "CSV_COLUMNS", "land_mode", "mode_name", "PROFILES", "fly_and_check"]

PROFILES = ("ardupilot", "px4")

#: POSITION_TARGET_TYPEMASK: ignore velocity (8, 16, 32), acceleration (64, 128, 256), yaw rate (2048)
TYPE_MASK_POS_YAW = 8 | 16 | 32 | 64 | 128 | 256 | 2048
#: use position, velocity, acceleration, yaw and yaw rate
TYPE_MASK_FULL = 0

#: the CSV: the bridge's first columns (same names, same meaning), then our own
CSV_COLUMNS = list(BRIDGE_COLUMNS[:13]) + ["meas_vx", "meas_vy", "meas_vz", "ref_vx", "ref_vy", "ref_vz",
                                            "plan_x", "plan_y", "plan_z", "plan_psi", "mode", "armed"]
assert CSV_COLUMNS[:13] == ["t", "phase", "step_time", "new_meas", "meas_x", "meas_y", "meas_z", "meas_psi",
                            "meas_time", "ref_x", "ref_y", "ref_z", "ref_psi"]


@dataclass(frozen=True)
class PositionTarget:
    """The fields of SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED, SI, rad)."""

    pos: tuple[float, float, float]
    vel: tuple[float, float, float]
    acc: tuple[float, float, float]
    yaw: float
    yaw_rate: float
    type_mask: int


def _tuple3(v) -> tuple[float, float, float]:
    return tuple(float(x) for x in v)


def position_target(s: FlatSample, *, feedforward: bool) -> PositionTarget:
    """The target for a flat sample of the reference (world ENU, model yaw).

    Parameters
    ----------
    s : FlatSample
        Position, velocity, acceleration (ENU) and yaw, yaw rate (model, unwrapped).
    feedforward : bool
        Send velocity, acceleration and yaw rate too (else position and yaw only).
    """
    _, _, yaw = frames.mavlink_euler_from_model(0.0, 0.0, s.psi)
    if not feedforward:
        zero = (0.0, 0.0, 0.0)
        return PositionTarget(_tuple3(frames.enu_to_ned(s.p)), zero, zero, float(yaw), 0.0,
                              TYPE_MASK_POS_YAW)
    return PositionTarget(_tuple3(frames.enu_to_ned(s.p)), _tuple3(frames.enu_to_ned(s.v)),
                          _tuple3(frames.enu_to_ned(s.a)), float(yaw),
                          float(frames.mavlink_yaw_rate_from_model(s.psi_dot)), TYPE_MASK_FULL)


def _hold(p_enu, psi: float) -> FlatSample:
    return FlatSample(p=p_enu, v=(0.0, 0.0, 0.0), a=(0.0, 0.0, 0.0), psi=psi, psi_dot=0.0, psi_ddot=0.0)


class ArduCopterGuidedHandshake(Handshake):
    """ArduCopter: GUIDED (mode 4) until the HEARTBEAT shows it, then arm (retries and the
    timeout of :class:`mavbridge.profiles.Handshake`)."""

    name = "ardupilot-guided"

    def update(self) -> str:
        self.ticks += 1
        self._check_timeout()
        mode_ok = self.telem.custom_mode == ARDUCOPTER["GUIDED"]
        return self._mode_then_arm(mode_ok, lambda: self._retry(
            mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUCOPTER["GUIDED"]))


def land_mode(profile: str) -> tuple[int, tuple[float, ...]]:
    """(custom_mode as the HEARTBEAT shows it, DO_SET_MODE params) of the landing mode."""
    if profile == "px4":
        return px4_mode("AUTO", "LAND"), (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 6)
    return ARDUCOPTER["LAND"], (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUCOPTER["LAND"])


def mode_name(profile: str, custom_mode: int) -> str:
    return px4_mode_name(custom_mode) if profile == "px4" else arducopter_mode_name(custom_mode)


@dataclass(frozen=True)
class FlyConfig:
    """Settings of a position-target flight (times in vehicle seconds unless named wall).

    Attributes
    ----------
    profile : {"ardupilot", "px4"}
    feedforward : bool
        Velocity, acceleration and yaw rate in the targets (else position and yaw).
    rate_hz : float
        Targets per second of vehicle time.
    telemetry_hz : float
        LOCAL_POSITION_NED and ATTITUDE rate requested.
    climb_rate, descent_rate : float
        Of the plan's take-off leg (m/s, average); descent_rate only sizes the landing timeout.
    hold : float
        Seconds at rest before and after the mission.
    run_accel : float
        Mean acceleration of the plan's run-in and run-out legs, m/s^2 (>= 0; 0: none), as
        ``gsq fly``'s: both fly the same plan.
    step_accel : float
        Peak vertical acceleration of the plan's transitions for the mission's height steps,
        m/s^2 (>= 0; 0: the steps), as ``gsq fly``'s; tracking is scored against the steps.
    takeoff_timeout, handshake_timeout, land_timeout : float
        Vehicle seconds; land_timeout is added to height / descent_rate.
    connect_timeout, stale_timeout : float
        Wall seconds.
    silence : tuple or None
        (plan time, duration): stop streaming there, watch, then land.
    """

    profile: str = "px4"
    feedforward: bool = True
    rate_hz: float = 50.0
    telemetry_hz: float = 50.0
    climb_rate: float = 1.0
    descent_rate: float = 0.5
    hold: float = 2.0
    run_accel: float = 1.0
    step_accel: float = STEP_ACCEL
    takeoff_timeout: float = 30.0
    handshake_timeout: float = 20.0
    land_timeout: float = 30.0
    connect_timeout: float = 30.0
    stale_timeout: float = 2.0
    silence: tuple | None = None

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f"profile must be one of {PROFILES}, got {self.profile!r}")
        for name in ("rate_hz", "telemetry_hz", "climb_rate", "descent_rate", "hold", "takeoff_timeout",
                     "handshake_timeout", "land_timeout", "connect_timeout", "stale_timeout"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if self.silence is not None and (len(self.silence) != 2 or not all(
                math.isfinite(float(v)) and float(v) >= 0 for v in self.silence)):
            raise ValueError(f"silence must be (plan time, duration) >= 0, got {self.silence!r}")
        for name in ("run_accel", "step_accel"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")


@dataclass
class FlightRecord:
    """What happened: the outcome as *this loop* saw it (check it with
    :mod:`mavbridge.outcome_check`; never trust it alone), messages and the CSV rows."""

    outcome: str = "not started"   # "landed" (disarmed after the landing mode), "not disarmed", "aborted"
    reason: str = ""
    disarmed: bool = False
    plan_duration: float = 0.0
    mission_start: float = 0.0
    mission_end: float = 0.0
    wall_s: float = 0.0
    vehicle_s: float = 0.0
    steps: int = 0
    skipped: int = 0               # periods skipped to catch up with the vehicle's clock
    messages: list = field(default_factory=list)
    rows: list = field(default_factory=list)
    events: dict = field(default_factory=dict)

    def write_csv(self, path: str | Path) -> None:
        write_csv(path, CSV_COLUMNS, self.rows)


class PositionTargetFlight:
    """Fly ``mission`` (a :class:`~gs_core.reference.Trajectory`) with the autopilot's own
    position controller over ``link``; :meth:`run` returns a :class:`FlightRecord`."""

    def __init__(self, cfg: FlyConfig, link: Link, mission: Trajectory, *, echo=None) -> None:
        self.cfg, self.link, self.mission = cfg, link, mission
        self.telem = Telemetry()
        self.echo = echo
        self.record = FlightRecord()
        self._stop = ""

    def request_stop(self, why: str = "stop requested") -> None:
        """Hand the vehicle to its landing mode at the next step (signal handlers call this)."""
        self._stop = why

    # -- helpers -------------------------------------------------------------------
    def _say(self, text: str) -> None:
        self.record.messages.append(text)
        if self.echo is not None:
            self.echo(f"gsq autopilot fly: {text}")

    def _vclock(self) -> float:
        return self.telem.vehicle_time

    def _drain(self) -> None:
        for rx in self.link.poll():
            self.telem.update(rx)

    def _row(self, t: float, phase: str, step_us: int, new: bool, ref: FlatSample | None,
             scored=None) -> None:
        """One CSV row: ``ref`` the target sent (None: none), ``scored`` the reference tracking
        is scored against (default: the target's position and yaw)."""
        tm = self.telem
        r = ([*ref.p.tolist(), ref.psi, *ref.v.tolist()] if ref is not None else [math.nan] * 7)
        score = r[:4] if scored is None else list(scored)
        self.record.rows.append([t, phase, step_us * 1e-6, int(new), *tm.pos.tolist(), tm.euler[2], tm.pos_time,
                                 *score, *tm.vel.tolist(), *r[4:], *r[:4],
                                 mode_name(self.cfg.profile, tm.custom_mode), int(tm.armed)])

    # -- the flight ------------------------------------------------------------------
    def run(self) -> FlightRecord:
        t_wall = time.monotonic()
        try:
            self._run()
        finally:
            self.record.wall_s = time.monotonic() - t_wall
        return self.record

    def _run(self) -> None:
        cfg, link, tm, rec = self.cfg, self.link, self.telem, self.record
        streams = {mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: cfg.telemetry_hz,
                   mavlink.MAVLINK_MSG_ID_ATTITUDE: cfg.telemetry_hz,
                   mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0}
        acquire(link, tm, streams, timeout=cfg.connect_timeout)
        for msg_id, hz in streams.items():  # acquire may return before it asked (position already streaming)
            link.set_message_interval(msg_id, hz)
        # the autopilot's own attitude target, for the log only (its tilt spectrum: gsq bench)
        link.set_message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET, cfg.telemetry_hz)
        v_start = tm.vehicle_time
        ground = tm.pos.copy()
        psi0 = float(tm.euler[2])
        self._say(f"connected to system {link.target_system}; ground ({', '.join(f'{v:.2f}' for v in ground)})"
                  f" m ENU, mode {mode_name(cfg.profile, tm.custom_mode)}")
        first = self.mission.flat(0.0)
        hold_ground = position_target(_hold(ground, psi0), feedforward=False)
        if cfg.profile == "px4":
            hs = make_handshake("px4", link, tm, rate_hz=cfg.rate_hz, timeout=cfg.handshake_timeout,
                                clock=self._vclock)
        else:
            hs = ArduCopterGuidedHandshake(link, tm, rate_hz=cfg.rate_hz, timeout=cfg.handshake_timeout,
                                           clock=self._vclock)
        land_custom, land_params = land_mode(cfg.profile)
        period_us = round(1e6 / cfg.rate_hz)
        next_us = tm.vehicle_us
        phase = "handshake"
        plan = None
        plan_end = 0.0
        t0_us = 0
        takeoff_t0 = 0.0
        last_cmd = -math.inf
        land_t0 = land_budget = 0.0
        silent_t0 = None
        last_target = hold_ground if cfg.profile == "px4" else None
        last_send = -math.inf
        last_pos_count = tm.pos_count

        def to_land(vt: float, why: str) -> None:
            nonlocal phase, land_t0, land_budget
            phase, land_t0 = "land", vt
            land_budget = max(float(tm.pos[2] - ground[2]), 0.0) / cfg.descent_rate
            self._say(f"{why}: switching to {mode_name(cfg.profile, land_custom)}")

        while True:
            if tm.vehicle_us < next_us:  # nothing to do until telemetry moves the vehicle clock on
                link.wait_readable(0.01)
            self._drain()
            now = time.monotonic()
            link.heartbeat(now)
            streaming = last_target is not None and phase in ("handshake", "plan") and silent_t0 is None
            if tm.vehicle_us < next_us:
                if streaming and now - last_send > 0.1:  # keep the stream alive if telemetry pauses
                    link.send_position_target(last_target, int(tm.vehicle_time * 1000))
                    last_send = now
                if phase in ("nav_takeoff", "plan", "silent", "land") and now - tm.pos_mono > cfg.stale_timeout:
                    # no vehicle time without telemetry: command the landing on the wall clock
                    if phase != "land":
                        rec.reason = f"position telemetry stale for {cfg.stale_timeout:g} s (wall)"
                        to_land(tm.vehicle_time, rec.reason)
                    if now - last_cmd > 1.0:
                        last_cmd = now
                        link.command_long(mavlink.MAV_CMD_DO_SET_MODE, *land_params)
                    if now - tm.pos_mono > 10 * cfg.stale_timeout:
                        rec.outcome = "aborted"
                        self._say(f"no telemetry for {10 * cfg.stale_timeout:g} s: giving up (landing commanded)")
                        return
                continue
            step_us = next_us
            next_us += period_us
            if tm.vehicle_us - next_us > 5 * period_us:  # far behind (a pause, a loaded machine): catch up
                rec.skipped += (tm.vehicle_us - next_us) // period_us + 1
                next_us = tm.vehicle_us + period_us
            vt = step_us * 1e-6
            new = tm.pos_count != last_pos_count
            last_pos_count = tm.pos_count
            rec.steps += 1
            target = None

            if self._stop and phase == "handshake":
                rec.outcome, rec.reason = "aborted", self._stop
                self._say(f"{self._stop} before take-off")
                if tm.armed:
                    hs.disarm()
                return
            if self._stop and phase in ("nav_takeoff", "plan", "silent"):
                rec.reason = self._stop
                to_land(vt, self._stop)
                self._stop = ""

            if phase == "handshake":
                target = hold_ground if cfg.profile == "px4" else None
                try:
                    done = hs.update() == "done"
                except HandshakeError as e:
                    rec.outcome, rec.reason = "aborted", str(e)
                    self._say(str(e))
                    if tm.armed:
                        hs.disarm()
                    return
                if done:
                    rec.events["armed_s"] = vt - v_start
                    self._say(f"armed in {mode_name(cfg.profile, tm.custom_mode)} after {vt - v_start:.1f} s")
                    if cfg.profile == "px4":
                        phase = "plan"
                    else:
                        phase, takeoff_t0 = "nav_takeoff", vt
                        link.acks.pop(mavlink.MAV_CMD_NAV_TAKEOFF, None)
            if phase == "nav_takeoff":
                alt = max(float(first.p[2] - ground[2]), 1.0)
                acked = link.acks.get(mavlink.MAV_CMD_NAV_TAKEOFF) == mavlink.MAV_RESULT_ACCEPTED
                if not acked and now - last_cmd > 1.0:
                    last_cmd = now
                    link.command_long(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, alt)
                if tm.pos[2] - ground[2] >= alt - 0.25:
                    rec.events["takeoff_s"] = vt - takeoff_t0
                    self._say(f"NAV_TAKEOFF reached {tm.pos[2] - ground[2]:.2f} m in {vt - takeoff_t0:.1f} s")
                    phase = "plan"
                elif vt - takeoff_t0 > cfg.takeoff_timeout or (not tm.armed and vt - takeoff_t0 > 2.0):
                    rec.outcome = "aborted"
                    rec.reason = (f"take-off to {alt:.1f} m not reached within {cfg.takeoff_timeout:g} s "
                                  f"(height {tm.pos[2] - ground[2]:.2f} m, armed {tm.armed}, "
                                  f"NAV_TAKEOFF ack {link.acks.get(mavlink.MAV_CMD_NAV_TAKEOFF)})")
                    to_land(vt, rec.reason)
            if phase == "plan" and plan is None:  # from the ground (PX4), from the take-off height (ArduCopter)
                airborne = cfg.profile == "ardupilot"
                plan = flight_plan(self.mission, tm.pos.copy() if airborne else ground,
                                   float(tm.euler[2]) if airborne else psi0,
                                   climb_rate=cfg.climb_rate, descent_rate=cfg.descent_rate, hold=cfg.hold,
                                   run_accel=cfg.run_accel, step_accel=cfg.step_accel)
                plan_end = plan.leg_start("land")
                rec.plan_duration = plan_end
                rec.mission_start = plan.leg_start("mission")
                rec.mission_end = rec.mission_start + self.mission.duration
                t0_us = step_us
                what = "position, velocity, acceleration, yaw, yaw rate" if cfg.feedforward else "position and yaw"
                self._say(f"flying a {plan_end:.1f} s plan ({what} targets at {cfg.rate_hz:g} Hz)")
            if phase == "plan":
                t = (step_us - t0_us) * 1e-6
                if cfg.silence is not None and t >= cfg.silence[0]:
                    phase, silent_t0 = "silent", vt
                    rec.events["silent_at_plan_s"] = t
                    self._say(f"silence: no targets from plan time {t:.1f} s for {cfg.silence[1]:g} s")
                elif t >= plan_end:
                    to_land(vt, "plan complete")
                else:
                    s = plan.flat(t)
                    target = position_target(s, feedforward=cfg.feedforward)
                    leg = plan.phase(t)
                    self._row(t, leg, step_us, new, s, plan.scored_output(t) if leg in plan.scored else None)
            if phase == "silent":
                t = (step_us - t0_us) * 1e-6
                self._row(t, "silent", step_us, new, None)
                if vt - silent_t0 >= cfg.silence[1]:
                    rec.events["silent_mode"] = mode_name(cfg.profile, tm.custom_mode)
                    to_land(vt, f"end of silence (mode {rec.events['silent_mode']})")
            if phase == "land":
                t = (step_us - t0_us) * 1e-6 if plan is not None else 0.0
                self._row(t, "land", step_us, new, None)
                in_land = tm.custom_mode == land_custom
                if not in_land and tm.armed and now - last_cmd > 1.0:
                    last_cmd = now
                    link.command_long(mavlink.MAV_CMD_DO_SET_MODE, *land_params)
                if in_land and "land_mode_s" not in rec.events:
                    rec.events["land_mode_s"] = vt - land_t0
                if not tm.armed:
                    rec.disarmed = True
                    rec.events["disarmed_after_land_s"] = vt - land_t0
                    if rec.outcome != "aborted":
                        rec.outcome = "landed"
                    self._say(f"disarmed {vt - land_t0:.1f} s after the landing command "
                              f"(mode {mode_name(cfg.profile, tm.custom_mode)})")
                    break
                if vt - land_t0 > land_budget + cfg.land_timeout:
                    if rec.outcome != "aborted":
                        rec.outcome = "not disarmed"
                    rec.reason = rec.reason or f"still armed {vt - land_t0:.0f} s after the landing command"
                    self._say(rec.reason)
                    break
            if target is not None:
                link.send_position_target(target, int(vt * 1000))
                last_target, last_send = target, now
        rec.vehicle_s = tm.vehicle_time - v_start


def fly_and_check(connect: str, profile: str, mission: Trajectory, *, feedforward: bool, log_base: str,
                  rate_hz: float = 50.0, climb_rate: float = 1.0, rmse_bound: float | None = None,
                  silence=None, echo=None, wrap=None):
    """Fly ``mission`` on the vehicle at ``connect`` with its own position controller, write
    ``log_base.tlog`` and ``log_base.csv``, and check the outcome from them
    (:func:`mavbridge.outcome_check.check_flight`). ``wrap(flight)``, if given, is a context
    manager the flight runs in (``gsq autopilot fly`` installs its stop-signal handlers there).

    Returns
    -------
    (FlightRecord, FlightFacts)
    """
    import contextlib

    from .outcome_check import check_flight

    cfg = FlyConfig(profile=profile, feedforward=feedforward, rate_hz=rate_hz, climb_rate=climb_rate,
                    silence=silence)
    link = Link(connect, tlog=f"{log_base}.tlog")
    flight = PositionTargetFlight(cfg, link, mission, echo=echo)
    try:
        with (wrap(flight) if wrap is not None else contextlib.nullcontext()):
            rec = flight.run()
    finally:
        link.close()
    rec.write_csv(f"{log_base}.csv")
    return rec, check_flight(f"{log_base}.tlog", f"{log_base}.csv", rmse_bound=rmse_bound)
