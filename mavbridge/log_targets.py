"""The autopilot's own position target in a log, where the vehicle flew it, and the reference
``gsq replay`` makes of it.

Where a log holds the position target the vehicle was flying, replay uses it as the reference by
default and compares commands only over the stretches where the vehicle was flying it. Per
format (read by :mod:`mavbridge.logs`, converted here with :mod:`mavbridge.frames`):

=========  ==================================================  ===================================
format     target (what is read)                               flying it (the flight state)
=========  ==================================================  ===================================
tlog       ``SET_POSITION_TARGET_LOCAL_NED`` sent to the       the vehicle's HEARTBEAT: armed, mode
           vehicle, or the vehicle's own                       GUIDED (ArduPilot) or OFFBOARD (PX4),
           ``POSITION_TARGET_LOCAL_NED``: x, y, z (m, NED),    in the air (EXTENDED_SYS_STATE
           yaw (rad, NED); coordinate_frame LOCAL_NED only;    landed_state IN_AIR where the log
           type_mask bits 0-2 and 10 (ignored x, y, z, yaw)    has it, else system_status ACTIVE,
           are honoured: an ignored field is no reference      which ArduPilot reports while not
                                                               landed)
.bin       ``PSCN.TPN``, ``PSCE.TPE``, ``PSCD.TPD`` (target    ``MODE.ModeNum`` = 4 (GUIDED) and
           position relative to the EKF origin, m, NED:        ``ARM.ArmState`` = 1
           ArduPilot's AC_PosControl logs the cm target
           times 0.01); no yaw
.ulg       ``trajectory_setpoint`` ``position[0..2]`` (or      ``vehicle_status``: nav_state 14
           ``x, y, z`` in older logs) (m, NED), ``yaw`` (rad,  (OFFBOARD), arming_state 2 (armed);
           NED); NaN = not controlled, no reference            ``vehicle_land_detected.landed`` = 0
                                                               where the log has it
=========  ==================================================  ===================================

A target is *fresh* while its newest sample is at most the stale timeout old. A *segment* is a
stretch where the target is fresh and the flight state says the vehicle flies it; a flight state
sample is believed for :data:`STATE_TIMEOUT_S` (3 s: HEARTBEAT comes at 1 Hz). Take-off and
landing are outside the segments: ArduCopter's LAND and PX4's land are other modes, take-off in
GUIDED precedes the first SET_POSITION_TARGET_LOCAL_NED, and a landed state of TAKEOFF or
LANDING is not IN_AIR.

The reference (:func:`target_reference`) interpolates each field linearly between the samples
that set it (yaw unwrapped), held before the first and after the last. A field no sample sets
comes from elsewhere, and the summary says so: yaw from the autopilot's attitude target
(``LogData.targets``: ATTITUDE_TARGET, ATT.DesYaw, vehicle_attitude_setpoint) where the log has
it, else the measured yaw; a position axis from the measured position.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import frames

__all__ = ["PositionTargets", "FlightState", "Segment", "STATE_TIMEOUT_S", "TLOG_TARGETS",
           "FIELD_NAMES", "tlog_position_targets", "tlog_flight_state", "dataflash_targets",
           "ulog_targets", "state_from_samples", "flight_segments", "in_segments",
           "target_reference", "pick_target"]

#: how long one flight state sample (e.g. a 1 Hz HEARTBEAT) is believed, s
STATE_TIMEOUT_S = 3.0
#: the tlog's target messages (:func:`pick_target` says which ``"auto"`` uses)
TLOG_TARGETS = ("SET_POSITION_TARGET_LOCAL_NED", "POSITION_TARGET_LOCAL_NED")
FIELD_NAMES = ("x", "y", "z", "yaw")
MAV_FRAME_LOCAL_NED = 1
#: POSITION_TARGET_TYPEMASK bits: X, Y, Z ignored (bits 0-2), YAW ignored (bit 10)
_IGNORE_BITS = (1, 2, 4, 1024)


@dataclass
class PositionTargets:
    """The autopilot's position target, world ENU (m) and model yaw psi (rad, wrapped).

    Attributes
    ----------
    t_us : int64 (N,)
        Strictly increasing, the log's clock.
    pos : float (N, 3)
        x east, y north, z up (m); NaN where the sample does not set that axis.
    psi : float (N,)
        Model yaw (rad); NaN where the sample does not set it.
    source : str
        The message and fields.
    """

    t_us: np.ndarray
    pos: np.ndarray
    psi: np.ndarray
    source: str

    def __len__(self) -> int:
        return int(self.t_us.shape[0])

    def fields_set(self) -> tuple[str, ...]:
        """The fields (x, y, z, yaw in the model frame's names) at least one sample sets."""
        cols = np.column_stack([self.pos, self.psi]) if len(self) else np.zeros((0, 4))
        return tuple(n for n, c in zip(FIELD_NAMES, np.isfinite(cols).any(axis=0)) if c)

    @classmethod
    def from_ned(cls, t_us, ned, yaw_ned, source: str) -> "PositionTargets":
        """From NED positions (N, 3) and MAVLink/PX4 yaw (rad, NED, clockwise from north); NaN
        marks a field the sample does not set. Samples that set nothing are left out."""
        t = np.asarray(t_us, dtype=np.int64).reshape(-1)
        ned = np.asarray(ned, dtype=float).reshape(-1, 3)
        yaw = np.asarray(yaw_ned, dtype=float).reshape(-1)
        if not (t.shape[0] == ned.shape[0] == yaw.shape[0]):
            raise ValueError("targets: t_us, ned and yaw must have the same length")
        pos = np.zeros((0, 3))
        if t.shape[0]:
            # the one conversion; an unset (NaN) axis stays unset on the axis it maps to
            unset = np.isnan(ned)
            pos = np.asarray(frames.ned_to_enu(np.where(unset, 0.0, ned)), dtype=float).reshape(-1, 3)
            pos[np.asarray(frames.ned_to_enu(unset.astype(float))).reshape(-1, 3) != 0] = math.nan
        psi = np.full(t.shape[0], math.nan)
        ok = np.isfinite(yaw)
        if np.any(ok):
            z = np.zeros(int(np.count_nonzero(ok)))
            psi[ok] = np.asarray(frames.model_euler_from_mavlink(z, z, yaw[ok])[2], dtype=float).reshape(-1)
        some = np.isfinite(np.column_stack([pos, psi])).any(axis=1)
        return cls(t[some], pos[some], psi[some], source)


@dataclass
class FlightState:
    """Whether the vehicle was flying its position target, sampled: ``ok[k]`` holds from
    ``t_us[k]`` until the next sample, for at most ``timeout_us``; ``source`` says what was read."""

    t_us: np.ndarray
    ok: np.ndarray
    source: str
    timeout_us: int = int(STATE_TIMEOUT_S * 1e6)

    def __len__(self) -> int:
        return int(self.t_us.shape[0])


class Segment(NamedTuple):
    """A stretch [t0_us, t1_us) where the vehicle flew its position target."""

    t0_us: int
    t1_us: int


def tlog_position_targets(rows: dict, vehicle, rej, validate) -> dict[str, PositionTargets]:
    """The tlog's target streams (:data:`TLOG_TARGETS`) that hold any usable sample.

    ``rows[name]`` lists ``(t_us, source system, target system, coordinate_frame, type_mask,
    (x, y, z, yaw))`` in file order: POSITION_TARGET_LOCAL_NED from the vehicle,
    SET_POSITION_TARGET_LOCAL_NED to it (from anyone, e.g. the GCS). ``rej`` counts what is
    dropped (stream ``"position target"``); ``validate`` is the readers' finite-and-increasing
    check (:func:`mavbridge.logs._validate`).
    """
    out = {}
    for name in TLOG_TARGETS:
        rs = rows.get(name, [])
        if name == "POSITION_TARGET_LOCAL_NED":
            mine = [r for r in rs if r[1] == vehicle]
            rej.add("position target", f"{name} from another system", len(rs) - len(mine))
        else:
            mine = [r for r in rs if r[2] in (vehicle, 0)]
            rej.add("position target", f"{name} not for the vehicle", len(rs) - len(mine))
        local = [r for r in mine if r[3] == MAV_FRAME_LOCAL_NED]
        rej.add("position target", f"{name}: coordinate_frame not LOCAL_NED", len(mine) - len(local))
        vals = [tuple(math.nan if r[4] & bit else v for bit, v in zip(_IGNORE_BITS, r[5]))
                for r in local]
        none = [i for i, v in enumerate(vals) if all(map(math.isnan, v))]
        rej.add("position target", f"{name}: type_mask ignores x, y, z and yaw", len(none))
        keep_i = [i for i, v in enumerate(vals) if not all(map(math.isnan, v))]
        # NaN marks "not set" here: check finiteness of the fields that are set only
        chk = [tuple(0.0 if math.isnan(a) else a for a in vals[i]) for i in keep_i]
        k = validate("position target", [local[i][0] for i in keep_i], chk, rej)
        sel = [keep_i[i] for i in k]
        if not sel:
            continue
        v = np.array([vals[i] for i in sel], dtype=float).reshape(-1, 4)
        t = [local[i][0] for i in sel]
        tgt = PositionTargets.from_ned(t, v[:, :3], v[:, 3], (
            f"{name} {'sent to the vehicle' if name.startswith('SET') else 'from the vehicle'}"
            " (x, y, z, yaw; LOCAL_NED, type_mask honoured)"))
        if len(tgt):
            out[name] = tgt
    return out


def _intervals(t: np.ndarray, ok: np.ndarray, hold_us: int, end_us: int | None = None) -> list:
    """Merged [a, b) where ``ok[k]`` holds from t[k] to min(t[k+1], t[k] + hold_us)."""
    out: list = []
    n = t.shape[0]
    tl = t.tolist()
    okl = ok.tolist()
    for k in range(n):
        if not okl[k]:
            continue
        a = tl[k]
        b = a + hold_us
        if k + 1 < n:
            b = min(b, tl[k + 1])
        elif end_us is not None:
            b = min(b, max(end_us, a))
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return out


def flight_segments(targets: PositionTargets, state: FlightState | None, max_age_us: int,
                    end_us: int | None = None) -> list[Segment]:
    """The segments where the target was fresh (its newest sample at most ``max_age_us`` old)
    and the flight state, when known, says the vehicle flew it; ``end_us`` bounds the last."""
    if targets is None or len(targets) == 0:
        return []
    fresh = _intervals(targets.t_us, np.ones(len(targets), bool), int(max_age_us), end_us)
    if state is None:
        return [Segment(int(a), int(b)) for a, b in fresh if b > a]
    flying = _intervals(state.t_us, state.ok, int(state.timeout_us), end_us)
    out = []
    i = j = 0
    while i < len(fresh) and j < len(flying):
        a = max(fresh[i][0], flying[j][0])
        b = min(fresh[i][1], flying[j][1])
        if b > a:
            out.append(Segment(int(a), int(b)))
        if fresh[i][1] < flying[j][1]:
            i += 1
        else:
            j += 1
    return out


def in_segments(t_us, segments: list[Segment]) -> np.ndarray:
    """Boolean mask: which times lie in one of the segments."""
    t = np.asarray(t_us, dtype=np.int64)
    m = np.zeros(t.shape, bool)
    for s in segments:
        m |= (t >= s.t0_us) & (t < s.t1_us)
    return m


def _interp_column(t_us: np.ndarray, v: np.ndarray, unwrap: bool = False):
    ok = np.isfinite(v)
    if not np.any(ok):
        return None
    t, v = t_us[ok].astype(float), v[ok]
    return t, (np.unwrap(v) if unwrap else v)


def target_reference(targets: PositionTargets, anchor_us: int, *, yaw_fallback=None,
                     position_fallback=None):
    """The reference ``f(t) -> (x, y, z, psi)`` (t in s since ``anchor_us``) of a target.

    Parameters
    ----------
    targets : PositionTargets
    anchor_us : int
        The replay's grid anchor (the reference's t = 0) on the log's clock.
    yaw_fallback : (t_us, psi) arrays, optional
        Model yaw (rad) where no target sample sets yaw.
    position_fallback : (t_us, pos (N, 3)) arrays, optional
        World ENU positions (m) for an axis no target sample sets.

    Returns
    -------
    f : callable
        Linear interpolation of each field between the samples that set it (psi unwrapped),
        held outside them.
    used : dict
        Per field (x, y, z, psi): ``"target"``, ``"fallback"``.

    Raises
    ------
    ValueError
        A field neither the target nor its fallback gives.
    """
    t = targets.t_us
    cols = []
    used = {}
    for c, name in enumerate(("x", "y", "z", "psi")):
        v = targets.psi if c == 3 else targets.pos[:, c]
        col = _interp_column(t, v, unwrap=(c == 3))
        used[name] = "target"
        if col is None:
            fb = yaw_fallback if c == 3 else position_fallback
            if fb is not None and len(fb[0]):
                ft = np.asarray(fb[0], dtype=np.int64)
                fv = np.asarray(fb[1], dtype=float)
                col = _interp_column(ft, fv if c == 3 else fv.reshape(-1, 3)[:, c], unwrap=(c == 3))
            if col is None:
                raise ValueError(f"the position target ({targets.source}) sets no {name} and "
                                 "there is nothing to take it from")
            used[name] = "fallback"
        cols.append(col)
    a = float(anchor_us)
    interp = np.interp

    def f(ts: float) -> np.ndarray:
        tu = a + ts * 1e6
        return np.array([interp(tu, ct, cv) for ct, cv in cols])

    return f, used


# --------------------------------------------------------------------------- flight state
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_ACTIVE = 4
MAV_LANDED_STATE_IN_AIR = 2
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12


def _target_mode(autopilot: int | None, custom_mode: int) -> bool:
    from .modes import ARDUCOPTER, PX4_MAIN

    if autopilot == MAV_AUTOPILOT_PX4:
        return (custom_mode >> 16) & 0xFF == PX4_MAIN["OFFBOARD"]
    return custom_mode == ARDUCOPTER["GUIDED"]


def tlog_flight_state(heartbeats: list, extended: list, autopilot: int | None) -> FlightState | None:
    """The flight state of a tlog's vehicle.

    ``heartbeats``: ``(t_us, custom_mode, base_mode, system_status)`` of the vehicle's
    HEARTBEATs in time order; ``extended``: ``(t_us, landed_state)`` of its EXTENDED_SYS_STATE.
    Flying the target: armed, GUIDED (ArduPilot) / OFFBOARD (PX4), and in the air: landed_state
    IN_AIR (the newest at or before the HEARTBEAT, not older than the state timeout) where the log
    has EXTENDED_SYS_STATE, else system_status ACTIVE.
    """
    if not heartbeats:
        return None
    t = np.array([h[0] for h in heartbeats], dtype=np.int64)
    mode = np.array([_target_mode(autopilot, h[1]) for h in heartbeats], bool)
    armed = np.array([bool(h[2] & MAV_MODE_FLAG_SAFETY_ARMED) for h in heartbeats], bool)
    timeout = int(STATE_TIMEOUT_S * 1e6)
    if extended:
        # one state stream: each HEARTBEAT and EXTENDED_SYS_STATE sample re-evaluates it
        te = np.array([e[0] for e in extended], dtype=np.int64)
        le = np.array([e[1] for e in extended], dtype=np.int64)
        tt = np.union1d(t, te)
        jh = np.searchsorted(t, tt, side="right") - 1
        je = np.searchsorted(te, tt, side="right") - 1
        okh = (jh >= 0) & (tt - t[np.maximum(jh, 0)] <= timeout)
        oke = (je >= 0) & (tt - te[np.maximum(je, 0)] <= timeout)
        ok = okh & oke & mode[np.maximum(jh, 0)] & armed[np.maximum(jh, 0)] \
            & (le[np.maximum(je, 0)] == MAV_LANDED_STATE_IN_AIR)
        src = ("HEARTBEAT (armed, GUIDED/OFFBOARD) and EXTENDED_SYS_STATE (landed_state IN_AIR)")
        return FlightState(tt, ok, src, timeout)
    air = np.array([h[3] == MAV_STATE_ACTIVE for h in heartbeats], bool)
    src = "HEARTBEAT (armed, GUIDED/OFFBOARD, system_status ACTIVE: in the air)"
    return FlightState(t, mode & armed & air, src, timeout)


def state_from_samples(streams: list, source: str, timeout_us: int) -> FlightState | None:
    """A flight state that is ok where every stream's newest sample says ok.

    ``streams``: ``(t_us, ok)`` array pairs (each in time order), e.g. mode, arming, landed. A
    stream with no sample before a time makes the state not ok there; a sample is believed
    until the next one (not for a limited time: logged on change).
    """
    streams = [(np.asarray(t, dtype=np.int64), np.asarray(o, bool)) for t, o in streams]
    if not streams or any(t.shape[0] == 0 for t, _ in streams):
        return None
    tt = streams[0][0]
    for t, _ in streams[1:]:
        tt = np.union1d(tt, t)
    ok = np.ones(tt.shape, bool)
    for t, o in streams:
        j = np.searchsorted(t, tt, side="right") - 1
        ok &= (j >= 0) & o[np.maximum(j, 0)]
    return FlightState(tt, ok, source, timeout_us)


# --------------------------------------------------------------------------- .bin, .ulg
#: PSCN, PSCE and PSCD of one position-controller run are stamped separately: matched within
_PSC_MATCH_US = 20_000
_ON_CHANGE_US = 1 << 62  # states logged on change are believed until the next sample


def _nearest(t_ref: np.ndarray, t: np.ndarray, v: np.ndarray, tol_us: int) -> np.ndarray:
    """v at the sample of t nearest each t_ref (NaN when none is within tol_us)."""
    out = np.full(t_ref.shape, math.nan)
    if t.shape[0] == 0:
        return out
    j = np.clip(np.searchsorted(t, t_ref), 1, max(t.shape[0] - 1, 1))
    jl = np.maximum(j - 1, 0)
    jr = np.minimum(j, t.shape[0] - 1)
    pick = np.where(np.abs(t[jl] - t_ref) <= np.abs(t[jr] - t_ref), jl, jr)
    ok = np.abs(t[pick] - t_ref) <= tol_us
    out[ok] = v[pick[ok]]
    return out


def dataflash_targets(psc: dict, state: dict, rej, validate):
    """ArduPilot .bin: the position controller's target (PSCN.TPN, PSCE.TPE, PSCD.TPD: m NED
    relative to the EKF origin) and the flight state (MODE.ModeNum GUIDED, ARM.ArmState).

    ``psc[name]``: ``(TimeUS, value)``; ``state["mode"]``, ``state["arm"]``: ``(TimeUS, n)``.
    Returns ``({"PSCN/PSCE/PSCD": PositionTargets} or {}, FlightState or None)``.
    """
    from .modes import ARDUCOPTER

    cols = {}
    for name in ("PSCN", "PSCE", "PSCD"):
        rs = psc.get(name, [])
        k = validate("position target", [r[0] for r in rs], [(r[1],) for r in rs], rej)
        cols[name] = (np.array([rs[i][0] for i in k], dtype=np.int64),
                      np.array([rs[i][1] for i in k], dtype=float))
    targets = {}
    tn = cols["PSCN"][0]
    if tn.shape[0]:
        ned = np.column_stack([cols["PSCN"][1], _nearest(tn, *cols["PSCE"], _PSC_MATCH_US),
                               _nearest(tn, *cols["PSCD"], _PSC_MATCH_US)])
        tgt = PositionTargets.from_ned(tn, ned, np.full(tn.shape[0], math.nan),
                                       "PSCN.TPN, PSCE.TPE, PSCD.TPD (m, NED)")
        if len(tgt):
            targets["PSCN/PSCE/PSCD"] = tgt
    streams = []
    mode, arm = state.get("mode", []), state.get("arm", [])
    if mode:
        streams.append(([r[0] for r in mode], [r[1] == ARDUCOPTER["GUIDED"] for r in mode]))
    if arm:
        streams.append(([r[0] for r in arm], [r[1] == 1 for r in arm]))
    fstate = None
    if mode:
        src = "MODE.ModeNum GUIDED" + (", ARM.ArmState armed" if arm else " (no ARM records)")
        fstate = state_from_samples(streams, src, _ON_CHANGE_US)
    return targets, fstate


def ulog_targets(topics: dict, rej):
    """PX4 .ulg: ``trajectory_setpoint`` position[0..2] (or x, y, z), yaw (m, rad, NED; NaN =
    not controlled) and the flight state (vehicle_status nav_state OFFBOARD and arming_state
    ARMED; vehicle_land_detected.landed = 0 where the log has it).

    ``topics``: name -> pyulog data dict (instance 0). Returns ``(targets dict, FlightState)``.
    """
    targets = {}
    sp = topics.get("trajectory_setpoint")
    if sp is not None and len(sp["timestamp"]):
        keys = ([f"position[{i}]" for i in range(3)] if "position[0]" in sp else
                ["x", "y", "z"] if "x" in sp else None)
        if keys is not None:
            t = np.asarray(sp["timestamp"], dtype=np.int64)
            ned = np.column_stack([np.asarray(sp[k], dtype=float) for k in keys])
            yaw = np.asarray(sp["yaw"], dtype=float) if "yaw" in sp else np.full(t.shape[0], math.nan)
            bad = ~np.isfinite(ned) & ~np.isnan(ned)  # inf: not "unset", broken
            badrow = bad.any(axis=1) | np.isinf(yaw)
            rej.add("position target", "non-finite field", int(np.count_nonzero(badrow)))
            t, ned, yaw = t[~badrow], ned[~badrow], yaw[~badrow]
            inc = np.concatenate([[True], np.diff(t) > 0]) if t.shape[0] else np.zeros(0, bool)
            rej.add("position target", "duplicate or non-monotonic timestamp",
                    int(np.count_nonzero(~inc)))
            tgt = PositionTargets.from_ned(t[inc], ned[inc], yaw[inc],
                                           f"trajectory_setpoint ({', '.join(keys)}, yaw; NED)")
            if len(tgt):
                targets["trajectory_setpoint"] = tgt
    streams = []
    vs = topics.get("vehicle_status")
    src = None
    if vs is not None and "nav_state" in vs and len(vs["timestamp"]):
        streams.append((vs["timestamp"], np.asarray(vs["nav_state"]) == PX4_NAV_STATE_OFFBOARD))
        src = "vehicle_status nav_state OFFBOARD"
        if "arming_state" in vs:
            streams.append((vs["timestamp"], np.asarray(vs["arming_state"]) == PX4_ARMING_STATE_ARMED))
            src += ", arming_state ARMED"
        ld = topics.get("vehicle_land_detected")
        if ld is not None and "landed" in ld and len(ld["timestamp"]):
            streams.append((ld["timestamp"], np.asarray(ld["landed"]) == 0))
            src += ", vehicle_land_detected.landed = 0"
    fstate = state_from_samples(streams, src, _ON_CHANGE_US) if streams else None
    return targets, fstate


#: PX4 vehicle_status.nav_state NAVIGATION_STATE_OFFBOARD, arming_state ARMING_STATE_ARMED
PX4_NAV_STATE_OFFBOARD = 14
PX4_ARMING_STATE_ARMED = 2


# --------------------------------------------------------------------------- choice
#: on equal fields, the autopilot's own report wins over what was sent to it
_PREFERENCE = ("POSITION_TARGET_LOCAL_NED", "PSCN/PSCE/PSCD", "trajectory_setpoint",
               "SET_POSITION_TARGET_LOCAL_NED")


def pick_target(available: dict, name: str = "auto") -> tuple[str, PositionTargets] | None:
    """The log target to use as the reference: ``name``, or for ``"auto"`` the one that sets the
    most of x, y, z, yaw (ties: the autopilot's own report). None when there is none (``auto``).

    Raises
    ------
    ValueError
        ``name`` is not in the log (the message lists what is).
    """
    if name != "auto":
        if name not in available:
            have = ", ".join(sorted(available)) or "none"
            raise ValueError(f"the log has no position target {name} (position targets in the "
                             f"log: {have})")
        return name, available[name]
    if not available:
        return None
    rank = {n: i for i, n in enumerate(_PREFERENCE)}
    best = min(available, key=lambda n: (-len(available[n].fields_set()), rank.get(n, len(rank)), n))
    return best, available[best]
