"""The fixed-step gain-scheduled controller: ``step(y, r) -> u``.

Data flow of one step (k), all in the model frame (ENU/FLU, SI, rad)::

    y (measurement, optional) --unwrap yaw--> correct x^ = x^- + L (y - C x^-)      (5.4)
    psi = x^_psi --scheduler--> K, L (active sector)                                   (6.1)
    e = x^ - x_ref (shortest-way yaw error)
    P : u = u_ref - K e                                                                (5.2)
    PI: u = u_ref - K1 e - K2 sigma                                   (2.19) with + u_ss
    u_sat = clip(u, limits); sigma += dt (y - r) unless that drives a saturated input further
    x^- <- RK4 of f(x^, u_sat) over dt  (the observer predicts between measurements)

The reference r is either (x, y, z, psi) (the thesis' x_ref = C^T r, u_ref = u_ss of 5.1) or a
full reference (16,) = (x_ref (12,), u_ref (4,)) such as the flatness feedforward of
:mod:`gs_core.reference`.

The step is pure: no I/O, no clock, no randomness; the same sequence of inputs gives
bit-identical outputs. Invalid inputs raise ``ValueError`` before any state is changed.
"""
from __future__ import annotations

import math

import numpy as np

from .angles import wrap_pi as _wrap
from .config import Limits
from .model import C_OUT, IPSI, NU, NX, NY, rk4_step
from .schedule import Scheduler, make_scheduler
from .table import GainTable

__all__ = ["Controller"]

