"""Synthetic telemetry logs (``.tlog``) of a circling vehicle, with optional faults.

Used by the replay tests (small logs with every kind of bad input) and by ``gsq bench``'s
replay group (a one-hour 50 Hz log). Deterministic: the same arguments give the same bytes.

The vehicle flies a horizontal circle (centre (0, 0), ``radius``, ``period``, ``altitude`` m
up, counter-clockwise seen from above, world ENU) with its nose along the path and the bank
that the centripetal acceleration needs. The log holds, from system ``sysid`` component 1:

- HEARTBEAT at 1 Hz (quadrotor, ArduPilot);
- ATTITUDE and then LOCAL_POSITION_NED (NED, m and m/s) at ``rate`` Hz, the position 200 us
  after the attitude in each cycle; ``time_boot_ms`` counts from 0 at the first record;
- optionally (``targets=True``) ATTITUDE_TARGET after each position: the vehicle's "own"
  attitude target, here the true attitude and thrust 0.5;
- optionally (``global_position=True``) GLOBAL_POSITION_INT instead of LOCAL_POSITION_NED
  (around ``origin`` lat/lon degrees, altitude above MSL ``origin_alt`` m);
- optionally (``setpoints=True``) the SET_ATTITUDE_TARGET a bridge (system 255, component 190)
  sent after each position: the true attitude and the thrust that holds the height at a hover
  thrust of 0.5 (0.5 / (cos theta cos phi)), its time_boot_ms on the sender's (record) clock.

``speedup``: the vehicle's clock runs ``speedup`` times as fast as the record clock, as in a
SITL started with ``--speedup``: ``time_boot_ms`` counts vehicle time, the record stamps wall
time.

Faults (:class:`Faults`) are injected into the byte stream and reported in
:class:`SynthInfo` so that tests can check the reader's counters exactly.

Command line (handy for trying ``gsq replay``)::

    python -m tools.synthlog out.tlog --duration 3600 --rate 50
"""
from __future__ import annotations

import argparse
import math
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["Faults", "SynthInfo", "write_synthetic_tlog", "main"]

_TS = struct.Struct(">Q")
G = 9.80665


@dataclass(frozen=True)
class Faults:
    """Faults to inject; ``*_every = n`` hits every n-th position cycle (0: never).

    Attributes
    ----------
    nan_every : int
        LOCAL_POSITION_NED with x = NaN (the ATTITUDE of that cycle is fine).
    nan_yaw_every : int
        ATTITUDE with yaw = NaN.
    duplicate_every : int
        The position record written twice with the same timestamp.
    backwards_every : int
        An extra LOCAL_POSITION_NED stamped 50 ms in the past (non-monotonic).
    garbage_every : int
        17 random bytes inserted before the cycle (resynchronisation needed).
    corrupt_every : int
        One payload byte of the position record flipped (CRC error).
    other_sysid_every : int
        An extra LOCAL_POSITION_NED from system ``sysid + 1`` (another vehicle).
    gap : (start, length) seconds, optional
        No records at all in [start, start + length).
    truncate : int
        Cut this many bytes off the end of the file (mid-record when > 0).
    """

    nan_every: int = 0
    nan_yaw_every: int = 0
    duplicate_every: int = 0
    backwards_every: int = 0
    garbage_every: int = 0
    corrupt_every: int = 0
    other_sysid_every: int = 0
    gap: tuple[float, float] | None = None
    truncate: int = 0


@dataclass
class SynthInfo:
    """What was written: counts per message type and per injected fault."""

    path: Path
    duration: float
    rate: float
    start_epoch_us: int
    records: int = 0
    bytes: int = 0
    messages: dict = field(default_factory=dict)
    faults: dict = field(default_factory=dict)

    def count(self, kind: str, n: int = 1) -> None:
        self.faults[kind] = self.faults.get(kind, 0) + n


