"""Telemetry in: MAVLink messages -> the core's measurement, converted once (frames module).

:class:`Telemetry` keeps the vehicle's latest position and attitude in the model frame
(world ENU, ZYX Euler angles) with the vehicle's own timestamps (``time_boot_ms`` /
``time_usec``), and its state from HEARTBEAT and EXTENDED_SYS_STATE. Position comes from one
source: ODOMETRY only while no LOCAL_POSITION_NED arrived for a second (else counted
``odometry_ignored``). Inputs that must not reach
the core are dropped and counted in :attr:`Telemetry.stats` as ``<message>_<reason>``:

- ``non_finite``, ``position_out_of_range``, ``velocity_out_of_range`` (absolute bounds of
  :class:`~mavbridge.plausibility.Plausibility`), ``implausible_jump`` and
  ``implausible_acceleration`` (a position or velocity change relative to the previous accepted
  sample that no quadcopter makes): dangerous, they also set :attr:`Telemetry.fault`, which
  the bridge turns into a failsafe;
- ``duplicate``, ``out_of_order`` (not newer than the last accepted sample of that stream) and
  ``future_timestamp`` (more than ``future_s`` ahead of it): refused without moving the clock.

Nothing locks the vehicle out: ``resync_samples`` consecutive refused samples that are
consistent among themselves resynchronise the stream's clock (``time_reset``: a vehicle
reboot, whose timestamps restart near zero, or a bogus first sample) or re-anchor the position
after a jump (``reanchor``; the fault stays raised). Timestamps are integer microseconds, the
messages' own resolution, compared exactly; position and attitude keep separate clocks.
"""
from __future__ import annotations

import math
import time
from collections import Counter

import numpy as np

from mavwire import frames

from .link import Received, mavlink
from .plausibility import Plausibility, StreamClock

__all__ = ["Telemetry", "Plausibility", "acquire"]

_AIRBORNE = {mavlink.MAV_LANDED_STATE_IN_AIR, mavlink.MAV_LANDED_STATE_TAKEOFF,
             mavlink.MAV_LANDED_STATE_LANDING}


def _finite(*vals) -> bool:
    return all(math.isfinite(v) for v in vals)


