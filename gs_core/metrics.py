"""Tracking metrics of a flight or a simulation, from arrays (numpy only, no I/O).

One implementation for ``gsq simulate`` (true state of the simulated plant) and ``gsq fly``
(the vehicle's telemetry). Errors are position minus output reference; yaw errors shortest-way.
"""
from __future__ import annotations

import math

import numpy as np

from .angles import wrap_pi_array

__all__ = ["tracking_metrics", "json_safe"]


def tracking_metrics(pos: np.ndarray, psi: np.ndarray, r: np.ndarray, u: np.ndarray):
    """Position/yaw tracking errors and input peaks and jumps.

    Parameters
    ----------
    pos : ndarray, shape (N, 3) or (R, N, 3)
        Position, m, world ENU.
    psi : ndarray, shape (N,) or (R, N)
        Yaw, rad (any wrapping).
    r : ndarray, shape (N, 4) or (R, N, 4)
        Output reference (x, y, z, psi) at the same instants.
    u : ndarray, shape (M, 4) or (R, M, 4)
        Inputs at consecutive control steps (u_jump_max is over consecutive rows).

    With a leading axis (``pos`` of shape (R, N, 3)), R runs of the same length at once: a list
    of R dicts, each equal to the run's own call (the reductions run along each run's rows as
    they do for one run).

    Returns
    -------
    dict, or a list of R dicts
        rmse_pos_m, rmse_x_m, rmse_y_m, rmse_z_m, rmse_yaw_rad, max_pos_err_m, lag_m (mean
        position error over the second half), final_pos_err_m, final_yaw_err_rad, u_peak (4),
        u_jump_max (4); ``None`` entries for empty input.
    """
    pos, psi, r, u = (np.asarray(a, dtype=float) for a in (pos, psi, r, u))
    one = pos.ndim == 2
    if one:
        pos, psi, r, u = pos[None], psi[None], r[None], u[None]
    R, n = pos.shape[0], pos.shape[1]
    m = u.shape[1]
    u_peak = _max_abs_along_rows(u) if m else None           # (R, 4)
    if n == 0:
        none4 = [None] * 4
        out = [dict(rmse_pos_m=None, rmse_x_m=None, rmse_y_m=None, rmse_z_m=None,
                    rmse_yaw_rad=None, max_pos_err_m=None, lag_m=None, final_pos_err_m=None,
                    final_yaw_err_rad=None,
                    u_peak=none4 if u_peak is None else u_peak[j].tolist(),
                    u_jump_max=none4) for j in range(R)]
        return out[0] if one else out
    e = pos - r[..., :3]                                       # (R, N, 3)
    e_norm = _norm3(e)                                         # (R, N)
    e_psi = wrap_pi_array(psi - r[..., 3])

    def rms(a):  # (R, N) -> (R,), each row as np.mean of that row alone
        return np.sqrt(np.mean(np.square(a), axis=-1))

    jumps = _max_abs_along_rows(u[:, 1:] - u[:, :-1]) if m > 1 else np.zeros((R, 4))
    cols = dict(rmse_pos_m=rms(e_norm), rmse_x_m=rms(e[..., 0]), rmse_y_m=rms(e[..., 1]),
                rmse_z_m=rms(e[..., 2]), rmse_yaw_rad=rms(e_psi),
                max_pos_err_m=np.max(e_norm, axis=-1), lag_m=np.mean(e_norm[:, n // 2:], axis=-1),
                final_pos_err_m=e_norm[:, -1], final_yaw_err_rad=np.abs(e_psi[:, -1]))
    out = [{**{k: float(v[j]) for k, v in cols.items()},
            "u_peak": u_peak[j].tolist() if m else [None] * 4,
            "u_jump_max": jumps[j].tolist()} for j in range(R)]
    return out[0] if one else out


def _norm3(e: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(e, axis=-1)`` of 3-vectors ``e`` (..., 3), shape (...): the same numbers
    (numpy sums the three squares in order, ``(x^2 + y^2) + z^2``), from whole columns instead
    of a reduction along the axis of 3 (several times faster)."""
    x, y, z = e[..., 0], e[..., 1], e[..., 2]
    return np.sqrt((x * x + y * y) + z * z)


def _max_abs_along_rows(a: np.ndarray) -> np.ndarray:
    """``np.max(np.abs(a), axis=1)`` of ``a`` (R, M, k), shape (R, k), one column at a time:
    the same numbers (a maximum does not depend on the order of its terms; NaN propagates
    either way), reduced along the long axis M instead of across rows of k (many times
    faster for k = 4)."""
    return np.stack([np.max(np.abs(a[..., i]), axis=-1) for i in range(a.shape[-1])], axis=-1)


def json_safe(v):
    """Replace NaN/inf by None recursively (JSON has neither); numpy scalars become floats."""
    if type(v) is float:  # the common case first (a metrics dict is mostly floats)
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    if isinstance(v, np.ndarray):
        return json_safe(v.tolist())
    if isinstance(v, (np.floating, float)):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v