def _circle(t: np.ndarray, radius: float, period: float, altitude: float, drag: float = 0.0,
            drag_quadratic: float = 0.0, period_end: float | None = None):
    """ENU position and velocity, model Euler angles (theta, phi, psi) and yaw rate (array) of
    the circle, the thrust tilted forward against a drag ``drag v + drag_quadratic v|v|`` per
    unit mass too. With ``period_end`` the angular rate ramps linearly from 2 pi / period at
    t = 0 to 2 pi / period_end at the last sample (the speed sweeps a range)."""
    w0 = 2.0 * math.pi / period
    if period_end is None or t.shape[0] < 2 or t[-1] <= 0:
        wd = 0.0
    else:
        wd = (2.0 * math.pi / period_end - w0) / t[-1]
    ang = w0 * t + 0.5 * wd * t * t
    w = w0 + wd * t
    c, s = np.cos(ang), np.sin(ang)
    p = np.column_stack([radius * c, radius * s, np.full_like(t, altitude)])
    v = np.column_stack([-radius * w * s, radius * w * c, np.zeros_like(t)])
    psi = ang + math.pi / 2  # nose along the path (unwrapped; frames wraps)
    # bank into the turn: the centre is to the left; model phi > 0 accelerates towards -y_body
    # thrust per mass (forward, left, up) in the yaw frame = (r w' + drag v + dq v^2, r w^2, g);
    # (4.4): forward = u1 sin(theta) cos(phi), left = -u1 sin(phi), up = u1 cos(theta) cos(phi)
    if wd == 0.0:  # one speed: the scalar attitude (math's functions, as it always was)
        fwd, left = drag * radius * w0 + drag_quadratic * (radius * w0) ** 2, radius * w0 * w0
        u1 = math.sqrt(fwd * fwd + left * left + G * G)
        phi = np.full_like(t, -math.asin(left / u1))
        theta = np.full_like(t, math.atan2(fwd, G))
        return p, v, theta, phi, psi, w
    speed = radius * w
    fwd = radius * wd + drag * speed + drag_quadratic * speed * np.abs(speed)
    left = radius * w * w
    u1 = np.sqrt(fwd * fwd + left * left + G * G)
    phi = -np.arcsin(left / u1)
    theta = np.arctan2(fwd, G)
    return p, v, theta, phi, psi, w


