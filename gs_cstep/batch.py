"""Many runs of one C step configuration stepped in one call: :class:`StepBatch`, the
controller side of the batched closed loop with the C step backend (:mod:`sim.batch`).

Each run has its own controller state (a ``gs_ctl_t``), all share the gain table struct of one
:class:`gs_cstep.controller.CController`; :meth:`StepBatch.step` calls ``gs_step_batch`` of
``c/gs_step.c``, which calls ``gs_step`` run by run: every run gets exactly the bits that
``CController.step`` (the same ``gs_step``) gives it alone with the same measurements and
references (tests/gs_cstep/test_batch.py).
"""
from __future__ import annotations

import numpy as np

from gs_core.model import NU, NX

__all__ = ["StepBatch"]


class StepBatch:
    """``n`` controllers of ``controller``'s configuration (table, feedback, scheduler, limits),
    stepped together by the C step.

    Parameters
    ----------
    controller : gs_cstep.CController
        The configuration; its table struct is shared (it must outlive the batch; the batch
        keeps a reference). Its own state is not touched.
    n : int
        Number of runs, >= 1.
    x_hat0 : array_like, shape (n, 12), optional
        Initial estimates (``CController.reset(x_hat0[k])``; model frame, SI units, rad);
        default: every run initialises its estimate from its first measurement
        (``CController.reset()``).

    Attributes
    ----------
    ny : int
        Measurement length of a run: 4 output feedback ((x, y, z) m, psi rad), 12 state feedback.
    sector, psi_star, saturated, x_hat : ndarray
        After :meth:`step`, for every run (also the inactive ones): the active sector (n,) int,
        its linearisation yaw (n,) rad (NaN before the first selection), which inputs the last
        step clipped (n, 4) bool, and the estimate for the next step (n, 12). Buffers that
        the next :meth:`step` overwrites (copy what you keep).

    Raises
    ------
    ValueError
        ``controller`` not a CController, ``n`` < 1, ``x_hat0`` of the wrong shape or not
        finite.
    """

    def __init__(self, controller, n: int, x_hat0=None) -> None:
        from .controller import CController

        if not isinstance(controller, CController):
            raise ValueError(f"StepBatch needs a gs_cstep.CController, got "
                             f"{type(controller).__name__}")
        if isinstance(n, bool) or int(n) != n or n < 1:
            raise ValueError(f"n must be a whole number >= 1, got {n!r}")
        n = int(n)
        ffi, lib = controller._ffi, controller._lib
        self._ctl, self._ffi, self._lib, self.n, self.ny = controller, ffi, lib, n, controller._ny_c
        self._c = ffi.new("gs_ctl_t[]", n)
        if x_hat0 is None:
            for k in range(n):
                lib.gs_reset(self._c + k, controller._table_c)
        else:
            x0 = np.ascontiguousarray(x_hat0, dtype=np.float64)
            if x0.shape != (n, NX) or not np.all(np.isfinite(x0)):
                raise ValueError(f"x_hat0 must be ({n}, {NX}) finite numbers, got shape "
                                 f"{x0.shape}")
            for k in range(n):
                lib.gs_reset_at(self._c + k, controller._table_c,
                                ffi.from_buffer("double[]", x0[k]))
        # the call's buffers, made once (their cffi pointers too)
        self._y = np.zeros((n, self.ny))
        self._r = np.zeros(16)
        self._active = np.zeros(n, dtype=np.uint8)
        self._u = np.zeros((n, NU))
        self._rc = np.zeros(n, dtype=np.intc)
        self.sector = np.zeros(n, dtype=np.intc)
        self.psi_star = np.zeros(n)
        self._sat = np.zeros((n, NU), dtype=np.uint8)
        self.saturated = self._sat.view(bool)
        self.x_hat = np.zeros((n, NX))
        buf = ffi.from_buffer
        self._args = (buf("double[]", self._y), buf("double[]", self._r),
                      buf("unsigned char[]", self._active), buf("double[]", self._u),
                      buf("int[]", self._rc), buf("int[]", self.sector),
                      buf("double[]", self.psi_star), buf("unsigned char[]", self._sat),
                      buf("double[]", self.x_hat))

    def step(self, y, r, active) -> tuple[np.ndarray, np.ndarray]:
        """One control step of every active run: ``CController.step(y[k], r)`` for run k.

        Parameters
        ----------
        y : array_like, shape (n, ny)
            Each run's measurement (model frame, SI units, rad).
        r : array_like, shape (4,) or (16,)
            The reference all runs share ((x, y, z, psi), or x_ref (12,) and u_ref (4,)).
        active : array_like of bool, shape (n,)
            The runs to step; the others are left as they are.

        Returns
        -------
        u : ndarray, shape (n, 4)
            The saturated inputs of the runs stepped (a buffer the next step overwrites; the
            inactive and refused runs keep their previous values).
        rc : ndarray of int, shape (n,)
            ``gs_step``'s return code per run: 0, or the refusal (:meth:`message`); 0 for an
            inactive run. A refused run's state is unchanged, as ``CController.step`` leaves it.
        """
        ra = np.asarray(r, dtype=np.float64)
        if ra.shape not in ((4,), (16,)):
            raise ValueError(f"r must have shape (4,) or (16,), got {ra.shape}")
        ya = np.asarray(y, dtype=np.float64)
        if ya.shape != (self.n, self.ny):
            raise ValueError(f"y must have shape ({self.n}, {self.ny}), got {ya.shape}")
        act = np.asarray(active)
        if act.shape != (self.n,):
            raise ValueError(f"active must have shape ({self.n},), got {act.shape}")
        self._y[...] = ya
        self._r[:ra.shape[0]] = ra
        self._active[...] = act
        py, pr, pa, pu, prc, psec, ppsi, psat, px = self._args
        self._lib.gs_step_batch(self.n, self._c, pa, py, self.ny, pr, ra.shape[0], pu, prc,
                                psec, ppsi, psat, px)
        return self._u, self._rc

    def message(self, rc: int, y, r) -> str:
        """The message of the ``ValueError`` that ``CController.step(y, r)`` raises for the
        return code ``rc`` (one implementation: the controller's own)."""
        try:
            self._ctl._raise(int(rc), y, r)
        except ValueError as e:
            return str(e)
        return ""  # pragma: no cover - _raise raises for every code

    def switches(self) -> np.ndarray:
        """The gain switches of every run so far, (n,) int."""
        return np.array([int(self._c[k].switches) for k in range(self.n)])
