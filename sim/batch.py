"""Batched offline closed loop: many runs of one family stepped together as arrays, each run
bit-identical to :func:`sim.closed_loop.simulate` with the same inputs.

A family shares the controller's table, scheduler, feedback and control mode, the trajectory,
the duration, the plant rate, the start and whether an initial estimate is given; each run has
its own :class:`sim.plant.Plant` (parameters, so model error; input gain; wind; noise and its
seed) and initial estimate error.

One closed loop (the divergence checks, the measurement and its noise, the records, the plant)
with two controller cores, chosen by the family's controller (:func:`core_of`):
:class:`_NumpyCore`, the numpy core's step vectorised over the runs (below), for a
:class:`gs_core.controller.Controller`; :class:`_CCore`, the C step run by run
(:class:`gs_cstep.batch.StepBatch`, one ``gs_step`` per run and step), for a
:class:`gs_cstep.CController`: each run then equals ``simulate`` with a CController
(``gsq simulate --step-backend c``), as it calls the same C function with the same inputs.

How the numpy core stays bit-identical (docs/sweep.md): every quantity is computed with the same IEEE
operations in the same order as the scalar path, elementwise over the runs:

- the dynamics (4.4) and RK4 of :func:`gs_core.model.rk4_lists` / ``_f`` term by term
  (``u1 * (cps * sth * cph + sps * sph) - d1 * vx`` ...), for the plant (its steps of a
  control period) and the observer's prediction: where the C module is built, in one call of
  gs_cstep's ``rk4_steps_batch`` for all runs (``gs_rk4_steps`` of ``c/gs_step.c`` run by
  run, the RK4 :class:`sim.plant.Plant` and the C step use; compiled without FMA contraction
  or fast-math), else vectorised in numpy (:func:`integrator`), ``np.cos``/``np.sin`` for
  ``math.cos``/``math.sin``; the same libm either way (the test ``tests/sim/test_batch.py``
  runs both and checks it on the machine it runs on);
- the gains' products ``K @ xi``, ``L @ innov``, ``K[:, 12:] @ d_sigma`` as a stacked
  ``np.matmul`` over the runs, which calls the same BLAS kernel per run as the scalar
  2-D @ 1-D product;
- Python's ``min``/``max``/``%``/``//``/``round`` as ``np.where`` comparisons,
  ``np.remainder``, ``np.floor_divide``, ``np.rint`` (the same rules);
- the noise of each run from its own generator, drawn in blocks of steps (the same stream as one
  draw per step);
- the divergence checks through :func:`sim.closed_loop._check` itself, for every run a cheap
  vectorised test flags as close to a bound.

What is not batched (:func:`batchable` says why; ``gsq sweep`` runs those one at a time): the
inner-loop plant of a vehicle profile (and profile-model tables), a plant with actuator limits
or without yaw wrapping, a plant that is not exactly :class:`sim.plant.Plant`. A run whose yaw
estimate becomes non-finite before the schedule (where the scalar scheduler raises) is marked
``redo`` in :attr:`SimResult.extra` and must be rerun one at a time.
"""
from __future__ import annotations

import math
import time

import numpy as np

from gs_core.controller import _ATT_TAU  # the tilt limit's time constant, s
from gs_core.model import C_OUT, IPHI, IPHID, IPSI, ITHETA, ITHETAD, IX, IY, IZ, NU, NX, NY

from .closed_loop import (MAX_POS_ERR, MAX_TILT, SimResult, _check, _scheduler_tol, initial_state,
                          run_length_and_start)
from .plant import Plant

__all__ = ["simulate_batch", "batchable", "BATCH_SCHEDULERS"]

TWO_PI = 2.0 * math.pi
#: schedulers the batch mirrors
BATCH_SCHEDULERS = ("fixed", "switch", "sector", "interp", "exact")
#: most steps of noise drawn per generator call, and most numbers of a batch's noise block
#: (2**22: 32 MB)
_NOISE_BLOCK = 1024
_NOISE_NUMBERS = 2 ** 22


def batchable(controller, plant) -> str:
    """'' when a run of ``controller`` against ``plant`` can be batched, else why not."""
    if type(plant) is not Plant:
        return f"plant {type(plant).__name__} (an inner loop) is not batched"
    if plant.limits is not None:
        return "a plant with actuator limits is not batched"
    if not plant.wrap_yaw:
        return "a plant without yaw wrapping is not batched"
    if getattr(controller, "profile_model", False):
        return "a profile-model controller is not batched"
    if controller.scheduler.name not in BATCH_SCHEDULERS:
        return f"scheduler {controller.scheduler.name!r} is not batched"
    if getattr(controller, "preview", False):
        return "preview is not batched"
    return ""


def _wrap(a):
    """:func:`gs_core.angles.wrap_pi` elementwise (math.fmod, then the same branch), a new
    array (the operations in place on one temporary)."""
    r = a + math.pi
    np.fmod(r, TWO_PI, out=r)
    np.add(r, TWO_PI, out=r, where=r <= 0.0)
    r -= math.pi
    return r