def write_synthetic_tlog(path, duration: float = 60.0, rate: float = 50.0, *,
                         radius: float = 5.0, period: float = 60.0, altitude: float = 10.0,
                         sysid: int = 1, start_epoch_us: int = 1_700_000_000_000_000,
                         targets: bool = False, global_position: bool = False,
                         position: str = "local", attitude: bool = True,
                         origin: tuple[float, float] = (47.397742, 8.545594),
                         origin_alt: float = 488.0, noise: float = 0.0, seed: int = 0,
                         setpoints: bool = False, speedup: float = 1.0, drag: float = 0.0,
                         drag_quadratic: float = 0.0, period_end: float | None = None,
                         faults: Faults | None = None) -> SynthInfo:
    """Write a synthetic tlog and return what it holds.

    Parameters
    ----------
    path : str or Path
        Output file (overwritten).
    duration, rate : float
        Seconds of flight and position/attitude rate (Hz).
    radius, period, altitude : float
        The circle (m, s, m up).
    sysid : int
        MAVLink system id of the vehicle.
    start_epoch_us : int
        Timestamp of the first record, microseconds since the Unix epoch.
    targets : bool
        Also write ATTITUDE_TARGET (the vehicle's own attitude target).
    global_position : bool
        Write GLOBAL_POSITION_INT instead of LOCAL_POSITION_NED (same as ``position="global"``).
    position : {"local", "global", "odometry", "both", "none"}
        The position message: LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ODOMETRY (frame
        LOCAL_NED, with its own quaternion, time_usec = time_boot_ms x 1000), both
        LOCAL_POSITION_NED and ODOMETRY (as ``gsq vehicle`` sends), or none at all.
    attitude : bool
        Write ATTITUDE (the yaw source for local/global positions).
    noise : float
        Position noise std (m), seeded by ``seed``.
    setpoints : bool
        Also write the SET_ATTITUDE_TARGET a bridge sent (module docstring).
    speedup : float
        Vehicle seconds per record second (> 0).
    drag : float
        Linear drag per unit mass the attitude holds against, 1/s (>= 0): the vehicle pitches
        forward by atan(drag v / g).
    drag_quadratic : float
        Quadratic drag per unit mass, 1/m (>= 0): the forward thrust is drag v + drag_quadratic
        v^2 (the velocity is forward in the yaw frame).
    period_end : float, optional
        The circle's period at the end (s): the angular rate ramps linearly from 2 pi / period
        to 2 pi / period_end (the speed sweeps that range; the thrust tilts forward by the
        tangential acceleration too). Default: constant.
    faults : Faults, optional
    """
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from mavwire import frames

    faults = faults or Faults()
    if global_position:
        position = "global"
    if position not in ("local", "global", "odometry", "both", "none"):
        raise ValueError(f"position must be local, global, odometry, both or none, got {position!r}")
    global_position = position == "global"
    if not (duration > 0 and rate > 0 and speedup > 0):
        raise ValueError("duration, rate and speedup must be > 0")
    path = Path(path)
    info = SynthInfo(path=path, duration=duration, rate=rate, start_epoch_us=start_epoch_us)
    rng = np.random.default_rng(seed)
    n = int(round(duration * rate))
    period_us = 1e6 / rate
    t_us = np.round(np.arange(n) * period_us).astype(np.int64)
    t = t_us * 1e-6
    p, v, theta, phi, psi, w = _circle(t, radius, period, altitude, drag, drag_quadratic,
                                       period_end)
    if noise > 0:
        p = p + rng.normal(0.0, noise, p.shape)
    p_ned = frames.enu_to_ned(p)
    v_ned = frames.enu_to_ned(v)
    roll, pitch, yaw = frames.mavlink_euler_from_model(theta, phi, psi)
    # body rates of the turn at psi_dot = w (the tilt's own rates, nonzero only while the speed
    # ramps, are left out)
    p_r, q_r, r_r = frames.body_rates_frd_from_model_euler_rates(
        theta, phi, psi, np.zeros(n), np.zeros(n), w)
    quat = frames.quat_ned_frd_from_model(theta, phi, psi)
    if global_position:
        lat0, lon0 = origin
        # WGS-84 meridional (M) and prime-vertical (N) radii at the origin
        s2 = math.sin(math.radians(lat0)) ** 2
        e2 = 6.69437999014e-3
        m_r = 6378137.0 * (1 - e2) / (1 - e2 * s2) ** 1.5
        n_r = 6378137.0 / math.sqrt(1 - e2 * s2)
        lat = lat0 + np.degrees(p_ned[:, 0] / m_r)
        lon = lon0 + np.degrees(p_ned[:, 1] / (n_r * math.cos(math.radians(lat0))))
        lat_i = np.round(lat * 1e7).astype(np.int64).tolist()
        lon_i = np.round(lon * 1e7).astype(np.int64).tolist()
        alt_mm = np.round((origin_alt - p_ned[:, 2]) * 1000).astype(np.int64).tolist()
        rel_mm = np.round(-p_ned[:, 2] * 1000).astype(np.int64).tolist()
        hdg = np.round(np.degrees(np.mod(yaw, 2 * math.pi)) * 100).astype(np.int64) % 36000

    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav_other = mavlink.MAVLink(None, srcSystem=sysid + 1, srcComponent=1)
    mav_gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    out = bytearray()
    seq = [0]

    def rec(stamp_us: int, msg, m=mav) -> bytes:
        m.seq = seq[0]
        seq[0] = (seq[0] + 1) % 256
        data = _TS.pack(start_epoch_us + int(round(stamp_us / speedup))) + bytes(msg.pack(m))
        name = msg.get_type()
        info.messages[name] = info.messages.get(name, 0) + 1
        info.records += 1
        return data

    nan21 = [float("nan")] * 21

    def odometry(ms: int, x: float, k: int):
        return mavlink.MAVLink_odometry_message(
            ms * 1000, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_NED, x, pl[k][1], pl[k][2],
            [float(c) for c in quat[k]], *vl[k], prl[k], qrl[k], rrl[k], nan21, nan21, 0, 0, 0)

    def every(k: int, n_: int) -> bool:
        return n_ > 0 and k > 0 and k % n_ == 0

    gap_lo = gap_hi = None
    if faults.gap is not None:
        gap_lo = int(round(faults.gap[0] * 1e6))
        gap_hi = gap_lo + int(round(faults.gap[1] * 1e6))
    next_hb = 0
    f = faults
    pl, vl = p_ned.tolist(), v_ned.tolist()
    rl, pil, yl = np.asarray(roll).tolist(), np.asarray(pitch).tolist(), np.asarray(yaw).tolist()
    prl, qrl, rrl = np.asarray(p_r).tolist(), np.asarray(q_r).tolist(), np.asarray(r_r).tolist()
    for k in range(n):
        tu = int(t_us[k])
        if gap_lo is not None and gap_lo <= tu < gap_hi:
            if k == 0 or not gap_lo <= int(t_us[k - 1]) < gap_hi:
                info.count("gap")
            continue
        ms = tu // 1000
        if tu >= next_hb:
            out += rec(tu, mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                4, mavlink.MAV_STATE_ACTIVE, 3))
            next_hb += 1_000_000
        if every(k, f.garbage_every):
            out += bytes(rng.integers(0, 256, 17, dtype=np.uint8).tolist())
            info.count("garbage")
        y = yl[k]
        if every(k, f.nan_yaw_every):
            y = float("nan")
            info.count("nan_yaw")
        if attitude:
            out += rec(tu, mavlink.MAVLink_attitude_message(ms, rl[k], pil[k], y, prl[k], qrl[k], rrl[k]))
        if position == "none":
            continue
        tp = tu + 200
        x = pl[k][0]
        if every(k, f.nan_every):
            x = float("nan")
            info.count("nan")
        if global_position:
            pos = mavlink.MAVLink_global_position_int_message(
                ms, lat_i[k], lon_i[k], alt_mm[k], rel_mm[k], int(round(vl[k][0] * 100)),
                int(round(vl[k][1] * 100)), int(round(vl[k][2] * 100)), int(hdg[k]))
            if x != x:  # NaN cannot be an integer field: use an out-of-range latitude instead
                pos.lat = 2_000_000_000
        elif position == "odometry":
            pos = odometry(ms, x, k)
        else:
            pos = mavlink.MAVLink_local_position_ned_message(ms, x, pl[k][1], pl[k][2], *vl[k])
        data = rec(tp, pos)
        if every(k, f.corrupt_every):
            data = bytearray(data)
            data[8 + 12] ^= 0xFF  # a payload byte (v2 header is 10 bytes after the stamp)
            data = bytes(data)
            info.count("corrupt")
        out += data
        if every(k, f.duplicate_every):
            out += data
            info.records += 1
            info.count("duplicate")
        if every(k, f.backwards_every):
            out += rec(tp - 50_000, mavlink.MAVLink_local_position_ned_message(
                ms - 50, pl[k][0], pl[k][1], pl[k][2], *vl[k]))
            info.count("backwards")
        if every(k, f.other_sysid_every):
            out += rec(tp + 100, mavlink.MAVLink_local_position_ned_message(
                ms, pl[k][0] + 100.0, pl[k][1], pl[k][2], *vl[k]), m=mav_other)
            info.count("other_sysid")
        if position == "both":
            out += rec(tp + 50, odometry(ms, x, k))
        if targets:
            out += rec(tp + 100, mavlink.MAVLink_attitude_target_message(
                ms, 0, [float(c) for c in quat[k]], prl[k], qrl[k], rrl[k], 0.5))
        if setpoints:
            hold = 0.5 / (math.cos(theta[k]) * math.cos(phi[k]))
            out += rec(tp + 150, mavlink.MAVLink_set_attitude_target_message(
                int(round((tp + 150) / speedup)) // 1000, sysid, 1, 0, [float(c) for c in quat[k]],
                prl[k], qrl[k], rrl[k], hold), m=mav_gcs)
    if f.truncate > 0:
        del out[len(out) - f.truncate:]
        info.count("truncate", f.truncate)
    path.write_bytes(bytes(out))
    info.bytes = len(out)
    return info


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.synthlog", description=__doc__.split("\n\n")[0])
    ap.add_argument("path")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=50.0)
    ap.add_argument("--targets", action="store_true")
    ap.add_argument("--position", choices=("local", "global", "odometry", "both", "none"), default="local")
    ap.add_argument("--noise", type=float, default=0.0)
    a = ap.parse_args(argv)
    info = write_synthetic_tlog(a.path, a.duration, a.rate, targets=a.targets,
                                position=a.position, noise=a.noise)
    print(f"{info.path}: {info.records} records, {info.bytes} bytes, {info.messages}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
