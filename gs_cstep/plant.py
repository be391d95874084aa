"""The model (4.4) integrated in C: the simulated plant's RK4 (``gs_rk4_steps`` of
``c/gs_step.c``, the same RK4 the C step's observer uses).

:func:`integrator` gives :func:`rk4_steps` where the compiled module is available (and not
disabled by ``GSQ_CSTEP_DISABLE``), else None; :class:`sim.plant.Plant` then integrates with
:func:`gs_core.model.rk4_step` in Python. Both give the same bits: the C function follows the
Python expressions operation for operation, with the same libm (tests/gs_cstep/test_plant.py).
"""
from __future__ import annotations

import numpy as np

__all__ = ["rk4_steps", "integrator"]


def rk4_steps(x, u, params, h: float, n: int, w=None) -> np.ndarray:
    """``n`` classical RK4 steps of (4.4) over ``h`` seconds each, u (and w) held.

    Parameters
    ----------
    x : array_like, shape (12,)
        State, model frame (ENU/FLU, ZYX Euler angles), SI units, rad.
    u : array_like, shape (4,)
        Input (thrust/mass m/s^2, pitch, roll, yaw angular accelerations rad/s^2).
    params : gs_core.params.Params
    h : float
        Step, s.
    n : int
        Number of steps, >= 0.
    w : array_like, shape (3,), optional
        Constant external acceleration, world ENU, m/s^2.

    Returns
    -------
    ndarray, shape (12,)
        The state after n steps (a new array; NaN propagates, nothing raises).

    Raises
    ------
    ValueError
        Wrong shapes or a negative n.
    ImportError
        The compiled module is not there.
    """
    from ._cstep import ffi, lib

    xa = np.array(x, dtype=np.float64)
    ua = np.ascontiguousarray(u, dtype=np.float64)
    if xa.shape != (12,) or ua.shape != (4,):
        raise ValueError(f"x must have shape (12,) and u (4,), got {xa.shape} and {ua.shape}")
    if isinstance(n, bool) or int(n) != n or n < 0:
        raise ValueError(f"n must be a whole number >= 0, got {n!r}")
    if w is None:
        wp = ffi.NULL
    else:
        wa = np.ascontiguousarray(w, dtype=np.float64)
        if wa.shape != (3,):
            raise ValueError(f"w must have shape (3,), got {wa.shape}")
        wp = ffi.from_buffer("double[]", wa)
    lib.gs_rk4_steps(params.g, params.drag, ffi.from_buffer("double[]", xa),
                     ffi.from_buffer("double[]", ua), wp, float(h), int(n))
    return xa


def integrator():
    """:func:`rk4_steps` when the compiled C step is available, else None."""
    from . import available

    return None if available() else rk4_steps
