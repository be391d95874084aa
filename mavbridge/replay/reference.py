"""The reference ``gsq replay`` makes of the autopilot's own position target
(:mod:`mavbridge.logs.targets`).

Each field is interpolated linearly between the samples that set it (yaw unwrapped), held before
the first and after the last. A field no sample sets comes from elsewhere, and the summary says
so: yaw from the autopilot's attitude target (``LogData.targets``: ATTITUDE_TARGET, ATT.DesYaw,
vehicle_attitude_setpoint) where the log has it, else the measured yaw; a position axis from the
measured position.
"""
from __future__ import annotations

import numpy as np

__all__ = ["target_reference"]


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
