"""The tlog reader: the scanner's messages -> position, yaw, attitude-target and attitude streams,
the vehicle's position targets and flight state (:mod:`mavbridge.logs.targets`).

Position: LOCAL_POSITION_NED x, y, z (m, NED) and/or ODOMETRY x, y, z (frame_id LOCAL_NED or
LOCAL_FRD) with yaw from its q, else GLOBAL_POSITION_INT lat, lon (degE7) against the first fix
and relative_alt (mm) as z; yaw: ATTITUDE.yaw (rad, NED); their targets: ATTITUDE_TARGET q,
thrust (unless type_mask ignores them), else the SET_ATTITUDE_TARGET sent to the vehicle.
"""
from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from typing import NamedTuple

import numpy as np

from mavwire.modes import MAV_AUTOPILOT_INVALID, NOT_VEHICLE_TYPES
from .geodesy import geodetic_to_local_enu
from .records import (FLAG_GLOBAL, MERGED, LogData, PositionSamples, Targets, YawSamples)
from .samples import (Rejects, rejected_positions, attitude_samples, mavlink_euler_from_quat, ned_to_enu, no_position,
                      psi_from_mavlink, psi_from_quat, unit_rows, validate)
from .flight_state import LandedState, StateBeat, tlog_flight_state
from .targets import PositionTargetRow, tlog_position_targets
from .tlog_scan import (MSG_ATTITUDE, MSG_EXT_STATE, MSG_GLOBAL, MSG_HEARTBEAT, MSG_LOCAL,
                        MSG_ODOMETRY, MSG_POS_TARGET, MSG_SET_POS_TARGET, MSG_TARGET, WANTED,
                        scan_tlog)

__all__ = ["read_tlog", "Row", "Candidate", "ODOM_FRAMES", "vehicle_clock", "CLOCK_RATE_TOL"]

#: ODOMETRY frame_id values read as a local position
ODOM_FRAMES = {1: "LOCAL_NED", 20: "LOCAL_FRD"}
#: the time base "auto" takes the vehicle's clock when it runs faster or slower than the record
#: clock by more than this fraction (a simulation with --speedup, a lockstep one); a real
#: vehicle's clock and the recorder's agree far better, but a telemetry radio's buffering moves
#: the record stamps (the shared arduplane-quadplane.tlog: 1.05 over stretches of 50 messages)
CLOCK_RATE_TOL = 0.1
#: messages per stretch over which vehicle_clock measures the clock rate
RATE_PAIRS = 50


class Row(NamedTuple):
    """One message of a stream: record stamp and vehicle time (us), source system, the values
    used, ``extra`` (ODOMETRY frame_id, a target's type_mask), file order, and for
    SET_ATTITUDE_TARGET the target system."""

    rec_us: int
    veh_us: int
    sysid: int
    values: tuple
    extra: int | None
    order: int
    target_system: int | None = None


class Candidate(NamedTuple):
    """A position or yaw candidate: its row and the yaw it gives (ODOMETRY q, ATTITUDE), if any."""

    row: Row
    psi: float | None


class Beat(NamedTuple):
    """A non-GCS HEARTBEAT: record stamp, source system, custom_mode, base_mode, system_status."""

    t_us: int
    sysid: int
    custom_mode: int
    base_mode: int
    system_status: int


class ExtState(NamedTuple):
    """An EXTENDED_SYS_STATE: record stamp, source system, landed_state."""

    t_us: int
    sysid: int
    landed_state: int