def _finite_cols(a):
    """Which columns of ``a`` (rows, N) are finite, ``np.all(np.isfinite(a), axis=0)``; None
    when every one is (the common case, from one sum: a NaN or an infinity makes the sum
    non-finite; a sum of finite numbers that overflows takes the exact test)."""
    if math.isfinite(a.sum()):
        return None
    return np.all(np.isfinite(a), axis=0)


def _where_max(v, lo):
    """Python's ``max(v, lo)``: lo if lo > v else v."""
    return np.where(lo > v, lo, v)


def _where_min(v, hi):
    """Python's ``min(v, hi)``: hi if hi < v else v."""
    return np.where(hi < v, hi, v)


def _f(x, u, d, g, w):
    """(4.4) of ``gs_core.model._f`` over runs: x (12, N), u (4, N), d (6, N) or (6, 1),
    w None or (3, N). The same operations in the same order, row-blocks at once where the
    scalar path does the same operation on each element (drag, wind, the angular rows)."""
    c = np.cos(x[3:6])
    s = np.sin(x[3:6])
    cth, cph, cps = c[0], c[1], c[2]
    sth, sph, sps = s[0], s[1], s[2]
    u1 = u[0]
    out = np.empty_like(x)
    out[0:6] = x[6:12]
    ax, ay, az = out[6], out[7], out[8]
    # ax = u1 * (cps * sth * cph + sps * sph) - d1 * vx
    np.multiply(cps, sth, out=ax)
    ax *= cph
    ax += sps * sph
    ax *= u1
    # ay = u1 * (sps * sth * cph - cps * sph) - d2 * vy
    np.multiply(sps, sth, out=ay)
    ay *= cph
    ay -= cps * sph
    ay *= u1
    # az = u1 * (cth * cph) - g - d3 * vz
    np.multiply(cth, cph, out=az)
    az *= u1
    az -= g
    out[6:9] -= d[0:3] * x[6:9]
    if w is not None:
        out[6:9] += w
    np.subtract(u[1:4], d[3:6] * x[9:12], out=out[9:12])
    return out


def _rk4(x, u, h, d, g, w):
    """:func:`gs_core.model.rk4_lists` of :func:`_f` over runs."""
    hh = 0.5 * h
    k1 = _f(x, u, d, g, w)
    k2 = _f(x + hh * k1, u, d, g, w)
    k3 = _f(x + hh * k2, u, d, g, w)
    k4 = _f(x + h * k3, u, d, g, w)
    h6 = h / 6.0
    return x + h6 * (k1 + 2.0 * (k2 + k3) + k4)


def _rk4_steps_numpy(x, u, h, n, d, g, w):
    """``n`` steps of :func:`_rk4` over runs: x (12, N), u (4, N), d (6, N) or (6, 1), g a
    number or (N,), w None or (3, N); a new (12, N) array."""
    for _ in range(n):
        x = _rk4(x, u, h, d, g, w)
    return x if n else x.copy()


def _bind_numpy(d, g, w, n_runs: int):
    """:func:`_rk4_steps_numpy` with the runs' drag ``d`` (6, N) or (6, 1), gravity ``g`` (a
    number or (N,)) and wind ``w`` (None or (3, N)) bound: ``steps(x, u, h, k)``, ``k`` steps
    of ``h`` s from x (12, N) with u (4, N) held; a new (12, N) array (``n_runs``, N, is
    not needed here: numpy broadcasts d, g and w)."""
    return lambda x, u, h, k: _rk4_steps_numpy(x, u, h, k, d, g, w)


def _binder_c(c_batch):
    """:func:`_bind_numpy`'s signature over gs_cstep's ``rk4_steps_batch`` (run-major arrays:
    d, g and w copied once here, broadcast to one row per run, the same values; x and u
    transposed at every call, copies of 16 N numbers, small beside the RK4)."""
    def bind(d, g, w, n_runs: int):
        def run_major(a):
            if a is None:
                return None
            t = np.asarray(a, dtype=np.float64).T
            return np.ascontiguousarray(np.broadcast_to(t, (n_runs,) + t.shape[1:]))

        g_r, d_r, w_r = run_major(g), run_major(d), run_major(w)

        def steps(x, u, h, k):
            return c_batch(x.T, u.T, g_r, d_r, h, k, w_r).T
        return steps
    return bind


def integrator():
    """The RK4 of the batch, ``bind(d, g, w, n_runs) -> steps(x, u, h, k)`` as
    :func:`_bind_numpy`: over gs_cstep's compiled ``rk4_steps_batch`` where the C module is
    available (not disabled by ``GSQ_CSTEP_DISABLE``), else :func:`_bind_numpy` itself. The
    same bits either way: both follow :func:`gs_core.model.rk4_lists` of ``gs_core.model._f``
    operation for operation (tests/sim/test_batch.py runs the batch both ways)."""
    try:
        from gs_cstep.plant import batch_integrator
    except ImportError:  # pragma: no cover - gs_cstep is part of the project
        return _bind_numpy
    c_batch = batch_integrator()
    return _bind_numpy if c_batch is None else _binder_c(c_batch)


