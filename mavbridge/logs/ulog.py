"""The PX4 ULog (.ulg) reader (pyulog).

Position: vehicle_local_position x, y, z (m, NED), instance 0, xy_valid / z_valid = 0 kept as
sample flags; yaw: vehicle_attitude q (FRD -> NED); their targets: vehicle_attitude_setpoint q_d
and thrust (older logs) or -thrust_body[2] (newer); trajectory_setpoint and the flight state
(:mod:`mavbridge.logs.targets`).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .quiet import quiet
from .records import (FLAG_XY_INVALID, FLAG_Z_INVALID, AttitudeSamples, LogData,
                      PositionSamples, Targets, YawSamples)
from .samples import (Rejects, rejected_positions, mavlink_euler_from_quat, ned_to_enu, no_position, psi_from_quat,
                      unit_rows, validate)
from .flight_state import ulog_flight_state
from .targets import ulog_targets

__all__ = ["read_ulog"]

_ULOG_TOPICS = ["vehicle_local_position", "vehicle_attitude", "vehicle_attitude_setpoint",
                "trajectory_setpoint", "vehicle_status", "vehicle_land_detected"]


def read_ulog(path: Path) -> LogData:
    try:
        from pyulog import ULog
    except ImportError:  # pragma: no cover
        raise ValueError("reading .ulg needs pyulog (pip install 'gsq[replay]')") from None
    rej = Rejects()
    ulog = None
    err = None
    with quiet():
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
        raise no_position(path, ["vehicle_local_position"], messages)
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
    k = validate("yaw", ta.tolist(), qa.tolist(), rej)
    ta, qa = ta[k], qa[k]
    unit = unit_rows(qa)
    rej.add("yaw", "non-unit quaternion", int(np.count_nonzero(~unit)))
    yaw = YawSamples(ta[unit], psi_from_quat(qa[unit]))
    attitude = None
    if np.any(unit):
        r_, p_, y_ = mavlink_euler_from_quat(qa[unit])
        attitude = AttitudeSamples(ta[unit], r_, p_, y_, "vehicle_attitude.q (FRD -> NED)")

    tp = np.asarray(lp["timestamp"], dtype=np.int64)
    n_read = len(tp)
    if not all(c in lp for c in ("x", "y", "z")):
        raise no_position(path, ["vehicle_local_position x, y, z"], messages)
    ned = np.column_stack([np.asarray(lp[c], dtype=float) for c in ("x", "y", "z")])
    k = validate("position", tp.tolist(), ned.tolist(), rej)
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
    position = PositionSamples(tp, ned_to_enu(ned), flags)
    if not len(position):
        raise rejected_positions(path, n_read, "vehicle_local_position", rej)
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
        k = validate("target", ts.tolist(), qd.tolist(), rej)
        ts, qd, thr = ts[k], qd[k], thr[k]
        unit = unit_rows(qd)
        rej.add("target", "non-unit quaternion", int(np.count_nonzero(~unit)))
        if np.any(unit):
            targets = Targets(ts[unit], *mavlink_euler_from_quat(qd[unit]),
                              np.where(np.isfinite(thr[unit]), thr[unit], math.nan),
                              f"vehicle_attitude_setpoint (q_d, {tlabel})")
    ptargets = ulog_targets(topics, rej)  # before rej.as_dict(): it counts its rejections
    # the log's span: the streams replay uses (not the flight-state topics)
    spanned = [v for k, v in topics.items() if k in _ULOG_TOPICS[:4] and len(v["timestamp"])]
    starts = [int(v["timestamp"][0]) for v in spanned]
    ends = [int(v["timestamp"][-1]) for v in spanned]
    return LogData(path=path, format="ulog",
                   position_source="vehicle_local_position (x, y, z NED -> ENU)",
                   yaw_source="vehicle_attitude.q (FRD -> NED)", time_base="timestamp, us since boot",
                   sysid=None, t0_us=min(starts), t_end_us=max(ends), epoch_offset_us=None,
                   position=position, yaw=yaw, targets=targets, messages=messages,
                   rejected=rej.as_dict(), notes=notes, origin=None, attitude=attitude,
                   autopilot=12, position_targets=ptargets,
                   flight_state=ulog_flight_state(topics))
