"""Telemetry in: MAVLink messages -> the core's measurement, converted once (frames module).

:class:`Telemetry` keeps the vehicle's latest position and attitude in the model frame
(world ENU, ZYX Euler angles) with the vehicle's own timestamps (``time_boot_ms`` /
``time_usec``), and its state from HEARTBEAT and EXTENDED_SYS_STATE. Inputs that must not reach
the core are dropped and counted: non-finite fields (which also raise a fault the bridge turns
into a failsafe), samples older than or as old as the last one (out of order, duplicated).
"""
from __future__ import annotations

import math
import time
from collections import Counter

import numpy as np

from . import frames
from .link import Received, mavlink

__all__ = ["Telemetry", "acquire"]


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
    """

    def __init__(self) -> None:
        self.pos = np.zeros(3)
        self.vel = np.zeros(3)
        self.pos_time = -math.inf
        self._pos_us = -1  # integer microseconds: the messages' own resolution, compared exactly
        self._att_us = -1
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

    def measurement(self) -> np.ndarray:
        """y = (x, y, z, psi) in the model frame (the core unwraps psi)."""
        return np.array([self.pos[0], self.pos[1], self.pos[2], self.euler[2]])

    def update(self, rx: Received) -> str | None:
        """Take one message; returns ``"position"``, ``"attitude"``, ``"state"`` or ``None``."""
        msg = rx.msg
        typ = msg.get_type()
        if typ == "LOCAL_POSITION_NED":
            return self._position(msg.time_boot_ms * 1000, (msg.x, msg.y, msg.z),
                                  (msg.vx, msg.vy, msg.vz), rx.t_mono, typ)
        if typ == "ATTITUDE":
            return self._attitude(msg.time_boot_ms * 1000, msg.roll, msg.pitch, msg.yaw, typ)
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

    def _position(self, t_us: int, ned, vned, t_mono: float, typ: str) -> str | None:
        if not _finite(*ned, *vned):
            self._reject("non_finite", typ, dangerous=True)
            return None
        if t_us <= self._pos_us:
            self._reject("duplicate" if t_us == self._pos_us else "out_of_order", typ)
            return None
        self._pos_us = t_us
        t = t_us * 1e-6
        self.pos = frames.ned_to_enu(np.array(ned, dtype=float))
        self.vel = frames.ned_to_enu(np.array(vned, dtype=float))
        self.pos_time = t
        self.pos_mono = t_mono
        self.pos_count += 1
        self.vehicle_us = max(self.vehicle_us, t_us)
        self.vehicle_time = self.vehicle_us * 1e-6
        return "position"

    def _attitude(self, t_us: int, roll: float, pitch: float, yaw: float, typ: str) -> str | None:
        if not _finite(roll, pitch, yaw):
            self._reject("non_finite", typ, dangerous=True)
            return None
        if t_us <= self._att_us:
            self._reject("duplicate" if t_us == self._att_us else "out_of_order", typ)
            return None
        self._att_us = t_us
        t = t_us * 1e-6
        th, ph, ps = frames.model_euler_from_mavlink(roll, pitch, yaw)
        self.euler = (float(th), float(ph), float(ps))
        self.att_time = t
        self.att_count += 1
        self.vehicle_us = max(self.vehicle_us, t_us)
        self.vehicle_time = self.vehicle_us * 1e-6
        return "attitude"

    def _odometry(self, msg, t_mono: float) -> str | None:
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
        self._attitude(t, float(r), float(p), float(y), "ODOMETRY")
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
