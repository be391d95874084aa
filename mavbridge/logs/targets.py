"""The autopilot's own position target in a log (read from each format), and which one to use.

Where a log holds the position target the vehicle was flying, replay uses it as the reference by
default and compares commands only over the stretches where the vehicle was flying it. Per
format (read by the readers of :mod:`mavbridge.logs`, converted here with :mod:`mavwire.frames`):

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

Where the vehicle flew it: :mod:`mavbridge.logs.flight_state`; the reference replay makes of
it: :mod:`mavbridge.replay.reference`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mavwire import frames
from .samples import validate

__all__ = ["PositionTargets", "PositionTargetRow", "TLOG_TARGETS", "FIELD_NAMES",
           "tlog_position_targets", "dataflash_targets", "ulog_targets", "pick_target"]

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


class PositionTargetRow(NamedTuple):
    """A tlog POSITION_TARGET_LOCAL_NED / SET_POSITION_TARGET_LOCAL_NED as read: record stamp (us),
    source and target system, coordinate_frame, type_mask, (x, y, z, yaw) (m, rad, NED)."""

    t_us: int
    sysid: int
    target_system: int
    frame: int
    type_mask: int
    values: tuple


def tlog_position_targets(rows: dict, vehicle, rej) -> dict[str, PositionTargets]:
    """The tlog's target streams (:data:`TLOG_TARGETS`) that hold any usable sample.

    ``rows[name]`` lists :class:`PositionTargetRow` in file order: POSITION_TARGET_LOCAL_NED from
    the vehicle, SET_POSITION_TARGET_LOCAL_NED to it (from anyone, e.g. the GCS). ``rej`` (a
    :class:`mavbridge.logs.samples.Rejects`) counts what is dropped (stream ``"position target"``).
    """
    out = {}
    for name in TLOG_TARGETS:
        rs = rows.get(name, [])
        if name == "POSITION_TARGET_LOCAL_NED":
            mine = [r for r in rs if r.sysid == vehicle]
            rej.add("position target", f"{name} from another system", len(rs) - len(mine))
        else:
            mine = [r for r in rs if r.target_system in (vehicle, 0)]
            rej.add("position target", f"{name} not for the vehicle", len(rs) - len(mine))
        local = [r for r in mine if r.frame == MAV_FRAME_LOCAL_NED]
        rej.add("position target", f"{name}: coordinate_frame not LOCAL_NED", len(mine) - len(local))
        used = [r for r in local if not all(r.type_mask & bit for bit in _IGNORE_BITS)]
        rej.add("position target", f"{name}: type_mask ignores x, y, z and yaw", len(local) - len(used))
        # the fields the type_mask uses must be finite (an ignored one may hold anything)
        chk = [tuple(0.0 if r.type_mask & bit else v for bit, v in zip(_IGNORE_BITS, r.values))
               for r in used]
        sel = [used[i] for i in validate("position target", [r.t_us for r in used], chk, rej)]
        if not sel:
            continue
        v = np.array([[math.nan if r.type_mask & bit else c for bit, c in zip(_IGNORE_BITS, r.values)]
                      for r in sel], dtype=float).reshape(-1, 4)
        t = [r.t_us for r in sel]
        tgt = PositionTargets.from_ned(t, v[:, :3], v[:, 3], (
            f"{name} {'sent to the vehicle' if name.startswith('SET') else 'from the vehicle'}"
            " (x, y, z, yaw; LOCAL_NED, type_mask honoured)"))
        if len(tgt):
            out[name] = tgt
    return out


# --------------------------------------------------------------------------- .bin, .ulg
#: PSCN, PSCE and PSCD of one position-controller run are stamped separately: matched within
_PSC_MATCH_US = 20_000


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


def dataflash_targets(psc: dict, rej) -> dict[str, PositionTargets]:
    """ArduPilot .bin: the position controller's target (PSCN.TPN, PSCE.TPE, PSCD.TPD: m NED
    relative to the EKF origin; ArduPilot's AC_PosControl logs its cm target times 0.01).

    ``psc[name]``: records with ``t_us`` (TimeUS) and ``values`` ((TPN,), (TPE,), (TPD,)), e.g.
    :class:`mavbridge.logs.dataflash.DfRow`. Returns ``{"PSCN/PSCE/PSCD": PositionTargets}`` or
    ``{}``.
    """
    cols = {}
    for name in ("PSCN", "PSCE", "PSCD"):
        rs = psc.get(name, [])
        k = validate("position target", [r.t_us for r in rs], [r.values for r in rs], rej)
        cols[name] = (np.array([rs[i].t_us for i in k], dtype=np.int64),
                      np.array([rs[i].values[0] for i in k], dtype=float))
    targets = {}
    tn = cols["PSCN"][0]
    if tn.shape[0]:
        ned = np.column_stack([cols["PSCN"][1], _nearest(tn, *cols["PSCE"], _PSC_MATCH_US),
                               _nearest(tn, *cols["PSCD"], _PSC_MATCH_US)])
        tgt = PositionTargets.from_ned(tn, ned, np.full(tn.shape[0], math.nan),
                                       "PSCN.TPN, PSCE.TPE, PSCD.TPD (m, NED)")
        if len(tgt):
            targets["PSCN/PSCE/PSCD"] = tgt
    return targets


def ulog_targets(topics: dict, rej) -> dict[str, PositionTargets]:
    """PX4 .ulg: ``trajectory_setpoint`` position[0..2] (or x, y, z in older logs), yaw (m, rad,
    NED; NaN = not controlled, no reference). ``topics``: name -> pyulog data dict (instance 0).
    Returns ``{"trajectory_setpoint": PositionTargets}`` or ``{}``."""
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
    return targets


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