def vehicle_clock(rows: dict, vehicle: int | None):
    """The vehicle's clock as a function of the record clock, from the vehicle's own timed
    messages (ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ODOMETRY, ATTITUDE_TARGET):
    ``(to_vehicle, rate)``, ``to_vehicle(rec_us) -> veh_us`` piecewise linear through the pairs
    (record time, vehicle time) in file order, the vehicle time made non-decreasing (a reboot
    holds it), and ``rate`` the vehicle seconds per record second (the median over stretches of
    ``RATE_PAIRS`` messages: a recorder's pause is one stretch); ``(None, nan)`` without two such
    messages. A message is recorded when it arrives, so a mapped time is
    late by the link's delay (milliseconds on loopback)."""
    pairs = sorted(((r.order, r.rec_us, r.veh_us) for n in ("ATTITUDE", "LOCAL_POSITION_NED",
                    "GLOBAL_POSITION_INT", "ODOMETRY", "ATTITUDE_TARGET")
                    for r in rows[n] if r.sysid == vehicle and r.veh_us >= 0))
    if len(pairs) < 2:
        return None, math.nan
    rec = np.array([p[1] for p in pairs], dtype=np.int64)
    veh = np.maximum.accumulate(np.array([p[2] for p in pairs], dtype=np.int64))
    rec = np.maximum.accumulate(rec)
    if not rec[-1] > rec[0]:
        return None, math.nan
    # the rate: the median over stretches of RATE_PAIRS messages, so that a recorder that paused
    # (or a vehicle that rebooted) in one stretch does not decide it
    idx = np.unique(np.r_[np.arange(0, rec.size, RATE_PAIRS), rec.size - 1])
    d_rec, d_veh = np.diff(rec[idx]).astype(float), np.diff(veh[idx]).astype(float)
    ok = d_rec > 0
    rate = float(np.median(d_veh[ok] / d_rec[ok]))
    recf, vehf = rec.astype(float), veh.astype(float)

    def to_vehicle(t_us: np.ndarray) -> np.ndarray:
        return np.rint(np.interp(np.asarray(t_us, dtype=float), recf, vehf)).astype(np.int64)

    return to_vehicle, rate