class _Schedule:
    """The controller's scheduler over runs (gs_core.schedule, rule by rule)."""

    def __init__(self, sched, n: int) -> None:
        self.s = sched
        self.name = sched.name
        t = sched.table
        self.t = t
        self.sector = np.full(n, -1)
        self.psi_star = np.full(n, np.nan)
        self.switches = np.zeros(n, dtype=int)
        self.K = np.broadcast_to(t.K_fixed, (n,) + t.K_fixed.shape).copy()
        self.L = np.broadcast_to(t.L_fixed, (n,) + t.L_fixed.shape).copy()

    def update(self, psi):
        """The new (sector, psi_star, switches, K, L) for yaw ``psi`` (N,), not committed."""
        s, t = self.s, self.t
        sector, psi_star, switches, K, L = self.sector, self.psi_star, self.switches, self.K, self.L
        if self.name == "fixed":
            n = psi.shape[0]
            return (np.zeros(n, dtype=int), np.full(n, float(t.meta.get("psi_fixed", 0.0))),
                    switches, K, L)
        if self.name in ("sector", "switch"):
            keep_band = s._keep if self.name == "sector" else s.psi_tol
            keep = (sector >= 0) & (np.abs(psi - psi_star) <= keep_band)
            if keep.all():  # no run leaves its sector: nothing changes, no switch
                return sector, psi_star, switches, K, L
            k = np.minimum(np.floor_divide(np.remainder(psi, TWO_PI), t.sector_width).astype(int),
                           t.n_sectors - 1)
            k = np.where(keep, sector, k)
            if self.name == "sector":
                sw = switches + ((sector >= 0) & (k != sector) & ~keep)
            else:
                sw = switches + ((sector >= 0) & ~keep)
            c = t.psi_star[k]
            ps = np.where(keep, psi_star, c + TWO_PI * np.rint((psi - c) / TWO_PI))
            return k, ps, sw, t.K[k], t.L[k]
        if self.name == "interp":
            n_sec = t.n_sectors
            x = np.remainder(psi, TWO_PI) / t.sector_width - 0.5
            i0 = np.floor(x)
            a = x - i0
            i0 = i0.astype(int)
            i, j = i0 % n_sec, (i0 + 1) % n_sec
            a3 = a[:, None, None]
            Kn = t.K[i] * (1.0 - a3)
            Kn += a3 * t.K[j]
            Ln = t.L[i] * (1.0 - a3)
            Ln += a3 * t.L[j]
            return np.where(a < 0.5, i, j), psi.copy(), switches, Kn, Ln
        # exact
        d = psi - s._psi_f
        c = np.cos(d)[:, None, None]
        sn = np.sin(d)[:, None, None]
        Kn = s._Ka * c
        Kn += s._Kc
        Kn += sn * s._Kb
        L0, L1, L2, L3, L4 = s._Lcoef
        Ln = L1 * c
        Ln += L0
        Ln += sn * L2
        Ln += np.cos(2 * d)[:, None, None] * L3
        Ln += np.sin(2 * d)[:, None, None] * L4
        k = np.minimum(np.floor_divide(np.remainder(psi, 2.0 * math.pi), t.sector_width)
                       .astype(int), t.n_sectors - 1)
        return k, psi.copy(), switches, Kn, Ln

    def commit(self, ok, new, every: bool = False) -> None:
        """Take ``new`` for the runs ``ok`` (``every``: all of them)."""
        sector, psi_star, switches, K, L = new
        if every:
            self.sector, self.psi_star, self.switches, self.K, self.L = new
            return
        self.sector = np.where(ok, sector, self.sector)
        self.psi_star = np.where(ok, psi_star, self.psi_star)
        self.switches = np.where(ok, switches, self.switches)
        self.K = np.where(ok[:, None, None], K, self.K)
        self.L = np.where(ok[:, None, None], L, self.L)


