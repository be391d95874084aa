"""The model (4.4) integrated in C: the simulated plant's RK4 (``gs_rk4_steps`` of
``c/gs_step.c``, the same RK4 the C step's observer uses), for one run (:func:`rk4_steps`) or
many independent runs in one call (:func:`rk4_steps_batch`, ``gs_rk4_steps_batch``: the batched
closed loop of :mod:`sim.batch`, its plant and its observer's prediction).

:func:`integrator` gives :func:`rk4_steps` where the compiled module is available (and not
disabled by ``GSQ_CSTEP_DISABLE``), else None; :class:`sim.plant.Plant` then integrates with
:func:`gs_core.model.rk4_step` in Python. :func:`batch_integrator` is the same choice for
:func:`rk4_steps_batch`. All give the same bits: the C function follows the Python expressions
operation for operation, with the same libm, and the batch calls it run by run
(tests/gs_cstep/test_plant.py).
"""
from __future__ import annotations

import numpy as np

__all__ = ["rk4_steps", "rk4_steps_batch", "integrator", "batch_integrator"]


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


def _per_run(name: str, v, shape: tuple) -> np.ndarray:
    """``v`` broadcast to ``shape`` as a C-contiguous float64 array (one value per run or
    one shared by all)."""
    a = np.asarray(v, dtype=np.float64)
    if a.shape == shape and a.flags.c_contiguous:
        return a
    try:
        return np.ascontiguousarray(np.broadcast_to(a, shape))
    except ValueError:
        raise ValueError(f"{name} must broadcast to shape {shape}, got shape {a.shape}") from None


def rk4_steps_batch(x, u, g, drag, h: float, n: int, w=None) -> np.ndarray:
    """:func:`rk4_steps` for each of many independent runs, in one C call.

    Run ``r`` gets exactly the bits of ``rk4_steps(x[r], u[r], Params(g=g[r], drag=drag[r]),
    h, n, w[r])``: ``n`` classical RK4 steps of (4.4) over ``h`` seconds each, its input (and
    wind) held.

    Parameters
    ----------
    x : array_like, shape (N, 12)
        The runs' states, model frame (ENU/FLU, ZYX Euler angles), SI units, rad.
    u : array_like, shape (N, 4)
        Inputs (thrust/mass m/s^2, pitch, roll, yaw angular accelerations rad/s^2).
    g : float or array_like, broadcastable to shape (N,)
        Gravity, m/s^2: one for all runs or one per run.
    drag : array_like, broadcastable to shape (N, 6)
        ``Params.drag`` (linear drag per mass, 1/s, translational then angular): one row
        shared by all runs, shape (6,) or (1, 6), or one per run.
    h : float
        Step, s.
    n : int
        Number of steps, >= 0.
    w : array_like, shape (N, 3), optional
        Constant external acceleration per run, world ENU, m/s^2 (None: none for any run).

    Returns
    -------
    ndarray, shape (N, 12)
        The states after n steps (a new array; NaN propagates run by run, nothing raises).

    Raises
    ------
    ValueError
        Wrong shapes or a negative n.
    ImportError
        The compiled module is not there.
    """
    from ._cstep import ffi, lib

    xa = np.array(x, dtype=np.float64, order="C")
    if xa.ndim != 2 or xa.shape[1] != 12:
        raise ValueError(f"x must have shape (N, 12), got {xa.shape}")
    n_runs = xa.shape[0]
    ua = np.ascontiguousarray(u, dtype=np.float64)
    if ua.shape != (n_runs, 4):
        raise ValueError(f"u must have shape ({n_runs}, 4), got {ua.shape}")
    if isinstance(n, bool) or int(n) != n or n < 0:
        raise ValueError(f"n must be a whole number >= 0, got {n!r}")
    ga = _per_run("g", g, (n_runs,))
    da = _per_run("drag", drag, (n_runs, 6))
    if w is None:
        wp = ffi.NULL
    else:
        wa = np.ascontiguousarray(w, dtype=np.float64)
        if wa.shape != (n_runs, 3):
            raise ValueError(f"w must have shape ({n_runs}, 3), got {wa.shape}")
        wp = ffi.from_buffer("double[]", wa)
    if n_runs:
        lib.gs_rk4_steps_batch(n_runs, ffi.from_buffer("double[]", ga),
                               ffi.from_buffer("double[]", da), ffi.from_buffer("double[]", xa),
                               ffi.from_buffer("double[]", ua), wp, float(h), int(n))
    return xa


def batch_integrator():
    """:func:`rk4_steps_batch` when the compiled C step is available, else None."""
    from . import available

    return None if available() else rk4_steps_batch
