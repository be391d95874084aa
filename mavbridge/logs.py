"""Flight logs -> position and yaw sample streams (model frame) for replay.

Three formats, detected from their first bytes (the file name's extension is only a fallback):

=========  ===========================  ========================================================
format     reader                       what is used
=========  ===========================  ========================================================
tlog       pymavlink (MAVLink decode)   position: LOCAL_POSITION_NED x, y, z (m, NED), else
           (``.tlog``: QGC, MAVProxy,   ODOMETRY x, y, z (frame_id LOCAL_NED or LOCAL_FRD) with
           ``gsq vehicle``, the         yaw from its q, else GLOBAL_POSITION_INT lat, lon (degE7)
           bridge)                      against the first fix and relative_alt (mm) as z;
                                        yaw: ATTITUDE.yaw (rad, NED); their targets:
                                        ATTITUDE_TARGET q, thrust (unless type_mask ignores them),
                                        else the SET_ATTITUDE_TARGET sent to the vehicle
dataflash  pymavlink DFReader           position: XKF1 PN, PE, PD (m, NED; lowest core C), else
           (ArduPilot ``.bin``)         NKF1 PN, PE, PD, else POS Lat, Lng (deg) against the
                                        first fix and RelHomeAlt (m) as z; yaw: ATT.Yaw (deg);
                                        their targets: ATT.DesRoll, DesPitch, DesYaw (deg), and
                                        CTUN.ThO (throttle out, 0..1) as their thrust
ulog       pyulog                       position: vehicle_local_position x, y, z (m, NED);
           (PX4 ``.ulg``)               xy_valid / z_valid = 0 kept as sample flags; yaw:
                                        vehicle_attitude q (FRD -> NED); their targets:
                                        vehicle_attitude_setpoint q_d and thrust (older logs) or
                                        -thrust_body[2] (newer)
=========  ===========================  ========================================================

Every frame conversion goes through :mod:`mavwire.frames` (NED -> ENU positions, MAVLink
Euler angles or quaternions -> the model yaw psi = pi/2 - yaw).

Time
----
All times are integer microseconds on one clock per log (``LogData.time_base``):

- tlog, ``time_base="record"`` (default): the tlog record stamp, us since the Unix epoch: when
  the recorder received the packet, i.e. what a bridge on that link saw;
- tlog, ``time_base="vehicle"``: the messages' own ``time_boot_ms`` (``time_usec`` for
  ODOMETRY), the vehicle's clock (what the bridge's ``event`` timing steps on);
- .bin: ``TimeUS``; .ulg: ``timestamp`` (both us since boot).

``LogData.t0_us`` is the first record's time; ``t - t0_us`` is "seconds since log start".

Rejections
----------
Each stream (position, yaw, target) must be finite and move strictly forward in time; samples
that do not are dropped and counted by stream and reason in ``LogData.rejected``: non-finite
field, duplicate timestamp, non-monotonic timestamp (the earlier sample wins), duplicate
message (same ``time_boot_ms`` again, record time base), another system id (a tlog's vehicle
is the first non-GCS HEARTBEAT's system, else the first position message's; ``sysid=``
overrides), no GPS fix, non-unit quaternion, unsupported ODOMETRY frame. File damage is counted
under ``"file"``: corrupted records (bad CRC or lost framing; the reader skips to the next record
whose CRC checks), bytes skipped, a truncated last record, record stamps that jump by more than
a day (pymavlink's own plausibility rule).

A log with nothing usable raises ``ValueError`` naming what is missing; no other exception
escapes :func:`read_log` for a bad file.

Global positions (logs without a local position)
------------------------------------------------
north = (lat - lat0) M(lat0), east = (lon - lon0) N(lat0) cos((lat + lat0) / 2), with the WGS-84
meridional and prime-vertical radii at the first fix: the equirectangular approximation
ArduPilot uses for its own local offsets. Against an exact tangent-plane ENU the horizontal
error is about d^2 tan(lat) / (2 R): 1 mm at 100 m, 9 cm at 1 km, 2 m at 5 km at 47 deg latitude
(degE7 resolution adds 1.1 cm). z is the height above home (relative_alt / RelHomeAlt), not
the tangent plane (which falls away by d^2 / 2R, 8 cm at 1 km). ``LogData.position_source`` says
which source was used, and ``notes`` repeats it.
"""
from __future__ import annotations

import contextlib
import math
import os
import re
import struct
import sys
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from mavwire import frames
from mavwire.modes import MAV_AUTOPILOT_INVALID, NOT_VEHICLE_TYPES

__all__ = ["AttitudeSamples", "read_log", "LogData", "PositionSamples", "YawSamples", "Targets", "Measurement",
           "detect_format", "geodetic_to_local_enu", "FLAG_GLOBAL", "FLAG_XY_INVALID",
           "FLAG_Z_INVALID", "POSITION_SOURCES", "TIME_BASES"]

#: position sample flags (bits of ``PositionSamples.flags``)
FLAG_GLOBAL = 1        # derived from a global fix (flat earth about the first fix)
FLAG_XY_INVALID = 2    # the estimator flagged the horizontal position invalid (PX4 xy_valid = 0)
FLAG_Z_INVALID = 4     # ... the vertical position invalid (PX4 z_valid = 0)

#: ``position_source=`` choices per format, in the order ``"auto"`` tries them
POSITION_SOURCES = {
    "tlog": ("LOCAL_POSITION_NED+ODOMETRY", "LOCAL_POSITION_NED", "ODOMETRY", "GLOBAL_POSITION_INT"),
    "dataflash": ("XKF1", "NKF1", "POS"),
    "ulog": ("vehicle_local_position",),
}
TIME_BASES = ("record", "vehicle")
MERGED = "LOCAL_POSITION_NED+ODOMETRY"
TARGET_SOURCES = ("auto", "ATTITUDE_TARGET", "SET_ATTITUDE_TARGET")

_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3
_DAY_US = 86_400 * 1_000_000
_ULOG_MAGIC = b"ULog\x01\x12\x35"
_DF_MAGIC = b"\xa3\x95"


# --------------------------------------------------------------------------- containers
@dataclass
class PositionSamples:
    """Accepted position samples: ``t_us`` (int64, strictly increasing), ``pos`` (N, 3) world
    ENU in m, ``flags`` (uint8, FLAG_* bits)."""

    t_us: np.ndarray
    pos: np.ndarray
    flags: np.ndarray

    def __len__(self) -> int:
        return int(self.t_us.shape[0])


@dataclass
class YawSamples:
    """Accepted yaw samples: ``t_us`` (int64, strictly increasing), ``psi`` model yaw in rad,
    wrapped to (-pi, pi] (the core unwraps it)."""

    t_us: np.ndarray
    psi: np.ndarray

    def __len__(self) -> int:
        return int(self.t_us.shape[0])