class Controller:
    """Gain-scheduled P / PI controller with state or observer-based output feedback.

    Parameters
    ----------
    table : GainTable
        Precomputed designs (``gs_core.design.build_table`` or ``GainTable.load``). Its
        ``dt``, control mode (P/PI), params and default limits are used.
    feedback : {"output", "state"}
        ``"output"``: y = (x, y, z, psi) (4,) and the nonlinear observer of 5.4;
        ``"state"``: y is the full state (12,).
    scheduler : {"fixed", "switch", "sector", "interp", "exact"} or Scheduler
    limits : Limits, optional
        Input saturation; default: the table's.
    psi_tol : float, optional
        Switching tolerance of the ``switch`` scheduler (default: the table's design psi_tol).
    force : bool
        Accept a schedule whose worst yaw deviation exceeds the table's delta_crit.
    hysteresis : float, optional
        Of the ``sector`` scheduler, rad (default: the table's ``schedule.hysteresis``).

    Raises
    ------
    ValueError
        Unknown feedback/scheduler, or a schedule that can leave the frozen closed loop's
        region of stability (worst |psi - psi*| > delta_crit) without ``force``.
    """

    def __init__(self, table: GainTable, feedback: str = "output", scheduler: str | Scheduler = "sector",
                 limits: Limits | None = None, psi_tol: float | None = None, force: bool = False,
                 hysteresis: float | None = None) -> None:
        if feedback not in ("output", "state"):
            raise ValueError(f"feedback must be 'output' or 'state', got {feedback!r}")
        self.table = table
        self.feedback = feedback
        self.dt = table.dt
        self.params = table.params
        self.pi = table.control == "pi"
        self.limits = table.limits if limits is None else limits
        if isinstance(scheduler, Scheduler):
            self.scheduler = scheduler
        else:
            kw = {"psi_tol": psi_tol} if scheduler == "switch" else \
                {"hysteresis": hysteresis} if scheduler == "sector" else {}
            self.scheduler = make_scheduler(scheduler, table, **kw)
        self.delta_crit = float(table.delta_crit[feedback])
        worst = self.scheduler.worst_deviation
        self.schedule_warning = ""
        if worst > self.delta_crit:
            msg = (f"scheduler {self.scheduler.name!r} allows a yaw deviation of up to "
                   f"{worst:.3f} rad from its design point, beyond delta_crit = {self.delta_crit:.3f} "
                   f"rad ({feedback} feedback): the frozen closed loop is unstable there")
            if math.isinf(worst):
                self.schedule_warning = msg + "; a fixed gain holds only near psi_fixed"
            elif not force:
                raise ValueError(msg + "; choose a smaller psi_tol or force it")
            else:
                self.schedule_warning = msg + " (forced)"
        self._u_ss = np.array([self.params.g, 0.0, 0.0, 0.0])
        self._u_ss_l = self._u_ss.tolist()
        self._lo_l = list(self.limits.lower)
        self._hi_l = list(self.limits.upper)
        self._xi = np.zeros(NX + NY)  # work buffer of the control law
        self.reset()

    # -- state -------------------------------------------------------------------
    def reset(self, x_hat0: np.ndarray | None = None) -> None:
        """Return to the initial state; optionally start the observer at ``x_hat0`` (12,)
        instead of initialising it from the first measurement."""
        if x_hat0 is not None:
            x_hat0 = np.array(self._vector(x_hat0, ((NX,),), "x_hat0"))
        self.scheduler.reset()
        self.x_hat = np.zeros(NX) if x_hat0 is None else x_hat0.copy()
        self.initialised = x_hat0 is not None
        self.sigma = np.zeros(NY)
        self.u = self._u_ss.copy()
        self._saturated = [False] * NU
        self.steps = 0
        self.measurements = 0

    @property
    def sector(self) -> int:
        return self.scheduler.sector

    @property
    def psi_star(self) -> float:
        return self.scheduler.psi_star

    @property
    def switches(self) -> int:
        return self.scheduler.switches

    # -- validation --------------------------------------------------------------
    @staticmethod
    def _vector(v, shapes: tuple, name: str) -> list:
        """``v`` as a list of floats with one of ``shapes``, all finite, else ``ValueError``."""
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be an array of numbers, got {v!r}") from None
        if a.shape not in shapes:
            raise ValueError(f"{name} must have shape {' or '.join(map(str, shapes))}, got {a.shape}")
        out = a.tolist()
        if not all(map(math.isfinite, out)):
            raise ValueError(f"{name} holds non-finite values: {out}")
        return out

    # -- the step ----------------------------------------------------------------
    def step(self, y: np.ndarray | None, r: np.ndarray) -> np.ndarray:
        """Advance the controller by one fixed step dt.

        Parameters
        ----------
        y : ndarray or None
            New measurement in the model frame: (x, y, z, psi) (4,) for output feedback,
            the full state (12,) for state feedback; yaw may be wrapped or unwrapped.
            ``None`` when no new measurement arrived this step (the observer predicts).
        r : ndarray, shape (4,) or (16,)
            Reference (x, y, z, psi) in m and rad (psi unwrapped, any number of turns),
            or a full reference (x_ref (12,), u_ref (4,)).

        Returns
        -------
        ndarray, shape (4,)
            Saturated input u = (u1 m/s^2, u2, u3, u4 rad/s^2), a new array.

        Raises
        ------
        ValueError
            Wrong shape, NaN/inf, or no measurement before the first step; the controller's
            state is left unchanged.
        """
        rl = self._vector(r, ((NY,), (NX + NU,)), "r")
        ny = NY if self.feedback == "output" else NX
        if y is not None:
            yl = self._vector(y, ((ny,),), "y")
        elif not self.initialised:
            raise ValueError("the first step needs a measurement y to initialise the estimate")
        sched = self.scheduler

        # 1. measurement: unwrap yaw; initialise, replace (state feedback) or correct (5.4)
        if y is not None:
            iy = IPSI if ny == NX else 3
            if self.initialised:
                psi_prev = float(self.x_hat[IPSI])
                yl[iy] = psi_prev + _wrap(yl[iy] - psi_prev)
            if ny == NX:
                x_hat = np.array(yl)
            elif not self.initialised:
                x_hat = C_OUT.T @ np.array(yl)
            else:
                xl = self.x_hat.tolist()
                innov = np.array([yl[0] - xl[0], yl[1] - xl[1], yl[2] - xl[2], yl[3] - xl[IPSI]])
                x_hat = self.x_hat + sched.L @ innov  # L of the design active since last step
            y_out = yl if ny == NY else [yl[0], yl[1], yl[2], yl[IPSI]]
        else:
            x_hat = self.x_hat
            xl = x_hat.tolist()
            y_out = [xl[0], xl[1], xl[2], xl[IPSI]]

        # 2. schedule on the (corrected) yaw; a refusal below restores the schedule
        psi = float(x_hat[IPSI])
        snap = sched.snapshot()
        sched.update(psi)
        K = sched.K

        # 3. control law: xi = (x^ - x_ref, sigma), u = u_ref - K xi
        xi = self._xi
        if len(rl) == NY:
            r_out = rl
            u_ref = self._u_ss_l
            np.copyto(xi[:NX], x_hat)
            xi[0] -= rl[0]
            xi[1] -= rl[1]
            xi[2] -= rl[2]
            xi[IPSI] = _wrap(psi - rl[3])  # shortest-way yaw error, any number of turns
        else:
            r_out = [rl[0], rl[1], rl[2], rl[IPSI]]
            u_ref = rl[NX:]
            np.subtract(x_hat, rl[:NX], out=xi[:NX])
            xi[IPSI] = _wrap(psi - rl[IPSI])
        sigma = self.sigma
        if self.pi:
            xi[NX:] = sigma
            Kxi = (K @ xi).tolist()
        else:
            Kxi = (K @ xi[:NX]).tolist()
        lo, hi = self._lo_l, self._hi_l
        u_raw = [a - b for a, b in zip(u_ref, Kxi)]
        u = [min(max(v, l), h) for v, l, h in zip(u_raw, lo, hi)]
        if not all(map(math.isfinite, u)):
            sched.restore(snap)
            raise ValueError("controller produced a non-finite input (diverged estimate?); state unchanged")
        saturated = [v != w for v, w in zip(u, u_raw)]

        # 4. integrator sigma' = y - r (5.2) with anti-windup by conditional integration: the
        #    step is skipped when it would drive a saturated input further into its limit
        if self.pi:
            dt = self.dt
            d_sigma = [dt * (y_out[0] - r_out[0]), dt * (y_out[1] - r_out[1]),
                       dt * (y_out[2] - r_out[2]), dt * _wrap(y_out[3] - r_out[3])]
            integrate = True
            if any(saturated):
                du = (-(K[:, NX:] @ np.array(d_sigma))).tolist()
                integrate = not any(s and (v > h and d > 0.0 or v < l and d < 0.0)
                                    for s, v, l, h, d in zip(saturated, u_raw, lo, hi, du))
            if integrate:
                sigma = sigma + np.array(d_sigma)

        # 5. predict the estimate to the next step (RK4 of the nonlinear model, ZOH of u)
        u_arr = np.array(u)
        x_next = rk4_step(x_hat, u_arr, self.params, self.dt)
        if not all(map(math.isfinite, x_next.tolist())):
            sched.restore(snap)
            raise ValueError("observer prediction is non-finite (diverged); state unchanged")

        # commit
        self.x_hat = x_next
        self.sigma = sigma
        self.u = u_arr
        self._saturated = saturated
        self.initialised = True
        self.steps += 1
        if y is not None:
            self.measurements += 1
        return u_arr.copy()

    @property
    def saturated(self) -> np.ndarray:
        """Which inputs the last step clipped, shape (4,) bool."""
        return np.array(self._saturated)