class _NumpyCore:
    """The numpy core's ``Controller.step`` over runs (:class:`gs_core.controller.Controller`,
    operation for operation: module docstring): the estimates, integrators, commanded
    attitudes and schedules of all runs as arrays.

    :meth:`step` computes a step for every run, :meth:`commit` keeps it for the runs still
    alive (the scalar path commits only a step that succeeds); after it :attr:`sector`,
    :attr:`psi_star` (N,) and :attr:`x_hat` (12, N) are the committed ones."""

    def __init__(self, controller, n: int, x_hat0, bind) -> None:
        self.output_fb = controller.feedback == "output"
        self.table = controller.table
        self.pi = controller.pi
        self.nk = NX + NY if self.pi else NX
        limits = controller.limits
        self.lo = np.array(limits.lower, dtype=float)[:, None]   # (4, 1)
        self.hi = np.array(limits.upper, dtype=float)[:, None]
        self.tilt = float(limits.max_tilt)
        self.brake = np.array([0.5 * a for a in limits.u_ang_max[:2]])[:, None]  # (2, 1)
        self.params = controller.params
        self.g = controller.params.g
        self.d_nom = np.array(controller.params.drag)[:, None]
        self.dt = float(controller.dt)
        self.k_att = self.dt / _ATT_TAU
        # the observer's prediction: the nominal model's RK4 over the runs
        self.rk4 = bind(self.d_nom, self.g, None, n)
        self.iy = 3 if self.output_fb else IPSI
        given = x_hat0 is not None
        self.x_hat = x_hat0.T.copy() if given else np.zeros((NX, n))  # x_hat for the next step
        self.initialised = given
        self.sigma = np.zeros((NY, n))
        self.att = self.x_hat[[ITHETA, ITHETAD, IPHI, IPHID]].copy() if given else None
        self.sched = _Schedule(controller.scheduler, n)
        self._no_ref = np.zeros(n, dtype=bool)  # no run refused (never written)

    sector = property(lambda self: self.sched.sector)
    psi_star = property(lambda self: self.sched.psi_star)

    def switches(self) -> np.ndarray:
        return self.sched.switches

    def step(self, y, r, alive, reason, redo):
        """One step of every run: y (ny, N) measured, r (4,) or (16,) the shared reference;
        returns (u (4, N), saturated (4, N), refused (N,) bool), the refusals' reasons written
        into ``reason``; a run whose yaw estimate is not finite is marked in ``redo`` and
        taken out of ``alive`` (the scalar scheduler raises there)."""
        N = y.shape[1]
        output_fb, xh, sched, dt = self.output_fb, self.x_hat, self.sched, self.dt
        g, d_nom, k_att, iy = self.g, self.d_nom, self.k_att, self.iy
        rl = r
        # 1. the measurement: unwrap yaw; initialise, replace or correct
        yl = y.copy()
        if self.initialised:
            psi_prev = xh[IPSI]
            yl[iy] = psi_prev + _wrap(yl[iy] - psi_prev)
        if not output_fb:
            x_hat = yl.copy()
        elif not self.initialised:
            x_hat = np.zeros((NX, N))
            x_hat[[IX, IY, IZ, IPSI]] = yl
        else:
            innov = np.empty((N, NY))
            innov[:, 0] = yl[0] - xh[0]
            innov[:, 1] = yl[1] - xh[1]
            innov[:, 2] = yl[2] - xh[2]
            innov[:, 3] = yl[3] - xh[IPSI]
            x_hat = xh + np.matmul(sched.L, innov[:, :, None])[:, :, 0].T
        att = self.att
        if att is None or not output_fb:
            att_k = x_hat[[ITHETA, ITHETAD, IPHI, IPHID]].copy()
        else:
            att_k = att
        # 2. schedule
        psi = x_hat[IPSI].copy()
        bad_psi = ~np.isfinite(psi) & alive
        if bad_psi.any():  # the scalar scheduler raises here: rerun those one at a time
            redo |= bad_psi
            alive &= ~bad_psi
            for rr in np.flatnonzero(bad_psi):
                reason[rr] = "batch: non-finite yaw estimate (rerun one at a time)"
            psi = np.where(np.isfinite(psi), psi, 0.0)
        new = sched.update(psi)
        K = new[3]
        # 4. control law
        xi = np.empty((N, self.nk))
        if rl.shape[0] == NY:
            u_ref = (g, 0.0, 0.0, 0.0)
            xi[:, :NX] = x_hat.T
            xi[:, 0] -= rl[0]
            xi[:, 1] -= rl[1]
            xi[:, 2] -= rl[2]
            xi[:, IPSI] = _wrap(x_hat[IPSI] - rl[3])
        else:
            x_ref = rl[:NX]
            u_ref = tuple(rl[NX:].tolist())
            xi[:, :NX] = (x_hat - x_ref[:, None]).T
            xi[:, IPSI] = _wrap(x_hat[IPSI] - x_ref[IPSI])
        if self.pi:
            xi[:, NX:] = self.sigma.T
            Kxi = np.matmul(K, xi[:, :, None])[:, :, 0].T
        else:
            Kxi = np.matmul(K, xi[:, :NX, None])[:, :, 0].T
        # u_ref[i] - Kxi[i], row by row, into a C-ordered (4, N) (Kxi is a transposed view):
        # the saturation's row-wise operations then run along the runs
        u_raw = np.subtract(np.array(u_ref)[:, None], Kxi, out=np.empty((NU, N)))
        u = _saturate(u_raw, att_k, self.lo, self.hi, self.tilt, self.brake, dt)
        fin_u = _finite_cols(u)
        saturated = u != u_raw
        # 5. integrator with anti-windup
        sigma = self.sigma
        if self.pi:
            # dt * (y_out[i] - r_i), the yaw row wrapped (a C-ordered (4, N), as np.matmul
            # got it before: the operands' layout picks its kernel)
            d_sigma = np.empty((NY, N))
            np.subtract(yl if output_fb else yl[[IX, IY, IZ, IPSI]],
                        rl[[0, 1, 2, IPSI if rl.shape[0] != NY else 3]][:, None], out=d_sigma)
            d_sigma[3] = _wrap(d_sigma[3])
            d_sigma *= dt
            # as the scalar path: du only when an input saturates (only a saturated input's
            # du matters), so with none saturated in any run every run integrates
            push = None
            if saturated.any():
                du = -np.matmul(K[:, :, NX:], d_sigma.T[:, :, None])[:, :, 0].T
                push = saturated & ((u_raw - u) * du > 0.0)
            if push is not None and push.any():
                # (a reduction over all of push is cheap, one along its rows not)
                sigma_new = np.where(~np.any(push, axis=0), sigma + d_sigma, sigma)
            else:
                sigma_new = sigma + d_sigma
        else:
            sigma_new = sigma
        # 6. the observer's prediction and the commanded attitude
        x_next = self.rk4(x_hat, u, dt, 1)
        # theta and phi (rows 0, 2 of att) at once: a = u - d * rate, then angle and rate
        a = u[1:3] - d_nom[3:5] * att_k[1::2]
        att_n = np.empty((4, N))
        att_n[0::2] = att_k[0::2] + dt * (att_k[1::2] + (0.5 * dt) * a)
        att_n[1::2] = att_k[1::2] + dt * a
        att_n += k_att * (x_next[[ITHETA, ITHETAD, IPHI, IPHID]] - att_n)
        fin_x = _finite_cols(x_next)
        if fin_u is None and fin_x is None:
            self._new = (new, x_next, sigma_new, att_n, att_k)
            return u, saturated, self._no_ref
        bad_u = np.zeros(N, dtype=bool) if fin_u is None else ~fin_u
        ref = alive & (bad_u | (False if fin_x is None else ~fin_x))
        for rr in np.flatnonzero(ref):
            why = ("controller produced a non-finite input (diverged estimate?); state "
                   "unchanged") if bad_u[rr] else \
                "observer prediction is non-finite (diverged); state unchanged"
            reason[rr] = f"controller refused the step: {why}"
        self._new = (new, x_next, sigma_new, att_n, att_k)
        return u, saturated, ref

    def commit(self, alive, every: bool) -> None:
        """Keep the last step for the runs ``alive`` (``every``: all runs are)."""
        new, x_next, sigma_new, att_n, att_k = self._new
        self.sched.commit(alive, new, every)
        if every:
            self.x_hat, self.sigma, self.att = x_next, sigma_new, att_n
        else:
            self.x_hat = np.where(alive, x_next, self.x_hat)
            self.sigma = np.where(alive, sigma_new, self.sigma)
            self.att = np.where(alive, att_n, att_k if self.att is None else self.att)
        self.initialised = True


