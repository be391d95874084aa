"""Tracking metrics of a flight or a simulation, from arrays (numpy only, no I/O).

One implementation for ``gsq simulate`` (true state of the simulated plant) and ``gsq fly``
(the vehicle's telemetry). Errors are position minus output reference; yaw errors shortest-way.
"""
from __future__ import annotations

import math

import numpy as np

from .angles import wrap_pi_array

__all__ = ["tracking_metrics", "json_safe"]


def tracking_metrics(pos: np.ndarray, psi: np.ndarray, r: np.ndarray, u: np.ndarray) -> dict:
    """Position/yaw tracking errors and input peaks and jumps.

    Parameters
    ----------
    pos : ndarray, shape (N, 3)
        Position, m, world ENU.
    psi : ndarray, shape (N,)
        Yaw, rad (any wrapping).
    r : ndarray, shape (N, 4)
        Output reference (x, y, z, psi) at the same instants.
    u : ndarray, shape (M, 4)
        Inputs at consecutive control steps (u_jump_max is over consecutive rows).

    Returns
    -------
    dict
        rmse_pos_m, rmse_x_m, rmse_y_m, rmse_z_m, rmse_yaw_rad, max_pos_err_m, lag_m (mean
        position error over the second half), final_pos_err_m, final_yaw_err_rad, u_peak (4),
        u_jump_max (4); ``None`` entries for empty input.
    """
    pos, psi, r, u = (np.asarray(a, dtype=float) for a in (pos, psi, r, u))
    n = pos.shape[0]
    if n == 0:
        none4 = [None] * 4
        return dict(rmse_pos_m=None, rmse_x_m=None, rmse_y_m=None, rmse_z_m=None,
                    rmse_yaw_rad=None, max_pos_err_m=None, lag_m=None, final_pos_err_m=None,
                    final_yaw_err_rad=None,
                    u_peak=none4 if u.shape[0] == 0 else np.max(np.abs(u), axis=0).tolist(),
                    u_jump_max=none4)
    e = pos - r[:, :3]
    e_norm = np.linalg.norm(e, axis=1)
    e_psi = wrap_pi_array(psi - r[:, 3])

    def rms(a):
        return float(np.sqrt(np.mean(np.square(a))))

    jumps = np.max(np.abs(np.diff(u, axis=0)), axis=0) if u.shape[0] > 1 else np.zeros(4)
    return dict(
        rmse_pos_m=rms(e_norm), rmse_x_m=rms(e[:, 0]), rmse_y_m=rms(e[:, 1]), rmse_z_m=rms(e[:, 2]),
        rmse_yaw_rad=rms(e_psi), max_pos_err_m=float(np.max(e_norm)),
        lag_m=float(np.mean(e_norm[n // 2:])), final_pos_err_m=float(e_norm[-1]),
        final_yaw_err_rad=float(abs(e_psi[-1])),
        u_peak=np.max(np.abs(u), axis=0).tolist() if u.shape[0] else [None] * 4,
        u_jump_max=jumps.tolist(),
    )


def json_safe(v):
    """Replace NaN/inf by None recursively (JSON has neither); numpy scalars become floats."""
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