@dataclass
class Targets:
    """The vehicle's own attitude targets: MAVLink roll, pitch, yaw (rad, NED/FRD) and thrust
    (0..1; NaN where the log has none), at ``t_us``."""

    t_us: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    thrust: np.ndarray
    source: str

    def __len__(self) -> int:
        return int(self.t_us.shape[0])


@dataclass
class AttitudeSamples:
    """The vehicle's measured attitude: MAVLink roll, pitch, yaw (rad, NED/FRD) at ``t_us``
    (strictly increasing), for identification (``gsq identify``); ``source`` names the field."""

    t_us: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    source: str

    def __len__(self) -> int:
        return int(self.t_us.shape[0])


class Measurement(NamedTuple):
    """One position sample with the newest yaw at or before it (see ``LogData.measurements``)."""

    t_s: float        # seconds since the log's first record
    t_us: int         # the log's clock, us
    pos: np.ndarray   # (3,) world ENU, m
    psi: float        # model yaw, rad
    flags: int        # FLAG_* bits
    yaw_age_s: float  # age of that yaw at t


@dataclass
class LogData:
    """What :func:`read_log` found in a log.

    Attributes
    ----------
    path : Path
    format : str
        ``"tlog"``, ``"dataflash"`` or ``"ulog"``.
    position_source, yaw_source : str
        The messages and fields the samples come from.
    time_base : str
        What ``t_us`` counts (see the module docstring).
    sysid : int or None
        The vehicle's MAVLink system id (tlog).
    t0_us, t_end_us : int
        First and last time of the records the reader used.
    epoch_offset_us : int or None
        Add to a ``t_us`` to get us since the Unix epoch (tlog); None when the log's clock is
        the vehicle's boot clock only.
    position : PositionSamples
    yaw : YawSamples
    targets : Targets or None
        The vehicle's own attitude targets, when the log has them.
    attitude : AttitudeSamples or None
        The measured roll, pitch and yaw (tlog ATTITUDE, .bin ATT Roll/Pitch/Yaw, .ulg
        vehicle_attitude q), when the log has them.
    hover_thrust : (t_us, value) arrays or None
        The autopilot's own hover-thrust estimate (.bin CTUN.ThH), when the log has it.
    autopilot : int or None
        MAV_AUTOPILOT of the vehicle's HEARTBEAT (tlog), 3 for a .bin (ArduPilot), 12 for a
        .ulg (PX4).
    messages : dict
        Records read per message type (the types the reader decodes).
    rejected : dict
        ``{stream: {reason: count}}`` for streams ``position``, ``yaw``, ``target``, ``file``.
    notes : list of str
        Things the summary must say (derived positions, invalid-estimate flags).
    origin : dict or None
        The first fix when positions are derived from a global fix.
    """

    path: Path
    format: str
    position_source: str
    yaw_source: str
    time_base: str
    sysid: int | None
    t0_us: int
    t_end_us: int
    epoch_offset_us: int | None
    position: PositionSamples
    yaw: YawSamples
    targets: Targets | None
    messages: dict = field(default_factory=dict)
    rejected: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    origin: dict | None = None
    attitude: AttitudeSamples | None = None
    hover_thrust: tuple | None = None
    autopilot: int | None = None

    def n_rejected(self, stream: str | None = None) -> int:
        streams = [stream] if stream else list(self.rejected)
        return sum(sum(self.rejected.get(s, {}).values()) for s in streams)

    def measurements(self) -> list[Measurement]:
        """Each position sample paired with the newest yaw at or before it (samples before the
        first yaw are left out). A convenience view; replay pairs at each control step."""
        j = np.searchsorted(self.yaw.t_us, self.position.t_us, side="right") - 1
        out = []
        for i in np.nonzero(j >= 0)[0].tolist():
            t = int(self.position.t_us[i])
            ty = int(self.yaw.t_us[j[i]])
            out.append(Measurement((t - self.t0_us) * 1e-6, t, self.position.pos[i],
                                   float(self.yaw.psi[j[i]]), int(self.position.flags[i]),
                                   (t - ty) * 1e-6))
        return out

    def summary(self) -> dict:
        """JSON-serialisable description (part of ``gsq replay``'s summary)."""
        p = self.position

        def span(t):
            return [(int(t[0]) - self.t0_us) * 1e-6, (int(t[-1]) - self.t0_us) * 1e-6] if len(t) else None

        return {
            "path": str(self.path), "format": self.format,
            "position_source": self.position_source, "yaw_source": self.yaw_source,
            "targets_source": self.targets.source if self.targets is not None else None,
            "time_base": self.time_base, "sysid": self.sysid,
            "log_span_s": (self.t_end_us - self.t0_us) * 1e-6,
            "position_samples": len(p), "yaw_samples": len(self.yaw),
            "target_samples": len(self.targets) if self.targets is not None else 0,
            "position_span_s": span(p.t_us),
            "messages": dict(sorted(self.messages.items())),
            "rejected": {k: dict(sorted(v.items())) for k, v in sorted(self.rejected.items()) if v},
            "notes": list(self.notes), "origin": self.origin,
        }


# --------------------------------------------------------------------------- helpers
class _Rejects:
    def __init__(self) -> None:
        self.by_stream: dict[str, Counter] = {}

    def add(self, stream: str, reason: str, n: int = 1) -> None:
        if n:
            self.by_stream.setdefault(stream, Counter())[reason] += int(n)

    def as_dict(self) -> dict:
        return {k: dict(v) for k, v in self.by_stream.items()}


def _validate(stream: str, t_us: list, values: list, rej: _Rejects, ids: list | None = None) -> list[int]:
    """Indices of the samples to keep: all values finite, times strictly increasing.

    ``values`` is a list of tuples of numbers; ``ids`` an optional second stamp (e.g.
    ``time_boot_ms`` under record time) whose repetition marks a duplicated message.
    """
    keep = []
    last_t = None
    last_id = None
    isfinite = math.isfinite
    for i, (t, v) in enumerate(zip(t_us, values)):
        if not all(map(isfinite, v)):
            rej.add(stream, "non-finite field")
            continue
        if last_t is not None:
            if t == last_t:
                rej.add(stream, "duplicate timestamp")
                continue
            if t < last_t:
                rej.add(stream, "non-monotonic timestamp")
                continue
            if ids is not None and ids[i] == last_id:
                rej.add(stream, "duplicate message (same time_boot_ms)")
                continue
        last_t = t
        if ids is not None:
            last_id = ids[i]
        keep.append(i)
    return keep


def _unit_rows(q: np.ndarray) -> np.ndarray:
    """Rows of q (N, 4) that are unit quaternions within frames.UNIT_TOL."""
    if q.shape[0] == 0:
        return np.zeros(0, bool)
    return np.abs(np.linalg.norm(q, axis=1) - 1.0) <= frames.UNIT_TOL


def _psi_from_quat(q: np.ndarray) -> np.ndarray:
    if q.shape[0] == 0:
        return np.zeros(0)
    return np.asarray(frames.model_euler_from_quat_ned_frd(q)[2], dtype=float).reshape(-1)