def read_tlog(path: Path, position_source: str, time_base: str, sysid: int | None, progress,
               targets_source: str = "auto") -> LogData:
    try:
        data = bytearray(path.read_bytes())
    except OSError as e:
        raise ValueError(f"cannot read {path}: {e.strerror or e}") from None
    rej = Rejects()
    messages: Counter = Counter()
    rows: dict[str, list[Row]] = {"LOCAL_POSITION_NED": [], "GLOBAL_POSITION_INT": [], "ODOMETRY": [],
                                  "ATTITUDE": [], "ATTITUDE_TARGET": [], "SET_ATTITUDE_TARGET": []}
    vehicle = sysid
    autopilots: dict = {}
    first_pos_sys = None
    order = 0
    # position targets and flight state (record time): see mavbridge.logs.targets
    target_rows: dict[str, list] = {"SET_POSITION_TARGET_LOCAL_NED": [], "POSITION_TARGET_LOCAL_NED": []}
    beats: list[Beat] = []
    ext_state: list[ExtState] = []
    for t, src, mid, msg in scan_tlog(data, rej, progress):
        name = WANTED[mid]
        messages[name] += 1
        order += 1
        if mid in (MSG_SET_POS_TARGET, MSG_POS_TARGET):
            target_rows[name].append(PositionTargetRow(
                t, src, getattr(msg, "target_system", src), msg.coordinate_frame, msg.type_mask,
                (msg.x, msg.y, msg.z, msg.yaw)))
            continue
        if mid == MSG_EXT_STATE:
            ext_state.append(ExtState(t, src, msg.landed_state))
            continue
        if mid == MSG_HEARTBEAT:
            if msg.type not in NOT_VEHICLE_TYPES and msg.autopilot != MAV_AUTOPILOT_INVALID:
                autopilots.setdefault(src, int(msg.autopilot))
                beats.append(Beat(t, src, msg.custom_mode, msg.base_mode, msg.system_status))
                if vehicle is None:
                    vehicle = src
            continue
        if mid == MSG_ODOMETRY:
            row = Row(t, msg.time_usec, src, (msg.x, msg.y, msg.z, *msg.q), msg.frame_id, order)
        else:
            tv = msg.time_boot_ms * 1000
            if mid == MSG_ATTITUDE:
                row = Row(t, tv, src, (msg.roll, msg.pitch, msg.yaw), None, order)
            elif mid == MSG_LOCAL:
                row = Row(t, tv, src, (msg.x, msg.y, msg.z), None, order)
            elif mid == MSG_GLOBAL:
                row = Row(t, tv, src, (msg.lat, msg.lon, msg.relative_alt), None, order)
            elif mid == MSG_TARGET:
                row = Row(t, tv, src, (*msg.q, msg.thrust), msg.type_mask, order)
            else:  # SET_ATTITUDE_TARGET
                row = Row(t, tv, src, (*msg.q, msg.thrust), msg.type_mask, order, msg.target_system)
        rows[name].append(row)
        if first_pos_sys is None and mid in (MSG_LOCAL, MSG_GLOBAL, MSG_ODOMETRY):
            first_pos_sys = src
    if vehicle is None:
        vehicle = first_pos_sys
    if not messages:
        raise ValueError(f"{path}: no readable MAVLink records (not a tlog, or entirely corrupted): "
                         "no position data")

    names = ("LOCAL_POSITION_NED", "ODOMETRY", "GLOBAL_POSITION_INT")
    if position_source == "auto":
        if rows["LOCAL_POSITION_NED"] and any(r.extra in ODOM_FRAMES for r in rows["ODOMETRY"]):
            src_name = MERGED
        else:
            src_name = next((n for n in names if rows[n]), None)
        if src_name is None:
            raise no_position(path, names, dict(messages))
    else:
        src_name = position_source
        if not all(rows[n] for n in src_name.split("+")):
            raise no_position(path, [src_name], dict(messages))

    to_vehicle, rate = (None, math.nan) if time_base == "record" else vehicle_clock(rows, vehicle)
    notes: list[str] = []
    if time_base == "auto":
        time_base = "vehicle" if to_vehicle is not None and abs(rate - 1.0) > CLOCK_RATE_TOL else "record"
        if time_base == "vehicle":
            notes.append(f"the vehicle's clock ran {rate:.2f} times as fast as the record clock (a "
                         "simulation sped up or slowed down): vehicle time throughout, the record "
                         "times of the sent setpoints, position targets and flight state mapped "
                         "onto it")
    vt = time_base == "vehicle"
    if vt and to_vehicle is None:
        raise ValueError(f"{path}: no message of system {vehicle} carries the vehicle's time: "
                         "use the record time base")

    def stream(name: str, stream_name: str, values=lambda r: r.values) -> list:
        mine = [r for r in rows[name] if r.sysid == vehicle]
        rej.add(stream_name, "other system id", len(rows[name]) - len(mine))
        keep = validate(stream_name, [r.veh_us if vt else r.rec_us for r in mine], [values(r) for r in mine],
                         rej, None if vt else [r.veh_us for r in mine])
        return [mine[i] for i in keep]

    def times(rs: list) -> np.ndarray:
        return np.array([r.veh_us if vt else r.rec_us for r in rs], dtype=np.int64)

    origin = None
    yaw_src = "ATTITUDE.yaw (rad, NED)"
    if src_name != "GLOBAL_POSITION_INT":
        # LOCAL_POSITION_NED and/or ODOMETRY, one position stream in file order (as the bridge's
        # telemetry takes both); ODOMETRY also gives yaw (its q), merged with ATTITUDE's
        use_lpn = src_name in ("LOCAL_POSITION_NED", MERGED)
        use_odo = src_name in ("ODOMETRY", MERGED)
        cand = []
        if use_lpn:
            lpn = [r for r in rows["LOCAL_POSITION_NED"] if r.sysid == vehicle]
            rej.add("position", "other system id", len(rows["LOCAL_POSITION_NED"]) - len(lpn))
            cand += [Candidate(r, None) for r in lpn]
        if use_odo:
            odo = [r for r in rows["ODOMETRY"] if r.sysid == vehicle]
            rej.add("position", "other system id", len(rows["ODOMETRY"]) - len(odo))
            good = [r for r in odo if r.extra in ODOM_FRAMES]
            rej.add("position", "unsupported ODOMETRY frame_id", len(odo) - len(good))
            fin = [r for r in good if all(map(math.isfinite, r.values))]
            rej.add("position", "non-finite field", len(good) - len(fin))
            q = np.array([r.values[3:] for r in fin], dtype=float).reshape(-1, 4)
            unit = unit_rows(q)
            rej.add("position", "non-unit quaternion", int(np.count_nonzero(~unit)))
            fin = [r for r, u in zip(fin, unit) if u]
            cand += [Candidate(r, p) for r, p in zip(fin, psi_from_quat(q[unit]).tolist())]
        cand.sort(key=lambda c: c.row.order)
        if src_name == MERGED:  # one position source, as the bridge's Telemetry: ODOMETRY only
            last_lpn, one = -math.inf, []  # while no LOCAL_POSITION_NED came for a second
            for c in cand:
                if c.psi is None:
                    last_lpn = c.row.rec_us
                elif c.row.rec_us - last_lpn < 1_000_000:
                    continue
                one.append(c)
            rej.add("position", "ODOMETRY while LOCAL_POSITION_NED streams", len(cand) - len(one))
            cand = one
        keep = validate("position", [c.row.veh_us if vt else c.row.rec_us for c in cand],
                         [c.row.values[:3] for c in cand], rej, None if vt else [c.row.veh_us for c in cand])
        cand = [cand[i] for i in keep]
        prow = [c.row for c in cand]
        pos = ned_to_enu(np.array([r.values[:3] for r in prow], dtype=float).reshape(-1, 3))
        flags = np.zeros(len(prow), np.uint8)
        # yaw: ATTITUDE (unless ODOMETRY alone was asked for) and the accepted ODOMETRY's q
        ycand = []
        if src_name != "ODOMETRY":
            att = [r for r in rows["ATTITUDE"] if r.sysid == vehicle]
            rej.add("yaw", "other system id", len(rows["ATTITUDE"]) - len(att))
            fin = [r for r in att if all(map(math.isfinite, r.values))]
            rej.add("yaw", "non-finite field", len(att) - len(fin))
            psi = psi_from_mavlink(np.array([r.values for r in fin], dtype=float).reshape(-1, 3)).tolist()
            ycand += [Candidate(r, p) for r, p in zip(fin, psi)]
        ycand += [c for c in cand if c.psi is not None]
        ycand.sort(key=lambda c: c.row.order)
        keep = validate("yaw", [c.row.veh_us if vt else c.row.rec_us for c in ycand], [(c.psi,) for c in ycand],
                         rej, None if vt else [c.row.veh_us for c in ycand])
        ycand = [ycand[i] for i in keep]
        yaw = YawSamples(times([c.row for c in ycand]), np.array([c.psi for c in ycand], dtype=float))
        if src_name == "ODOMETRY":
            yaw_src = "ODOMETRY.q (FRD -> NED)"
        elif src_name == MERGED:
            yaw_src = "ATTITUDE.yaw and ODOMETRY.q (FRD -> NED), in arrival order"
        frames_used = sorted({ODOM_FRAMES[r.extra] for r in prow if r.extra is not None})
        pos_label = {
            "LOCAL_POSITION_NED": "LOCAL_POSITION_NED (x, y, z NED -> ENU)",
            "ODOMETRY": f"ODOMETRY (x, y, z {'/'.join(frames_used) or 'LOCAL_NED'} -> ENU)",
            MERGED: "LOCAL_POSITION_NED + ODOMETRY (x, y, z NED -> ENU; ODOMETRY only while no "
                    "LOCAL_POSITION_NED came for 1 s; in arrival order, as the bridge's telemetry "
                    "takes them)"}[src_name]
    else:
        att = stream("ATTITUDE", "yaw")
        yaw = YawSamples(times(att), psi_from_mavlink(np.array([r.values for r in att], dtype=float).reshape(-1, 3)))
        g = [r for r in rows["GLOBAL_POSITION_INT"] if r.sysid == vehicle]
        nofix = sum(1 for r in g if r.values[0] == 0 and r.values[1] == 0)
        if g and nofix == len(g):
            others = [n for n in names if n != "GLOBAL_POSITION_INT"]
            raise ValueError(
                f"{path}: no position data: the log has neither {' nor '.join(others)}, and all "
                f"{nofix} GLOBAL_POSITION_INT samples have no GPS fix (lat = lon = 0)")
        rej.add("position", "no GPS fix (lat = lon = 0)", nofix)
        g = [r for r in rows["GLOBAL_POSITION_INT"]
             if not (r.sysid == vehicle and r.values[0] == 0 and r.values[1] == 0)]
        bad = [r for r in g if abs(r.values[0]) > 900_000_000 or abs(r.values[1]) > 1_800_000_000]
        rej.add("position", "latitude/longitude out of range", len(bad))
        rows["GLOBAL_POSITION_INT"] = [r for r in g if abs(r.values[0]) <= 900_000_000
                                       and abs(r.values[1]) <= 1_800_000_000]
        prow = stream("GLOBAL_POSITION_INT", "position")
        if prow:
            lat = np.array([r.values[0] for r in prow], dtype=float) * 1e-7
            lon = np.array([r.values[1] for r in prow], dtype=float) * 1e-7
            up = np.array([r.values[2] for r in prow], dtype=float) * 1e-3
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
        n_read = sum(len(rows[n]) for n in src_name.split("+"))
        raise rejected_positions(path, n_read, src_name, rej)

    targets = None
    if targets_source == "auto":
        targets_source = "ATTITUDE_TARGET" if rows["ATTITUDE_TARGET"] else "SET_ATTITUDE_TARGET"
    if targets_source == "ATTITUDE_TARGET":
        trow = stream("ATTITUDE_TARGET", "target", lambda r: r.values[:4])
        tlabel = "ATTITUDE_TARGET (q, thrust)"
    elif rows["SET_ATTITUDE_TARGET"]:
        # no target reported by the vehicle: the setpoints sent to it (e.g. by the bridge)
        # (from any system: the bridge is by default a component of the vehicle's system); their
        # time_boot_ms is the sender's clock: the record time, on the vehicle's clock if asked
        sent = [r for r in rows["SET_ATTITUDE_TARGET"] if r.target_system in (vehicle, 0)]
        rej.add("target", "SET_ATTITUDE_TARGET not for the vehicle",
                len(rows["SET_ATTITUDE_TARGET"]) - len(sent))
        if vt:
            mapped = to_vehicle(np.array([r.rec_us for r in sent], dtype=np.int64))
            sent = [r._replace(veh_us=int(v)) for r, v in zip(sent, mapped)]
        keep = validate("target", [r.veh_us if vt else r.rec_us for r in sent], [r.values[:4] for r in sent], rej)
        trow = [sent[i] for i in keep]
        tlabel = "SET_ATTITUDE_TARGET sent to the vehicle (q, thrust)" + (
            ", record time on the vehicle's clock" if vt else "")
    else:
        trow = []
    if trow:
        ign = [r for r in trow if r.extra & 128]
        rej.add("target", "attitude ignored (type_mask bit 128)", len(ign))
        trow = [r for r in trow if not r.extra & 128]
        q = np.array([r.values[:4] for r in trow], dtype=float).reshape(-1, 4)
        unit = unit_rows(q)
        rej.add("target", "non-unit quaternion", int(np.count_nonzero(~unit)))
        trow = [r for r, u in zip(trow, unit) if u]
        if trow:
            thrust = np.array([r.values[4] if not r.extra & 64 and math.isfinite(r.values[4]) else math.nan
                               for r in trow])
            targets = Targets(times(trow), *mavlink_euler_from_quat(q[unit]), thrust, tlabel)

    att_rows = [r for r in rows["ATTITUDE"] if r.sysid == vehicle]
    attitude = attitude_samples([r.veh_us if vt else r.rec_us for r in att_rows], [r.values for r in att_rows],
                         "ATTITUDE roll, pitch, yaw (rad, NED)")
    used_rows = [r for n in rows if n != "SET_ATTITUDE_TARGET" for r in rows[n] if r.sysid == vehicle]
    tt = [r.veh_us if vt else r.rec_us for r in used_rows]
    t0, t_end = min(tt), max(tt)
    if vt:
        first = min(used_rows, key=lambda r: r.rec_us)
        epoch_offset = int(first.rec_us - first.veh_us)
        base = "vehicle time (time_boot_ms / time_usec), us since boot"
    else:
        epoch_offset = 0
        base = "tlog record time, us since the Unix epoch"
    # position targets and flight state are on the record clock (HEARTBEAT has no time of its
    # own, SET_POSITION_TARGET_LOCAL_NED's is the sender's): mapped onto the vehicle's clock
    def on_clock(t_us: list) -> list:
        return [int(v) for v in to_vehicle(np.array(t_us, dtype=np.int64))] if vt and t_us else t_us

    position_targets = tlog_position_targets(
        {n: [r._replace(t_us=t) for r, t in zip(v, on_clock([r.t_us for r in v]))]
         for n, v in target_rows.items()}, vehicle, rej)
    mine_beats = [b for b in beats if b.sysid == vehicle]
    mine_ext = [e for e in ext_state if e.sysid == vehicle]
    state = tlog_flight_state(
        [StateBeat(t, b.custom_mode, b.base_mode, b.system_status)
         for b, t in zip(mine_beats, on_clock([b.t_us for b in mine_beats]))],
        [LandedState(t, e.landed_state) for e, t in zip(mine_ext, on_clock([e.t_us for e in mine_ext]))],
        autopilots.get(vehicle))
    return LogData(path=path, format="tlog", position_source=pos_label, yaw_source=yaw_src,
                   time_base=base, sysid=vehicle, t0_us=int(t0), t_end_us=int(t_end),
                   epoch_offset_us=epoch_offset, position=position, yaw=yaw, targets=targets,
                   messages=dict(messages), rejected=rej.as_dict(), notes=notes, origin=origin,
                   attitude=attitude, autopilot=autopilots.get(vehicle),
                   position_targets=position_targets, flight_state=state)