class Telemetry:
    """The vehicle's state as the bridge knows it.

    Attributes
    ----------
    pos, vel : ndarray, shape (3,)
        Position (m) and velocity (m/s), world ENU (LOCAL_POSITION_NED or ODOMETRY).
    pos_time : float
        Vehicle time of ``pos``, s (``-inf`` before the first sample).
    pos_mono : float
        Monotonic arrival time of ``pos``, s.
    pos_count : int
        Number of position samples accepted.
    euler : tuple
        Model (theta, phi, psi) from ATTITUDE or ODOMETRY, rad (psi wrapped as received).
    att_time : float
        Vehicle time of ``euler``, s.
    vehicle_time : float
        Latest vehicle time seen in any accepted sample, s.
    armed, custom_mode, base_mode, autopilot, landed_state
        From HEARTBEAT (``autopilot``: its MAV_AUTOPILOT type) and EXTENDED_SYS_STATE.
    hb_mono : float
        Monotonic arrival time of the last HEARTBEAT, s (``-inf`` before the first).
    target : tuple or None
        The vehicle's last ATTITUDE_TARGET as (q [w, x, y, z] NED/FRD, thrust, arrival s).
    fault : str
        Why the last sample was refused as dangerous ("" = none); the bridge's failsafe reads it.
        Also set by a clock reset in flight (``clock_fault``); never cleared.
    clock_fault : str
        ``"time-reset <MESSAGE> in flight"`` when a stream's clock was resynchronised (the
        vehicle rebooted or its clock jumped) while armed or in the air, else ``""``. Also
        copied to ``fault``. Never cleared: a vehicle whose autopilot restarted in flight is not
        one to keep flying.
    time_resets : int
        Number of clock resynchronisations (either stream), in flight or not.
    stats : Counter
        ``<message>_<reason>`` counts of every refused sample, ``time_reset`` and ``reanchor``.
    plausibility : Plausibility
        The bounds in use.
    """

    def __init__(self, plausibility: Plausibility | None = None) -> None:
        self.plausibility = Plausibility() if plausibility is None else plausibility
        self._pos_clock = StreamClock(self.plausibility)
        self._att_clock = StreamClock(self.plausibility)
        self._jumps: list = []
        self.time_resets = 0
        self.clock_fault = ""
        self.pos = np.zeros(3)
        self.vel = np.zeros(3)
        self.pos_time = -math.inf
        self.pos_mono = -math.inf
        self.pos_count = 0
        self.euler = (0.0, 0.0, 0.0)
        self.att_time = -math.inf
        self.att_count = 0
        self.vehicle_time = -math.inf
        self.vehicle_us = -1
        self.armed = False
        self.custom_mode = 0
        self.base_mode = 0
        self.heartbeats = 0
        self.autopilot = mavlink.MAV_AUTOPILOT_INVALID
        self._lpn_mono = -math.inf  # arrival of the last LOCAL_POSITION_NED (one position source)
        self.hb_mono = -math.inf
        self.target: tuple | None = None
        self.target_count = 0
        self.landed_state = mavlink.MAV_LANDED_STATE_UNDEFINED
        self.statustexts: list[str] = []
        self.params: dict[str, list[float]] = {}
        self.fault = ""
        self.stats: Counter = Counter()

    @property
    def has_position(self) -> bool:
        return self.pos_count > 0 and self.att_count > 0

    def measurement(self, attitude: bool = False) -> np.ndarray:
        """y = (x, y, z, psi) in the model frame (the core unwraps psi); with ``attitude``
        y = (x, y, z, theta, phi, psi), the output of the profile model."""
        if attitude:
            th, ph, ps = self.euler
            return np.array([self.pos[0], self.pos[1], self.pos[2], th, ph, ps])
        return np.array([self.pos[0], self.pos[1], self.pos[2], self.euler[2]])

    def update(self, rx: Received) -> str | None:
        """Take one message; returns ``"position"``, ``"attitude"``, ``"state"`` or ``None``."""
        msg = rx.msg
        typ = msg.get_type()
        if typ == "LOCAL_POSITION_NED":
            self._lpn_mono = rx.t_mono
            return self._position(msg.time_boot_ms * 1000, (msg.x, msg.y, msg.z),
                                  (msg.vx, msg.vy, msg.vz), rx.t_mono, typ)
        if typ == "ATTITUDE":
            return self._attitude(msg.time_boot_ms * 1000, msg.roll, msg.pitch, msg.yaw, typ,
                                  rx.t_mono)
        if typ == "ODOMETRY":
            return self._odometry(msg, rx.t_mono)
        if typ == "HEARTBEAT":
            self.heartbeats += 1
            self.autopilot = int(msg.autopilot)
            self.hb_mono = rx.t_mono
            self.base_mode = int(msg.base_mode)
            self.custom_mode = int(msg.custom_mode)
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            return "state"
        if typ == "ATTITUDE_TARGET":
            q = tuple(float(v) for v in msg.q)
            if _finite(*q, msg.thrust):
                self.target = (q, float(msg.thrust), rx.t_mono)
                self.target_count += 1
            return "state"
        if typ == "EXTENDED_SYS_STATE":
            self.landed_state = int(msg.landed_state)
            return "state"
        if typ == "PARAM_VALUE":
            pid = msg.param_id if isinstance(msg.param_id, str) else bytes(msg.param_id).decode(errors="replace")
            self.params.setdefault(pid.rstrip("\x00"), []).append(float(msg.param_value))
            return "state"
        if typ == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
            self.statustexts.append(text.rstrip("\x00"))
            return "state"
        return None

    # -- samples -----------------------------------------------------------------
    def _reject(self, reason: str, typ: str, dangerous: bool = False) -> None:
        self.stats[f"{typ.lower()}_{reason}"] += 1
        if dangerous:
            self.fault = f"{reason.replace('_', '-')} {typ}"

    @property
    def in_flight(self) -> bool:
        """Armed, or EXTENDED_SYS_STATE says in the air (taking off, flying, landing)."""
        return self.armed or self.landed_state in _AIRBORNE

    def _clock(self, clock: StreamClock, t_us: int, t_mono: float, typ: str) -> str | None:
        """Timestamp check of one sample: ``"ok"``, ``"reset"`` (resynchronised: this sample
        starts the new clock) or ``None`` (refused and counted)."""
        verdict = clock.check(t_us, t_mono)
        if verdict == "ok":
            return "ok"
        self._reject(verdict, typ)
        if verdict == "duplicate" or not clock.candidate(t_us):
            return None
        self.stats[f"{typ.lower()}_time_reset"] += 1
        self.time_resets += 1
        if self.in_flight:
            self.clock_fault = self.fault = f"time-reset {typ} in flight"
        return "reset"

    def _advance_vehicle_time(self, t_us: int, reset: bool) -> None:
        self.vehicle_us = t_us if reset else max(self.vehicle_us, t_us)
        self.vehicle_time = self.vehicle_us * 1e-6

    def _position(self, t_us: int, ned, vned, t_mono: float, typ: str) -> str | None:
        if not _finite(*ned, *vned):
            self._reject("non_finite", typ, dangerous=True)
            return None
        pos = frames.ned_to_enu(np.array(ned, dtype=float))
        vel = frames.ned_to_enu(np.array(vned, dtype=float))
        reason = self.plausibility.bounds_reason(pos, vel)
        if reason:
            self._reject(reason, typ, dangerous=True)
            return None
        clk = self._clock(self._pos_clock, t_us, t_mono, typ)
        if clk is None:
            return None
        if clk == "ok" and self.pos_count > 0:
            dt = (t_us - self._pos_clock.us) * 1e-6
            reason = self.plausibility.motion_reason(dt, self.pos, self.vel, pos, vel)
            if reason:
                self._reject(reason, typ, dangerous=True)
                if not self._jump_candidate(t_us, pos, vel):
                    return None
                self.stats[f"{typ.lower()}_reanchor"] += 1
        self._jumps.clear()
        self._pos_clock.accept(t_us, t_mono)
        self.pos = pos
        self.vel = vel
        self.pos_time = t_us * 1e-6
        self.pos_mono = t_mono
        self.pos_count += 1
        self._advance_vehicle_time(t_us, clk == "reset")
        return "position"

    def _jump_candidate(self, t_us: int, pos: np.ndarray, vel: np.ndarray) -> bool:
        """Collect a position refused as implausible; True once ``resync_samples`` consecutive
        ones are plausible relative to each other (re-anchor on the last one)."""
        if self._jumps:
            t0, p0, v0 = self._jumps[-1]
            if t_us <= t0 or self.plausibility.motion_reason((t_us - t0) * 1e-6, p0, v0, pos, vel):
                self._jumps.clear()
        self._jumps.append((t_us, pos, vel))
        return len(self._jumps) >= self.plausibility.resync_samples

    def _attitude(self, t_us: int, roll: float, pitch: float, yaw: float, typ: str,
                  t_mono: float = -math.inf) -> str | None:
        if not _finite(roll, pitch, yaw):
            self._reject("non_finite", typ, dangerous=True)
            return None
        clk = self._clock(self._att_clock, t_us, t_mono, typ)
        if clk is None:
            return None
        self._att_clock.accept(t_us, t_mono)
        th, ph, ps = frames.model_euler_from_mavlink(roll, pitch, yaw)
        self.euler = (float(th), float(ph), float(ps))
        self.att_time = t_us * 1e-6
        self.att_count += 1
        self._advance_vehicle_time(t_us, clk == "reset")
        return "attitude"

    def _odometry(self, msg, t_mono: float) -> str | None:
        if t_mono - self._lpn_mono < 1.0:
            # one position source: LOCAL_POSITION_NED, while it streams (ODOMETRY's own time
            # stamps interleaved with it would be dropped as out of order, or move the clock)
            self.stats["odometry_ignored"] += 1
            return None
        t = int(msg.time_usec)
        if msg.frame_id != mavlink.MAV_FRAME_LOCAL_NED:
            self.stats["odometry_unsupported_frame"] += 1
            return None
        q = list(msg.q)
        if not _finite(msg.x, msg.y, msg.z, *q):
            self._reject("non_finite", "ODOMETRY", dangerous=True)
            return None
        try:
            th, ph, ps = frames.model_euler_from_quat_ned_frd(np.array(q, dtype=float))
        except ValueError:
            self._reject("bad_quaternion", "ODOMETRY")
            return None
        if msg.child_frame_id == mavlink.MAV_FRAME_BODY_FRD:  # velocity in body FRD -> NED
            R = frames.R_ned_frd_from_quat(np.array(q, dtype=float))
            v_ned = R @ np.array([msg.vx, msg.vy, msg.vz], dtype=float)
        else:
            v_ned = np.array([msg.vx, msg.vy, msg.vz], dtype=float)
        kind = self._position(t, (msg.x, msg.y, msg.z), tuple(v_ned.tolist()), t_mono, "ODOMETRY")
        if kind is None:
            return None
        r, p, y = frames.mavlink_euler_from_model(th, ph, ps)
        self._attitude(t, float(r), float(p), float(y), "ODOMETRY", t_mono)
        return "position"


def acquire(link, telem: Telemetry, streams: dict, *, timeout: float, clock=time.monotonic,
            stop=lambda: False) -> None:
    """Connect: send our HEARTBEAT, lock onto the vehicle, request ``streams``
    ({message id: Hz}, re-sent every second) with SET_MESSAGE_INTERVAL, and wait until the first
    position and yaw have arrived, or ``stop()`` is true (checked every 20 ms).

    Raises
    ------
    TimeoutError
        After ``timeout`` s, naming what is missing and what was received.
    """
    t0 = clock()
    requested = -math.inf
    while not telem.has_position and not stop():
        now = clock()
        if now - t0 > timeout:
            what = "no HEARTBEAT from an autopilot" if not link.locked else \
                "no LOCAL_POSITION_NED/ATTITUDE (or ODOMETRY) telemetry"
            raise TimeoutError(f"{what} within {timeout:g} s on {link.connect} "
                               f"(received: {dict(link.stats)})")
        link.heartbeat(now)
        if link.locked and now - requested > 1.0:
            requested = now
            for msg_id, hz in streams.items():
                link.set_message_interval(msg_id, hz)
        link.wait_readable(0.02)
        for rx in link.poll():
            telem.update(rx)