def _psi_from_mavlink(rpy: np.ndarray) -> np.ndarray:
    if rpy.shape[0] == 0:
        return np.zeros(0)
    return np.asarray(frames.model_euler_from_mavlink(rpy[:, 0], rpy[:, 1], rpy[:, 2])[2],
                      dtype=float).reshape(-1)


def _mavlink_euler_from_quat(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    th, ph, ps = frames.model_euler_from_quat_ned_frd(q)
    return tuple(np.asarray(a, dtype=float).reshape(-1) for a in frames.mavlink_euler_from_model(th, ph, ps))


def _attitude(t_us, rpy, source: str) -> AttitudeSamples | None:
    """Finite, strictly increasing samples of (roll, pitch, yaw) rad (not counted as rejected:
    the attitude is an extra stream for identification only)."""
    rpy = [tuple(r) for r in rpy]
    keep = _validate("attitude", list(t_us), rpy, _Rejects())
    if not keep:
        return None
    a = np.array([rpy[i] for i in keep], dtype=float).reshape(-1, 3)
    return AttitudeSamples(np.array([t_us[i] for i in keep], dtype=np.int64), a[:, 0], a[:, 1],
                           a[:, 2], source)


def _ned_to_enu(ned: np.ndarray) -> np.ndarray:
    return frames.ned_to_enu(ned) if ned.shape[0] else np.zeros((0, 3))


def geodetic_to_local_enu(lat_deg, lon_deg, up, lat0: float, lon0: float) -> np.ndarray:
    """Flat-earth local ENU about (lat0, lon0) (equirectangular, WGS-84 radii at lat0).

    Parameters
    ----------
    lat_deg, lon_deg : array_like, (N,)
        Latitude and longitude, degrees.
    up : array_like, (N,)
        The height to use as z (m), e.g. above home.
    lat0, lon0 : float
        Origin, degrees.

    Returns
    -------
    ndarray, (N, 3)
        East, north, up (m). Accuracy: see the module docstring.
    """
    lat = np.asarray(lat_deg, dtype=float)
    lon = np.asarray(lon_deg, dtype=float)
    s = math.sin(math.radians(lat0))
    w = 1.0 - _WGS84_E2 * s * s
    m_radius = _WGS84_A * (1.0 - _WGS84_E2) / w ** 1.5
    n_radius = _WGS84_A / math.sqrt(w)
    dlon = (lon - lon0 + 180.0) % 360.0 - 180.0  # across the antimeridian
    north = np.radians(lat - lat0) * m_radius
    east = np.radians(dlon) * n_radius * np.cos(np.radians((lat + lat0) / 2.0))
    return np.column_stack([east, north, np.asarray(up, dtype=float)])


class _TextTo:
    """A text stream writing into a binary file (for contextlib.redirect_*)."""

    def __init__(self, fh) -> None:
        self._fh = fh

    def write(self, s: str) -> int:
        self._fh.write(s.encode("utf-8", "replace"))
        return len(s)

    def flush(self) -> None:
        self._fh.flush()


@contextlib.contextmanager
def _quiet():
    """Silence a third-party reader that prints (also from C code: at fd level). Yields a
    list that receives the captured text on exit."""
    out: list[str] = []
    for s in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            s.flush()
    try:
        tmp = tempfile.TemporaryFile(mode="w+b")
    except OSError:  # pragma: no cover - no temp dir: run loudly
        yield out
        return
    saved = []
    try:
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
                os.dup2(tmp.fileno(), fd)
            except OSError:  # pragma: no cover - fd not open
                pass
        with contextlib.redirect_stdout(_TextTo(tmp)), contextlib.redirect_stderr(_TextTo(tmp)):
            yield out
    finally:
        for fd, dup in saved:
            os.dup2(dup, fd)
            os.close(dup)
        tmp.seek(0)
        out.append(tmp.read().decode("utf-8", "replace"))
        tmp.close()


def detect_format(path: Path, head: bytes) -> str:
    """``"tlog"``, ``"dataflash"`` or ``"ulog"`` from the first bytes, else the extension."""
    if head.startswith(_ULOG_MAGIC):
        return "ulog"
    if head.startswith(_DF_MAGIC):
        return "dataflash"
    if len(head) > 9 and head[8] in (0xFD, 0xFE):
        return "tlog"
    ext = path.suffix.lower()
    if ext == ".tlog":
        return "tlog"
    if ext == ".bin":
        return "dataflash"
    if ext == ".ulg":
        return "ulog"
    raise ValueError(f"{path}: not a MAVLink telemetry log (.tlog), an ArduPilot dataflash log "
                     "(.bin) or a PX4 ULog (.ulg)")


def _found(messages: dict) -> str:
    return ", ".join(f"{k} x {v}" for k, v in sorted(messages.items(), key=lambda kv: (-kv[1], kv[0]))) \
        or "no readable records"


def _no_position(path: Path, names, messages: dict) -> ValueError:
    names = list(names)
    need = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " nor " + names[-1]
    lead = "has no" if len(names) == 1 else "has neither"
    return ValueError(f"{path}: no position data: the log {lead} {need} (found: {_found(messages)})")


# --------------------------------------------------------------------------- entry point
def read_log(path, *, source: str = "auto", position_source: str = "auto",
             time_base: str = "record", sysid: int | None = None, targets: str = "auto",
             progress=None) -> LogData:
    """Read a flight log into position and yaw sample streams.

    Parameters
    ----------
    path : str or Path
        A .tlog, .bin or .ulg file.
    source : {"auto", "tlog", "dataflash", "ulog"}
        Log format; ``"auto"`` looks at the first bytes, then the extension.
    position_source : str
        ``"auto"`` (the first of :data:`POSITION_SOURCES` the log has) or one of them.
    time_base : {"record", "vehicle"}
        tlog only: record stamps (default) or the vehicle's own message times.
    sysid : int, optional
        The vehicle's MAVLink system id (tlog); default: detected.
    targets : {"auto", "ATTITUDE_TARGET", "SET_ATTITUDE_TARGET"}
        tlog: whose attitude targets to compare with: the vehicle's own (ATTITUDE_TARGET), the
        setpoints sent to it (SET_ATTITUDE_TARGET, e.g. by the bridge, record time base only),
        or ``"auto"``: the first, else the second.
    progress : callable, optional
        ``progress(fraction)`` now and then while reading a tlog.

    Returns
    -------
    LogData

    Raises
    ------
    ValueError
        Unreadable file, unknown format or option, or nothing usable (the message names what
        is missing). FileNotFoundError for a missing file.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"log not found: {path}")
    if path.is_dir():
        raise ValueError(f"{path} is a directory, not a log")
    if time_base not in TIME_BASES:
        raise ValueError(f"time base must be one of {', '.join(TIME_BASES)}, got {time_base!r}")
    try:
        with path.open("rb") as fh:
            head = fh.read(64)
    except OSError as e:
        raise ValueError(f"cannot read {path}: {e.strerror or e}") from None
    if not head:
        raise ValueError(f"{path}: empty file: no position data")
    if source == "auto":
        fmt = detect_format(path, head)
    elif source in POSITION_SOURCES:
        fmt = source
    else:
        raise ValueError(f"unknown log source {source!r}: expected auto, tlog, dataflash or ulog")
    choices = POSITION_SOURCES[fmt]
    if position_source != "auto" and position_source not in choices:
        raise ValueError(f"position source {position_source!r} is not one of "
                         f"{', '.join(choices)} (a {fmt} log)")
    if fmt != "tlog" and time_base != "record":
        raise ValueError(f"time base {time_base!r} is for tlogs; a {fmt} log has one clock (boot)")
    if targets not in TARGET_SOURCES:
        raise ValueError(f"targets must be one of {', '.join(TARGET_SOURCES)}, got {targets!r}")
    if fmt == "tlog":
        return _read_tlog(path, position_source, time_base, sysid, progress, targets)
    if fmt == "dataflash":
        return _read_dataflash(path, position_source)
    return _read_ulog(path)


# --------------------------------------------------------------------------- tlog
_MSG_HEARTBEAT = 0
_MSG_ATTITUDE = 30
_MSG_LOCAL = 32
_MSG_GLOBAL = 33
_MSG_SET_TARGET = 82
_MSG_TARGET = 83
_MSG_ODOMETRY = 331
_WANTED = {_MSG_HEARTBEAT: "HEARTBEAT", _MSG_ATTITUDE: "ATTITUDE", _MSG_LOCAL: "LOCAL_POSITION_NED",
           _MSG_GLOBAL: "GLOBAL_POSITION_INT", _MSG_TARGET: "ATTITUDE_TARGET",
           _MSG_SET_TARGET: "SET_ATTITUDE_TARGET", _MSG_ODOMETRY: "ODOMETRY"}
_MARKER = re.compile(b"[\xfd\xfe]")
#: HEARTBEAT types that are not vehicles: GCS, onboard controller, gimbal, ADS-B, camera
_ODOM_FRAMES = {1: "LOCAL_NED", 20: "LOCAL_FRD"}


def _scan_tlog(data: bytearray, rej: _Rejects, progress):
    """Yield (record stamp us, source system, msg) for the wanted message types.

    Framing is ours (record = 8-byte big-endian stamp + one MAVLink 1 or 2 packet), decoding
    and CRC are pymavlink's. Records of other types are skipped by their length when the next
    record starts where it should; anything else is corruption: count it once and skip to the
    next record whose CRC checks.
    """
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    mav = mavlink.MAVLink(None)
    decode = mav.decode
    known = mavlink.mavlink_map
    crc = mavlink.x25crc
    L = len(data)
    ts_at = struct.Struct(">Q").unpack_from
    state = {"last": None, "skipped": 0}

    def valid_at(q: int) -> bool:
        if q < 0 or q + 8 + 8 > L:
            return False
        if data[q + 8] == 0xFD:
            if q + 18 > L:
                return False
            flen = data[q + 9] + 12 + (13 if data[q + 10] & 1 else 0)
            mid = data[q + 15] | data[q + 16] << 8 | data[q + 17] << 16
        else:
            flen = data[q + 9] + 8
            mid = data[q + 13]
        end = q + 8 + flen
        if end > L or mid not in known:
            return False
        try:
            decode(data[q + 8:end])
        except Exception:
            return False
        last = state["last"]
        return last is None or abs(ts_at(data, q)[0] - last) <= _DAY_US

    def resync(p: int) -> int:
        while True:
            m = _MARKER.search(data, p + 9)
            if m is None:
                return L
            q = m.start() - 8
            if valid_at(q):
                return q
            p = max(q, p) + 1

    def corrupted(at: int) -> int:
        nxt = resync(at)
        rej.add("file", "corrupted record")
        state["skipped"] += nxt - at
        return nxt

    ofs = 0
    implausible = 0
    next_report = 1 << 20
    while True:
        if progress is not None and ofs >= next_report:
            progress(ofs / L)
            next_report = ofs + (1 << 20)
        if ofs + 8 + 8 > L:
            if ofs < L:
                rej.add("file", "truncated record")
            break
        mk = data[ofs + 8]
        if mk == 0xFD:
            if ofs + 18 > L:
                rej.add("file", "truncated record")
                break
            flen = data[ofs + 9] + 12 + (13 if data[ofs + 10] & 1 else 0)
            mid = data[ofs + 15] | data[ofs + 16] << 8 | data[ofs + 17] << 16
            src = data[ofs + 13]
        elif mk == 0xFE:
            flen = data[ofs + 9] + 8
            mid = data[ofs + 13]
            src = data[ofs + 11]
        else:
            ofs = corrupted(ofs)
            continue
        end = ofs + 8 + flen
        if end > L:
            rej.add("file", "truncated record")
            break
        if mid not in _WANTED:
            # not needed: check its CRC (cheap) or, for an unknown id, that the next record
            # starts where this one ends; else it is corruption
            mt = known.get(mid)
            if mt is not None:
                c_end = end - 2 - (13 if mk == 0xFD and data[ofs + 10] & 1 else 0)
                buf = data[ofs + 9:c_end]
                buf.append(mt.crc_extra)
                ok = c_end >= ofs + 9 and crc(buf).crc == (data[c_end] | data[c_end + 1] << 8)
            else:
                ok = end + 9 > L or data[end + 8] in (0xFD, 0xFE)
            ofs = end if ok else corrupted(ofs)
            continue
        try:
            msg = decode(data[ofs + 8:end])
        except Exception:
            ofs = corrupted(ofs)
            continue
        t = ts_at(data, ofs)[0]
        ofs = end
        last = state["last"]
        if last is not None and abs(t - last) > _DAY_US:
            implausible += 1
            if implausible < 100:  # after 100 in a row the new clock is believed
                rej.add("file", "record stamp jumps by more than a day")
                continue
        implausible = 0
        state["last"] = t
        yield t, src, mid, msg
    if state["skipped"]:
        rej.add("file", "bytes skipped (resynchronising)", state["skipped"])
    if progress is not None:
        progress(1.0)


def _read_tlog(path: Path, position_source: str, time_base: str, sysid: int | None, progress,
               targets_source: str = "auto") -> LogData:
    try:
        data = bytearray(path.read_bytes())
    except OSError as e:
        raise ValueError(f"cannot read {path}: {e.strerror or e}") from None
    rej = _Rejects()
    messages: Counter = Counter()
    # rows: (record t, vehicle t, source system, values, vehicle stamp us, extra, file order)
    rows = {"LOCAL_POSITION_NED": [], "GLOBAL_POSITION_INT": [], "ODOMETRY": [], "ATTITUDE": [],
            "ATTITUDE_TARGET": [], "SET_ATTITUDE_TARGET": []}
    vehicle = sysid
    autopilots: dict = {}
    first_pos_sys = None
    order = 0
    for t, src, mid, msg in _scan_tlog(data, rej, progress):
        name = _WANTED[mid]
        messages[name] += 1
        order += 1
        if mid == _MSG_ATTITUDE:
            tv = msg.time_boot_ms * 1000
            rows[name].append((t, tv, src, (msg.roll, msg.pitch, msg.yaw), tv, None, order))
        elif mid == _MSG_LOCAL:
            tv = msg.time_boot_ms * 1000
            rows[name].append((t, tv, src, (msg.x, msg.y, msg.z), tv, None, order))
        elif mid == _MSG_HEARTBEAT:
            if msg.type not in NOT_VEHICLE_TYPES and msg.autopilot != MAV_AUTOPILOT_INVALID:
                autopilots.setdefault(src, int(msg.autopilot))
            if vehicle is None and msg.type not in NOT_VEHICLE_TYPES and msg.autopilot != MAV_AUTOPILOT_INVALID:
                vehicle = src
            continue
        elif mid == _MSG_GLOBAL:
            tv = msg.time_boot_ms * 1000
            rows[name].append((t, tv, src, (msg.lat, msg.lon, msg.relative_alt), tv, None, order))
        elif mid == _MSG_ODOMETRY:
            rows[name].append((t, msg.time_usec, src, (msg.x, msg.y, msg.z, *msg.q), msg.time_usec,
                               msg.frame_id, order))
        elif mid == _MSG_TARGET:
            tv = msg.time_boot_ms * 1000
            rows[name].append((t, tv, src, (*msg.q, msg.thrust), tv, msg.type_mask, order))
        elif mid == _MSG_SET_TARGET:
            tv = msg.time_boot_ms * 1000
            rows[name].append((t, tv, src, (*msg.q, msg.thrust), tv, msg.type_mask, order,
                               msg.target_system))
        if first_pos_sys is None and mid in (_MSG_LOCAL, _MSG_GLOBAL, _MSG_ODOMETRY):
            first_pos_sys = src
    if vehicle is None:
        vehicle = first_pos_sys
    if not messages:
        raise ValueError(f"{path}: no readable MAVLink records (not a tlog, or entirely corrupted): "
                         "no position data")

    names = ("LOCAL_POSITION_NED", "ODOMETRY", "GLOBAL_POSITION_INT")
    if position_source == "auto":
        if rows["LOCAL_POSITION_NED"] and any(r[5] in _ODOM_FRAMES for r in rows["ODOMETRY"]):
            src_name = MERGED
        else:
            src_name = next((n for n in names if rows[n]), None)
        if src_name is None:
            raise _no_position(path, names, dict(messages))
    else:
        src_name = position_source
        if not all(rows[n] for n in src_name.split("+")):
            raise _no_position(path, [src_name], dict(messages))

    vt = time_base == "vehicle"

    def stream(name: str, stream_name: str, values=lambda r: r[3]) -> list:
        mine = [r for r in rows[name] if r[2] == vehicle]
        rej.add(stream_name, "other system id", len(rows[name]) - len(mine))
        keep = _validate(stream_name, [r[1] if vt else r[0] for r in mine], [values(r) for r in mine],
                         rej, None if vt else [r[4] for r in mine])
        return [mine[i] for i in keep]

    def times(rs: list) -> np.ndarray:
        return np.array([r[1] if vt else r[0] for r in rs], dtype=np.int64)

    notes: list[str] = []
    origin = None
    yaw_src = "ATTITUDE.yaw (rad, NED)"
    if src_name != "GLOBAL_POSITION_INT":
        # LOCAL_POSITION_NED and/or ODOMETRY, one position stream in file order (as the bridge's
        # telemetry takes both); ODOMETRY also gives yaw (its q), merged with ATTITUDE's
        use_lpn = src_name in ("LOCAL_POSITION_NED", MERGED)
        use_odo = src_name in ("ODOMETRY", MERGED)
        cand = []
        if use_lpn:
            lpn = [r for r in rows["LOCAL_POSITION_NED"] if r[2] == vehicle]
            rej.add("position", "other system id", len(rows["LOCAL_POSITION_NED"]) - len(lpn))
            cand += [(r, None) for r in lpn]
        if use_odo:
            odo = [r for r in rows["ODOMETRY"] if r[2] == vehicle]
            rej.add("position", "other system id", len(rows["ODOMETRY"]) - len(odo))
            good = [r for r in odo if r[5] in _ODOM_FRAMES]
            rej.add("position", "unsupported ODOMETRY frame_id", len(odo) - len(good))
            fin = [r for r in good if all(map(math.isfinite, r[3]))]
            rej.add("position", "non-finite field", len(good) - len(fin))
            q = np.array([r[3][3:] for r in fin], dtype=float).reshape(-1, 4)
            unit = _unit_rows(q)
            rej.add("position", "non-unit quaternion", int(np.count_nonzero(~unit)))
            fin = [r for r, u in zip(fin, unit) if u]
            cand += list(zip(fin, _psi_from_quat(q[unit]).tolist()))
        cand.sort(key=lambda c: c[0][6])
        if src_name == MERGED:  # one position source, as the bridge's Telemetry: ODOMETRY only
            last_lpn, one = -math.inf, []  # while no LOCAL_POSITION_NED came for a second
            for c in cand:
                if c[1] is None:
                    last_lpn = c[0][0]
                elif c[0][0] - last_lpn < 1_000_000:
                    continue
                one.append(c)
            rej.add("position", "ODOMETRY while LOCAL_POSITION_NED streams", len(cand) - len(one))
            cand = one
        keep = _validate("position", [c[0][1] if vt else c[0][0] for c in cand],
                         [c[0][3][:3] for c in cand], rej, None if vt else [c[0][4] for c in cand])
        cand = [cand[i] for i in keep]
        prow = [c[0] for c in cand]
        pos = _ned_to_enu(np.array([r[3][:3] for r in prow], dtype=float).reshape(-1, 3))
        flags = np.zeros(len(prow), np.uint8)
        # yaw: ATTITUDE (unless ODOMETRY alone was asked for) and the accepted ODOMETRY's q
        ycand = []
        if src_name != "ODOMETRY":
            att = [r for r in rows["ATTITUDE"] if r[2] == vehicle]
            rej.add("yaw", "other system id", len(rows["ATTITUDE"]) - len(att))
            fin = [r for r in att if all(map(math.isfinite, r[3]))]
            rej.add("yaw", "non-finite field", len(att) - len(fin))
            psi = _psi_from_mavlink(np.array([r[3] for r in fin], dtype=float).reshape(-1, 3)).tolist()
            ycand += list(zip(fin, psi))
        ycand += [c for c in cand if c[1] is not None]
        ycand.sort(key=lambda c: c[0][6])
        keep = _validate("yaw", [c[0][1] if vt else c[0][0] for c in ycand], [(c[1],) for c in ycand],
                         rej, None if vt else [c[0][4] for c in ycand])
        ycand = [ycand[i] for i in keep]
        yaw = YawSamples(times([c[0] for c in ycand]), np.array([c[1] for c in ycand], dtype=float))
        if src_name == "ODOMETRY":
            yaw_src = "ODOMETRY.q (FRD -> NED)"
        elif src_name == MERGED:
            yaw_src = "ATTITUDE.yaw and ODOMETRY.q (FRD -> NED), in arrival order"
        frames_used = sorted({_ODOM_FRAMES[r[5]] for r in prow if r[5] is not None})
        pos_label = {
            "LOCAL_POSITION_NED": "LOCAL_POSITION_NED (x, y, z NED -> ENU)",
            "ODOMETRY": f"ODOMETRY (x, y, z {'/'.join(frames_used) or 'LOCAL_NED'} -> ENU)",
            MERGED: "LOCAL_POSITION_NED + ODOMETRY (x, y, z NED -> ENU; ODOMETRY only while no "
                    "LOCAL_POSITION_NED came for 1 s; in arrival order, as the bridge's telemetry "
                    "takes them)"}[src_name]
    else:
        att = stream("ATTITUDE", "yaw")
        yaw = YawSamples(times(att), _psi_from_mavlink(np.array([r[3] for r in att], dtype=float).reshape(-1, 3)))
        g = [r for r in rows["GLOBAL_POSITION_INT"] if r[2] == vehicle]
        nofix = sum(1 for r in g if r[3][0] == 0 and r[3][1] == 0)
        if g and nofix == len(g):
            others = [n for n in names if n != "GLOBAL_POSITION_INT"]
            raise ValueError(
                f"{path}: no position data: the log has neither {' nor '.join(others)}, and all "
                f"{nofix} GLOBAL_POSITION_INT samples have no GPS fix (lat = lon = 0)")
        rej.add("position", "no GPS fix (lat = lon = 0)", nofix)
        g = [r for r in rows["GLOBAL_POSITION_INT"]
             if not (r[2] == vehicle and r[3][0] == 0 and r[3][1] == 0)]
        bad = [r for r in g if abs(r[3][0]) > 900_000_000 or abs(r[3][1]) > 1_800_000_000]
        rej.add("position", "latitude/longitude out of range", len(bad))
        rows["GLOBAL_POSITION_INT"] = [r for r in g if abs(r[3][0]) <= 900_000_000
                                       and abs(r[3][1]) <= 1_800_000_000]
        prow = stream("GLOBAL_POSITION_INT", "position")
        if prow:
            lat = np.array([r[3][0] for r in prow], dtype=float) * 1e-7
            lon = np.array([r[3][1] for r in prow], dtype=float) * 1e-7
            up = np.array([r[3][2] for r in prow], dtype=float) * 1e-3
            origin = {"lat": float(lat[0]), "lon": float(lon[0]), "relative_alt": float(up[0])}
            pos = geodetic_to_local_enu(lat, lon, up, origin["lat"], origin["lon"])
        else:
            pos = np.zeros((0, 3))
        flags = np.full(len(prow), FLAG_GLOBAL, np.uint8)
        pos_label = ("GLOBAL_POSITION_INT (lat, lon about the first fix, flat earth; "
                     "z = relative_alt): the log has no local position")
        notes.append("position derived from GLOBAL_POSITION_INT against the first fix "
                     "(flat-earth approximation): the log has no LOCAL_POSITION_NED or ODOMETRY")
    if prow and not len(yaw):
        why = "no ATTITUDE" if not rows["ATTITUDE"] else "no usable ATTITUDE"
        raise ValueError(f"{path}: no yaw data: the log has {src_name} but {why} "
                         f"from system {vehicle}")
    position = PositionSamples(times(prow), pos, flags)
    if not len(position):
        reasons = rej.as_dict().get("position", {})
        why = ", ".join(f"{k}: {v}" for k, v in sorted(reasons.items()))
        n_read = sum(len(rows[n]) for n in src_name.split("+"))
        raise ValueError(f"{path}: no usable position samples: all {n_read} "
                         f"{src_name} records were rejected ({why})")

    targets = None
    if targets_source == "auto":
        targets_source = "ATTITUDE_TARGET" if rows["ATTITUDE_TARGET"] else "SET_ATTITUDE_TARGET"
    if targets_source == "ATTITUDE_TARGET":
        trow = stream("ATTITUDE_TARGET", "target", lambda r: r[3][:4])
        tlabel = "ATTITUDE_TARGET (q, thrust)"
    elif rows["SET_ATTITUDE_TARGET"] and not vt:
        # no target reported by the vehicle: the setpoints sent to it (e.g. by the bridge)
        # (from any system: the bridge is by default a component of the vehicle's system)
        sent = [r for r in rows["SET_ATTITUDE_TARGET"] if r[7] in (vehicle, 0)]
        rej.add("target", "SET_ATTITUDE_TARGET not for the vehicle",
                len(rows["SET_ATTITUDE_TARGET"]) - len(sent))
        keep = _validate("target", [r[0] for r in sent], [r[3][:4] for r in sent], rej)
        trow = [sent[i] for i in keep]
        tlabel = "SET_ATTITUDE_TARGET sent to the vehicle (q, thrust)"
    else:
        trow = []
        if rows["SET_ATTITUDE_TARGET"]:
            notes.append("SET_ATTITUDE_TARGET in the log not compared: its time_boot_ms is the "
                         "sender's clock, not the vehicle's (use the record time base)")
    if trow:
        ign = [r for r in trow if r[5] & 128]
        rej.add("target", "attitude ignored (type_mask bit 128)", len(ign))
        trow = [r for r in trow if not r[5] & 128]
        q = np.array([r[3][:4] for r in trow], dtype=float).reshape(-1, 4)
        unit = _unit_rows(q)
        rej.add("target", "non-unit quaternion", int(np.count_nonzero(~unit)))
        trow = [r for r, u in zip(trow, unit) if u]
        if trow:
            thrust = np.array([r[3][4] if not r[5] & 64 and math.isfinite(r[3][4]) else math.nan
                               for r in trow])
            targets = Targets(times(trow), *_mavlink_euler_from_quat(q[unit]), thrust, tlabel)

    att_rows = [r for r in rows["ATTITUDE"] if r[2] == vehicle]
    attitude = _attitude([r[1] if vt else r[0] for r in att_rows], [r[3] for r in att_rows],
                         "ATTITUDE roll, pitch, yaw (rad, NED)")
    used_rows = [r for n in rows if n != "SET_ATTITUDE_TARGET" for r in rows[n] if r[2] == vehicle]
    tt = [r[1] if vt else r[0] for r in used_rows]
    t0, t_end = min(tt), max(tt)
    if vt:
        first = min(used_rows, key=lambda r: r[0])
        epoch_offset = int(first[0] - first[1])
        base = "vehicle time (time_boot_ms / time_usec), us since boot"
    else:
        epoch_offset = 0
        base = "tlog record time, us since the Unix epoch"
    return LogData(path=path, format="tlog", position_source=pos_label, yaw_source=yaw_src,
                   time_base=base, sysid=vehicle, t0_us=int(t0), t_end_us=int(t_end),
                   epoch_offset_us=epoch_offset, position=position, yaw=yaw, targets=targets,
                   messages=dict(messages), rejected=rej.as_dict(), notes=notes, origin=origin,
                   attitude=attitude, autopilot=autopilots.get(vehicle))


# --------------------------------------------------------------------------- dataflash
def _read_dataflash(path: Path, position_source: str) -> LogData:
    from pymavlink import DFReader

    rej = _Rejects()
    messages: Counter = Counter()
    rows: dict[str, list] = {"pos": [], "att": [], "ctun": []}
    thh: list = []   # CTUN.ThH (hover thrust estimate), identification only
    reader = None
    err = None
    src = None
    with _quiet() as captured:
        try:
            reader = DFReader.DFReader_binary(str(path))
        except Exception as e:
            err = e
        if reader is not None:
            have = {n for n, i in reader.name_to_id.items() if reader.counts[i]}
            choices = POSITION_SOURCES["dataflash"]
            if position_source == "auto":
                src = next((n for n in choices if n in have), None)
            else:
                src = position_source if position_source in have else None
            types = {"ATT", "CTUN"} | ({src} if src else set())
            try:
                while True:
                    m = reader.recv_match(type=types, strict=True)
                    if m is None:
                        break
                    name = m.get_type()
                    messages[name] += 1
                    try:
                        if name == "ATT":
                            rows["att"].append((int(m.TimeUS), (float(m.Roll), float(m.Pitch), float(m.Yaw)),
                                                (float(m.DesRoll), float(m.DesPitch), float(m.DesYaw))))
                        elif name == "CTUN":
                            rows["ctun"].append((int(m.TimeUS), (float(m.ThO),)))
                            if getattr(m, "ThH", None) is not None:
                                thh.append((int(m.TimeUS), (float(m.ThH),)))
                        elif name == "POS":
                            rel = getattr(m, "RelHomeAlt", None)
                            rows["pos"].append((int(m.TimeUS), (float(m.Lat), float(m.Lng),
                                                float(m.Alt if rel is None else rel)), rel is not None))
                        else:  # XKF1 / NKF1
                            rows["pos"].append((int(m.TimeUS), (float(m.PN), float(m.PE), float(m.PD)),
                                                int(getattr(m, "C", 0))))
                    except (AttributeError, TypeError, ValueError):
                        rej.add("file", f"malformed {name} record")
            except Exception:  # the reader failing mid-file: keep what was read
                rej.add("file", "corrupted record")
    text = captured[0] if captured else ""
    if reader is None:
        raise ValueError(f"{path}: not a readable ArduPilot dataflash log ({type(err).__name__}: {err})")
    bad = text.count("bad header") + text.count("Skipped ") + text.count("Failed to parse")
    rej.add("file", "corrupted bytes skipped by the reader", bad)
    names = POSITION_SOURCES["dataflash"]
    if src is None:
        raise _no_position(path, names if position_source == "auto" else [position_source], dict(messages))
    notes: list[str] = []
    origin = None

    att = rows["att"]
    k = _validate("yaw", [r[0] for r in att], [r[1] for r in att], rej)
    att = [att[i] for i in k]
    yaw = YawSamples(np.array([r[0] for r in att], dtype=np.int64),
                     _psi_from_mavlink(np.radians(np.array([r[1] for r in att], dtype=float).reshape(-1, 3))))

    prow = rows["pos"]
    n_read = len(prow)
    if src in ("XKF1", "NKF1") and prow:
        core = min(r[2] for r in prow)
        prow = [r for r in prow if r[2] == core]
        n_read = len(prow)
    k = _validate("position", [r[0] for r in prow], [r[1] for r in prow], rej)
    prow = [prow[i] for i in k]
    if src == "POS":
        if prow:
            a = np.array([r[1] for r in prow], dtype=float)
            up = a[:, 2] if prow[0][2] else a[:, 2] - a[0, 2]
            origin = {"lat": float(a[0, 0]), "lon": float(a[0, 1]),
                      ("rel_home_alt" if prow[0][2] else "alt"): float(a[0, 2])}
            pos = geodetic_to_local_enu(a[:, 0], a[:, 1], up, origin["lat"], origin["lon"])
        else:
            pos = np.zeros((0, 3))
        flags = np.full(len(prow), FLAG_GLOBAL, np.uint8)
        label = "POS (Lat, Lng about the first fix, flat earth; z = RelHomeAlt): no XKF1/NKF1"
        notes.append("position derived from POS (Lat, Lng) against the first fix "
                     "(flat-earth approximation): the log has no XKF1/NKF1")
    else:
        pos = _ned_to_enu(np.array([r[1] for r in prow], dtype=float).reshape(-1, 3))
        flags = np.zeros(len(prow), np.uint8)
        label = f"{src} (PN, PE, PD NED -> ENU{f', core {prow[0][2]}' if prow else ''})"
    position = PositionSamples(np.array([r[0] for r in prow], dtype=np.int64), pos, flags)
    if not len(position):
        reasons = rej.as_dict().get("position", {})
        raise ValueError(f"{path}: no usable position samples: all {n_read} {src} records were "
                         f"rejected ({', '.join(f'{k}: {v}' for k, v in sorted(reasons.items()))})")
    if not len(yaw):
        raise ValueError(f"{path}: no yaw data: the log has {src} but no usable ATT records")

    targets = None
    tt = yaw.t_us
    des = np.radians(np.array([r[2] for r in att], dtype=float).reshape(-1, 3))
    fin = np.isfinite(des).all(axis=1)
    rej.add("target", "non-finite field", int(np.count_nonzero(~fin)))
    thrust = np.full(len(att), math.nan)
    ct = rows["ctun"]
    kc = _validate("target", [r[0] for r in ct], [r[1] for r in ct], rej)
    if kc:
        ct_t = np.array([ct[i][0] for i in kc], dtype=np.int64)
        ct_v = np.array([ct[i][1][0] for i in kc], dtype=float)
        j = np.searchsorted(ct_t, tt, side="right") - 1
        ok = (j >= 0) & (tt - ct_t[np.maximum(j, 0)] <= 500_000)
        thrust[ok] = ct_v[j[ok]]
    if np.any(fin):
        d = des[fin]
        targets = Targets(tt[fin], d[:, 0], d[:, 1], np.asarray(frames.wrap_pi(d[:, 2]), dtype=float),
                          thrust[fin], "ATT.DesRoll/DesPitch/DesYaw (deg), CTUN.ThO as thrust")
    attitude = _attitude([r[0] for r in att], [tuple(math.radians(v) for v in r[1]) for r in att],
                         "ATT Roll, Pitch, Yaw (deg, NED)")
    kh = _validate("hover", [r[0] for r in thh], [r[1] for r in thh], _Rejects())
    hover = ((np.array([thh[i][0] for i in kh], dtype=np.int64),
              np.array([thh[i][1][0] for i in kh], dtype=float)) if kh else None)
    t_all = [r[0] for n in rows for r in rows[n]]
    return LogData(path=path, format="dataflash", position_source=label,
                   yaw_source="ATT.Yaw (deg, NED)", time_base="TimeUS, us since boot", sysid=None,
                   t0_us=int(min(t_all)), t_end_us=int(max(t_all)), epoch_offset_us=None,
                   position=position, yaw=yaw, targets=targets, messages=dict(messages),
                   rejected=rej.as_dict(), notes=notes, origin=origin, attitude=attitude,
                   hover_thrust=hover, autopilot=3)


# --------------------------------------------------------------------------- ulog
_ULOG_TOPICS = ["vehicle_local_position", "vehicle_attitude", "vehicle_attitude_setpoint"]


def _read_ulog(path: Path) -> LogData:
    try:
        from pyulog import ULog
    except ImportError:  # pragma: no cover
        raise ValueError("reading .ulg needs pyulog (pip install 'gsq[replay]')") from None
    rej = _Rejects()
    ulog = None
    err = None
    with _quiet():
        try:
            ulog = ULog(str(path), _ULOG_TOPICS, disable_str_exceptions=True)
        except Exception as e:
            err = e
    if ulog is None:
        raise ValueError(f"{path}: not a readable PX4 ULog ({type(err).__name__}: {err})")
    if getattr(ulog, "file_corruption", False):
        rej.add("file", "corrupted record")
    topics: dict[str, dict] = {}
    for d in sorted(ulog.data_list, key=lambda d: (d.name, d.multi_id)):
        topics.setdefault(d.name, d.data)  # instance 0 (the lowest present)
    messages = {k: int(len(v["timestamp"])) for k, v in topics.items()}
    lp = topics.get("vehicle_local_position")
    if lp is None or not len(lp["timestamp"]):
        raise _no_position(path, ["vehicle_local_position"], messages)
    va = topics.get("vehicle_attitude")

    def quat(d: dict, prefix: str) -> np.ndarray | None:
        keys = [f"{prefix}[{i}]" for i in range(4)]
        if not all(k in d for k in keys):
            return None
        return np.column_stack([np.asarray(d[k], dtype=float) for k in keys])

    qa = quat(va, "q") if va is not None else None
    if qa is None or not len(qa):
        raise ValueError(f"{path}: no yaw data: the log has vehicle_local_position but no "
                         "vehicle_attitude (q)")
    ta = np.asarray(va["timestamp"], dtype=np.int64)
    k = _validate("yaw", ta.tolist(), qa.tolist(), rej)
    ta, qa = ta[k], qa[k]
    unit = _unit_rows(qa)
    rej.add("yaw", "non-unit quaternion", int(np.count_nonzero(~unit)))
    yaw = YawSamples(ta[unit], _psi_from_quat(qa[unit]))
    attitude = None
    if np.any(unit):
        r_, p_, y_ = _mavlink_euler_from_quat(qa[unit])
        attitude = AttitudeSamples(ta[unit], r_, p_, y_, "vehicle_attitude.q (FRD -> NED)")

    tp = np.asarray(lp["timestamp"], dtype=np.int64)
    n_read = len(tp)
    if not all(c in lp for c in ("x", "y", "z")):
        raise _no_position(path, ["vehicle_local_position x, y, z"], messages)
    ned = np.column_stack([np.asarray(lp[c], dtype=float) for c in ("x", "y", "z")])
    k = _validate("position", tp.tolist(), ned.tolist(), rej)
    tp, ned = tp[k], ned[k]
    flags = np.zeros(len(tp), np.uint8)
    notes: list[str] = []
    for fld, bit, what in (("xy_valid", FLAG_XY_INVALID, "horizontal"), ("z_valid", FLAG_Z_INVALID, "vertical")):
        if fld in lp:
            inv = np.asarray(lp[fld])[k] == 0
            flags[inv] |= bit
            if np.any(inv):
                notes.append(f"{int(np.count_nonzero(inv))} of {len(tp)} position samples have "
                             f"{fld} = 0 (no valid {what} estimate; PX4 still reports a value, "
                             "replayed as is and flagged)")
    position = PositionSamples(tp, _ned_to_enu(ned), flags)
    if not len(position):
        reasons = rej.as_dict().get("position", {})
        raise ValueError(f"{path}: no usable position samples: all {n_read} vehicle_local_position "
                         f"records were rejected ({', '.join(f'{k}: {v}' for k, v in sorted(reasons.items()))})")
    if not len(yaw):
        raise ValueError(f"{path}: no yaw data: no usable vehicle_attitude sample")

    targets = None
    sp = topics.get("vehicle_attitude_setpoint")
    qd = quat(sp, "q_d") if sp is not None else None
    if qd is not None and len(qd):
        ts = np.asarray(sp["timestamp"], dtype=np.int64)
        if "thrust_body[2]" in sp:
            thr, tlabel = -np.asarray(sp["thrust_body[2]"], dtype=float), "-thrust_body[2]"
        elif "thrust" in sp:
            thr, tlabel = np.asarray(sp["thrust"], dtype=float), "thrust"
        else:
            thr, tlabel = np.full(len(ts), math.nan), "no thrust"
        k = _validate("target", ts.tolist(), qd.tolist(), rej)
        ts, qd, thr = ts[k], qd[k], thr[k]
        unit = _unit_rows(qd)
        rej.add("target", "non-unit quaternion", int(np.count_nonzero(~unit)))
        if np.any(unit):
            targets = Targets(ts[unit], *_mavlink_euler_from_quat(qd[unit]),
                              np.where(np.isfinite(thr[unit]), thr[unit], math.nan),
                              f"vehicle_attitude_setpoint (q_d, {tlabel})")
    starts = [int(v["timestamp"][0]) for v in topics.values() if len(v["timestamp"])]
    ends = [int(v["timestamp"][-1]) for v in topics.values() if len(v["timestamp"])]
    return LogData(path=path, format="ulog",
                   position_source="vehicle_local_position (x, y, z NED -> ENU)",
                   yaw_source="vehicle_attitude.q (FRD -> NED)", time_base="timestamp, us since boot",
                   sysid=None, t0_us=min(starts), t_end_us=max(ends), epoch_offset_us=None,
                   position=position, yaw=yaw, targets=targets, messages=messages,
                   rejected=rej.as_dict(), notes=notes, origin=None, attitude=attitude,
                   autopilot=12)