class _CCore:
    """The C step backend's ``CController.step`` over runs: one ``gs_ctl_t`` per run, stepped
    by one call of gs_cstep's ``gs_step_batch`` (``gs_step`` run by run,
    :class:`gs_cstep.batch.StepBatch`), so every run gets the bits ``gsq simulate
    --step-backend c`` gives it. The interface of :class:`_NumpyCore`; ``gs_step`` commits a
    step that succeeds and leaves a refused one's state as it was, so :meth:`commit` has
    nothing to do."""

    def __init__(self, controller, n: int, x_hat0) -> None:
        from gs_cstep.batch import StepBatch

        self.b = StepBatch(controller, n, x_hat0)

    sector = property(lambda self: self.b.sector)
    psi_star = property(lambda self: self.b.psi_star)
    x_hat = property(lambda self: self.b.x_hat.T)

    def switches(self) -> np.ndarray:
        return self.b.switches()

    def step(self, y, r, alive, reason, redo):
        """As :meth:`_NumpyCore.step` (``redo`` stays untouched: the C step schedules any yaw
        as ``gsq simulate --step-backend c`` does)."""
        u, rc = self.b.step(y.T, r, alive)
        ref = rc != 0
        for rr in np.flatnonzero(ref):
            reason[rr] = ("controller refused the step: "
                          f"{self.b.message(rc[rr], y[:, rr].copy(), r)}")
        return u.T, self.b.saturated.T, ref

    def commit(self, alive, every: bool) -> None:
        pass


def core_of(controller) -> str:
    """Which core a batch of ``controller`` steps: ``"c"`` for the C step backend
    (:class:`gs_cstep.CController`, ``backend == "c"``), else ``"numpy"``."""
    return "c" if getattr(controller, "backend", "numpy") == "c" else "numpy"


def simulate_batch(controller, trajectory, plants, *, duration: float | None = None,
                   feedforward: bool = False, start: str = "auto", x_hat0_errors=None,
                   full: bool = True) -> list[SimResult]:
    """Run ``controller``'s design against every plant of ``plants`` along ``trajectory``.

    Parameters
    ----------
    controller : gs_core.Controller or gs_cstep.CController
        The family's controller (its table, scheduler, feedback, limits); not stepped here.
        Its backend decides the controller's step over the runs (:func:`core_of`): the numpy
        core's operations vectorised (``Controller``), or the C step run by run
        (``CController``, ``gsq simulate --step-backend c``).
    trajectory, duration, feedforward, start
        As :func:`sim.closed_loop.simulate` (shared by every run).
    plants : list of Plant
        One per run, as :func:`sim.closed_loop.simulate` would get it (reset here).
    x_hat0_errors : list of (12,) arrays or None, optional
        Per run, as ``x_hat0_error`` of :func:`simulate`; all given or all None.
    full : bool
        Record every sample (default); ``False`` keeps only what :func:`sim.metrics.metrics`
        reads (``x`` and ``x_hat`` hold the first 6 states, shape (n, 6)), for sweeps.

    Returns
    -------
    list of SimResult
        One per plant, equal array for array to :func:`simulate`'s with the same controller
        backend (``wall_s`` is the batch's wall time over its runs). A run's ``x``, ``x_hat``,
        ``u``, ``sector``, ``psi_star`` and ``saturated`` are views of the batch's records
        (strided, each run its own elements; they keep the batch's records alive); ``t`` and
        ``r`` are read-only arrays shared by the runs of the same length (the same object).
        ``extra["redo"]`` is True for a run that must be rerun one at a time (module
        docstring); ``extra["core"]`` is :func:`core_of`.

    Raises
    ------
    ValueError
        A run that cannot be batched (:func:`batchable`), mixed plant rates, or the checks of
        :func:`simulate` (duration, x0, x_hat0_error).
    """
    N = len(plants)
    if N == 0:
        return []
    for pl in plants:
        why = batchable(controller, pl)
        if why:
            raise ValueError(f"cannot batch: {why}")
    if len({pl.rate for pl in plants}) != 1:
        raise ValueError("cannot batch plants of different rates")
    params = controller.params
    dt = float(controller.dt)
    n_sub = plants[0].steps_for(dt)
    h = plants[0].h
    duration, n_steps, start = run_length_and_start(trajectory, duration, dt, start, feedforward)
    x0 = initial_state(trajectory, params) if start == "reference" else \
        C_OUT.T @ np.asarray(trajectory.output(0.0), dtype=float)
    if x0.shape != (NX,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"x0 must be 12 finite numbers, got {x0.tolist()}")
    errs = [None] * N if x_hat0_errors is None else list(x_hat0_errors)
    if len(errs) != N or len({e is None for e in errs}) != 1:
        raise ValueError("x_hat0_errors: one per plant, all given or all None")
    given = errs[0] is not None
    if given:
        errs = [np.array(e, dtype=float) for e in errs]
        for e in errs:
            if e.shape != (NX,) or not np.all(np.isfinite(e)):
                raise ValueError(f"x_hat0_error must be 12 finite numbers, got {e.tolist()}")

    feedback = controller.feedback
    output_fb = feedback == "output"
    ny = NY if output_fb else NX
    table = controller.table
    bind = integrator()  # the plant's and the observer's RK4: C where built, else numpy
    x_hat0 = x0[None, :] + np.array(errs) if given else None   # (N, 12)
    which = core_of(controller)
    core = _CCore(controller, N, x_hat0) if which == "c" else \
        _NumpyCore(controller, N, x_hat0, bind)

    # per run plant data
    for pl in plants:
        pl.reset(x0)
    d_pl = np.array([pl.params.drag for pl in plants]).T.copy()       # (6, N)
    g_pl = np.array([pl.params.g for pl in plants])
    g_pl = float(g_pl[0]) if np.all(g_pl == g_pl[0]) else g_pl
    winds = [pl.wind for pl in plants]
    w_pl = None if all(w is None for w in winds) else \
        np.array([np.zeros(3) if w is None else w for w in winds]).T.copy()
    plant_rk4 = bind(d_pl, g_pl, w_pl, N)   # Plant.advance's RK4 of every run
    gains = [pl.input_gain for pl in plants]
    gain = None if all(gn is None for gn in gains) else \
        np.array([np.ones(NU) if gn is None else gn for gn in gains]).T.copy()
    std = np.array([pl.output_noise if output_fb else pl.state_noise for pl in plants]).T.copy()
    noisy = [bool(np.any(s)) for s in std.T]
    rngs = [pl.rng for pl in plants]
    block = max(1, min(_NOISE_BLOCK, _NOISE_NUMBERS // (ny * N)))
    Z = np.zeros((block, ny, N))

    X = np.tile(x0[:, None], (1, N))                 # true state (12, N)
    x_prior = x_hat0.T.copy() if given else None
    iy = 3 if output_fb else IPSI

    ncol = NX if full else 6
    T = np.arange(n_steps) * dt
    REC_X = np.empty((n_steps, N, ncol))
    REC_XH = np.empty((n_steps, N, ncol))
    R = np.empty((n_steps, NY))
    REC_U = np.empty((n_steps, N, NU))
    REC_SEC = np.empty((n_steps, N), dtype=int)
    REC_PSI = np.empty((n_steps, N))
    REC_SAT = np.zeros((n_steps, N, NU), dtype=bool)
    alive = np.ones(N, dtype=bool)
    nrec = np.zeros(N, dtype=int)
    reason = [""] * N
    redo = np.zeros(N, dtype=bool)
    refused = np.zeros(N, dtype=bool)
    out = trajectory.output
    fullref = trajectory.full if feedforward else None
    # the pre-check's bounds, on the safe side of _check's: a run flagged near a bound gets the
    # scalar _check, which decides; one not flagged is inside all of them. _check's tilt bound
    # is cos(theta) cos(phi) <= c = cos(MAX_TILT) + 1e-12, or |theta| or |phi| >= pi; with
    # |theta|, |phi| < a = acos(sqrt(max(c, 0) + 1e-9)) (< pi / 2) both cosines exceed cos(a),
    # so the product exceeds c + 1e-9
    tilt_near = math.acos(math.sqrt(max(math.cos(MAX_TILT) + 1e-12, 0.0) + 1e-9))
    pos2 = (MAX_POS_ERR * (1.0 - 1e-9)) ** 2

    def dist2(a, b):
        """Squared distance of the positions of a (>= 3, N) and b (>= 3, N) or (3, 1)."""
        d = a[0:3] - b[0:3]
        d *= d
        return d.sum(axis=0)

    def check(r4, prior):
        """Set ``reason`` (scalar :func:`_check`) for every live run near a bound; returns
        :func:`_finite_cols` of the state ``X``."""
        fin = _finite_cols(X)
        near = ~(dist2(X, r4[:3, None]) <= pos2)
        near |= np.maximum(np.abs(X[ITHETA]), np.abs(X[IPHI])) >= tilt_near
        if fin is not None:
            near |= ~fin
        if prior is not None:
            near |= ~(dist2(X, prior) <= pos2)
            fin_h = _finite_cols(prior)
            if fin_h is not None:
                near |= ~fin_h
        near &= alive
        if near.any():
            for r in np.flatnonzero(near):
                why = _check(X[:, r].copy(), r4, None if prior is None else prior[:, r].copy())
                if why:
                    reason[r] = why
                    alive[r] = False
                    # a stopped run is no longer recorded; its state parked at 0 keeps every
                    # state finite, so the sums of _finite_cols stay the fast path
                    X[:, r] = 0.0
        return fin

    wall0 = time.perf_counter()
    with np.errstate(all="ignore"):
        for k in range(n_steps):
            if not alive.any():
                break
            t = k * dt
            r4 = np.asarray(out(t), dtype=float)
            fin = check(r4, x_prior if output_fb else None)
            if not alive.any():
                break
            # measurement (Plant.measure_output / measure_state)
            b = k % block
            if b == 0:
                nb = min(block, n_steps - k)
                for r in range(N):
                    if noisy[r]:
                        Z[:nb, :, r] = rngs[r].standard_normal((nb, ny))
            if output_fb:
                y = X[[IX, IY, IZ, IPSI]]   # a copy (fancy indexing)
            else:
                y = X.copy()
            if any(noisy):
                y += std * Z[b]
            y[iy] = np.where(np.isfinite(y[iy]), _wrap(y[iy]), y[iy])
            r = np.asarray(fullref(t, params), dtype=float) if fullref is not None else r4
            # the controller's step (the core's: numpy vectorised or C run by run)
            u, saturated, ref = core.step(y, r, alive, reason, redo)
            refused |= ref
            alive &= ~ref
            # commit (the scalar path commits only a step that succeeds)
            every = bool(alive.all())  # the common case: plain assignments
            core.commit(alive, every)
            if x_prior is None:
                x_prior = x_hat0_from(y, output_fb)
            # record
            xh_rec = x_prior
            xh_rec[IPSI] = X[IPSI] + _wrap(xh_rec[IPSI] - X[IPSI])
            R[k] = r4
            if every:
                REC_X[k] = X[:ncol].T
                REC_XH[k] = xh_rec[:ncol].T
                REC_U[k] = u.T
                REC_SEC[k] = core.sector
                REC_PSI[k] = core.psi_star
                REC_SAT[k] = saturated.T
                nrec[:] = k + 1
            else:
                idx = np.flatnonzero(alive)
                REC_X[k, idx] = X[:ncol, idx].T
                REC_XH[k, idx] = xh_rec[:ncol, idx].T
                REC_U[k, idx] = u[:, idx].T
                REC_SEC[k, idx] = core.sector[idx]
                REC_PSI[k, idx] = core.psi_star[idx]
                REC_SAT[k, idx] = saturated[:, idx].T
                nrec[idx] = k + 1
            x_prior = core.x_hat.copy()
            # plant: Plant.advance (input gain after the limits), RK4 at its rate
            ua = u * gain if gain is not None else u
            Xn = plant_rk4(X, ua, h, n_sub)   # X is as check() saw it: fin is its
            fin_n = _finite_cols(Xn)
            if every and fin is None and fin_n is None:
                X = Xn
            else:
                ok = np.ones(N, dtype=bool)
                for f in (fin, fin_n):
                    if f is not None:
                        ok &= f
                X = np.where(alive, np.where(ok, Xn, np.nan), X)
        else:
            check(np.asarray(out(n_steps * dt), dtype=float), x_prior if output_fb else None)
    wall = (time.perf_counter() - wall0) / N

    scheduler_name = controller.scheduler.name
    tol = _scheduler_tol(controller)
    switches_all = core.switches()
    # t and r are the same for every run of a length: one read-only array each, shared
    T.flags.writeable = False
    R.flags.writeable = False
    shared: dict = {}   # n -> (t, r)
    results = []
    for r, pl in enumerate(plants):
        n = int(nrec[r])
        if n not in shared:
            shared[n] = (T[:n], R[:n])
        t_n, r_n = shared[n]
        psi_star = REC_PSI[:n, r]
        psi_star[~np.isfinite(psi_star)] = 0.0
        # ControlLoop resets the controller after a refusal: its switches are then 0
        switches = 0 if refused[r] else int(switches_all[r])
        # the run's records are views into the batch's (no copy: a batch's memory is its
        # records once, not twice)
        res = SimResult(
            t=t_n, x=REC_X[:n, r], x_hat=REC_XH[:n, r], r=r_n,
            u=REC_U[:n, r], sector=REC_SEC[:n, r], psi_star=psi_star,
            saturated=REC_SAT[:n, r], switches=switches, diverged=bool(reason[r]),
            reason=reason[r], t_end=float(n * dt), duration=duration, dt=dt,
            plant_rate=pl.rate, feedback=feedback, scheduler=scheduler_name,
            control=table.control, psi_tol=tol, n_sectors=int(table.n_sectors),
            feedforward=bool(feedforward), scenario=getattr(trajectory, "name", None),
            wall_s=wall, schedule_warning=controller.schedule_warning, start=start,
            x_hat0_error=errs[r] if given else None,
            wind=None if pl.wind is None else pl.wind.copy(),
            output_noise=pl.output_noise.copy(), state_noise=pl.state_noise.copy(),
            extra={"redo": bool(redo[r]), "engine": "batch", "core": which})
        results.append(res)
    return results


def x_hat0_from(y, output_fb: bool):
    """The estimate a controller initialises from its first measurement (C^T y or y)."""
    if output_fb:
        x = np.zeros((NX, y.shape[1]))
        x[[IX, IY, IZ, IPSI]] = y
        return x
    return y.copy()


def _saturate(u_raw, att, lo, hi, tilt, brake, dt):
    """``Controller._saturate`` of the thesis model over runs: u_raw (4, N), att (4, N) (theta,
    theta', phi, phi'); lo, hi (4, 1) the input box, brake (2, 1) the braking accelerations
    of theta and phi. The box of all four inputs, then both tilt axes at once as rows of (2, N)
    arrays: every element gets the operations the scalar path gives it. The scalar
    ``sqrt(a2 m) if m > 0 else -sqrt(-a2 m)`` is ``copysign(sqrt(|a2 m|), m)`` bit for bit
    (the signed zeros included: m = +0 gives +0, m = -0 gives -0), and its mirror
    ``-sqrt(a2 m) if m > 0 else sqrt(-a2 m)`` is ``copysign(sqrt(|a2 m|), -m)``."""
    u = _where_min(_where_max(u_raw, lo), hi)
    if tilt == math.inf:
        return u
    a2 = 2.0 * brake
    ang, rate = att[0::2], att[1::2]          # (theta, phi) and their rates, (2, N)
    lo_t, hi_t = lo[1:3], hi[1:3]
    ahead = ang + rate * dt
    m = tilt - ahead                          # room to the upper limit
    b = (np.copysign(np.sqrt(np.abs(a2 * m)), m) - rate) / dt
    h_ = np.where(b < hi_t, np.where(b > lo_t, b, lo_t), hi_t)
    m = tilt + ahead                          # room to the lower limit
    b = (np.copysign(np.sqrt(np.abs(a2 * m)), -m) - rate) / dt
    l_ = np.where(b > lo_t, np.where(b < h_, b, h_), lo_t)
    v = u_raw[1:3]
    u[1:3] = np.where(v > h_, h_, np.where(v < l_, l_, v))
    return u
