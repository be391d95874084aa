"""The sampled region of attraction: per direction of initial error, the largest error from
which the nonlinear, saturated closed loop of ``gsq simulate`` converges (bisection).

A run is the closed loop :func:`sim.closed_loop.simulate` flies for ``gsq simulate
--scenario hover`` (the nonlinear plant (4.4), RK4 at 1 kHz, the controller's own saturation
and tilt brake, the sector scheduler), hovering at (0, 0, 2 m, psi_ref) and started at
x0 = x_ss + s d for a direction d (12,) in the model's state order and a scale s.

**Converged** (:func:`converged`): the run did not diverge (simulate's checks: tilt 90 deg,
100 m) and at its end (``duration``, default 20 s) every error is small: position and yaw
within ``tol_pos`` (0.05 m) / ``tol_ang`` (0.02 rad), velocity within 0.05 m/s, tilt within
0.02 rad, rates within 0.05 rad/s.

**Bisection** (:func:`bisect_direction`), bounded: s = s0, 2 s0, ... until a run fails (at
most ``max_doublings``, or s reaches ``s_max``: a yaw error beyond pi is the same error the
short way), then ``n_bisect`` halvings of the bracket; at most max_doublings + n_bisect + 1
runs per direction. It reports the largest s seen to converge below the first failure
(a region that is not star-shaped along d is found up to its first boundary).

Why not the batched simulation: :func:`sim.batch.simulate_batch` shares the initial state of
a family (every run starts at the same x0; the runs differ in their plants and estimate
errors), so the directions are bisected in parallel processes instead (``workers``), each run
the scalar closed loop that ``gsq simulate`` runs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["DIRECTIONS", "direction", "converged", "run_from", "bisect_direction",
           "sample_roa", "DirectionResult"]

_I = {n: i for i, n in enumerate(("x", "y", "z", "theta", "phi", "psi", "vx", "vy", "vz",
                                  "thetad", "phid", "psid"))}


def direction(**components) -> np.ndarray:
    """A direction (12,) from named components, e.g. ``direction(x=1, vx=1)``
    (units m, rad, m/s, rad/s per unit of s)."""
    d = np.zeros(12)
    for k, v in components.items():
        if k not in _I:
            raise ValueError(f"unknown state {k!r}; known: {sorted(_I)}")
        d[_I[k]] = float(v)
    return d


#: the directions sampled: each state family alone, then combinations
DIRECTIONS = {
    "x": direction(x=1), "z": direction(z=1), "vx": direction(vx=1), "vz": direction(vz=1),
    "theta": direction(theta=1), "psi": direction(psi=1), "psid": direction(psid=1),
    "x+vx": direction(x=1, vx=1), "x-theta": direction(x=1, theta=-0.1),
    "x+y+z": direction(x=1, y=1, z=1), "x+psi": direction(x=1, psi=0.5),
}

@dataclass(frozen=True)
class DirectionResult:
    """The sampled bound along one direction: ``s`` converges, ``s_fail`` (None when every
    tried scale converged up to ``s_max``) does not; ``runs`` closed loops flown."""

    name: str
    d: tuple
    s: float
    s_fail: float | None
    runs: int
    fail_reason: str = ""   # of the smallest failing scale: "diverged" or "not settled"

    def to_dict(self) -> dict:
        return {"name": self.name, "d": list(self.d), "s": self.s, "s_fail": self.s_fail,
                "runs": self.runs, "fail_reason": self.fail_reason}


def converged(res, psi_ref: float, *, tol_pos: float = 0.05, tol_ang: float = 0.02,
              tol_vel: float = 0.05, tol_rate: float = 0.05) -> bool:
    """Whether a :class:`sim.closed_loop.SimResult` of a hover at (0, 0, 2, psi_ref) converged
    (module docstring)."""
    if res.diverged or res.n == 0:
        return False
    x = res.x[-1]
    yaw = (x[5] - psi_ref + math.pi) % (2.0 * math.pi) - math.pi
    return bool(math.dist(x[:3], (0.0, 0.0, 2.0)) <= tol_pos and abs(yaw) <= tol_ang
                and np.linalg.norm(x[6:9]) <= tol_vel and max(abs(x[3]), abs(x[4])) <= tol_ang
                and np.max(np.abs(x[9:12])) <= tol_rate)


def run_from(table, x_err, *, psi_ref: float = 0.0, feedback: str = "state",
             duration: float = 20.0, hysteresis: float | None = None, why: bool = False,
             **tol):
    """Fly the hover from x_ss + x_err; True when it converged (with ``why``:
    ``(converged, "" | "diverged" | "not settled")``, the latter: no divergence, but the
    errors were not yet within the tolerances at the end)."""
    from gs_core.controller import Controller
    from gs_core.reference import SetpointTrajectory
    from sim.closed_loop import simulate
    from sim.plant import Plant

    x_err = np.asarray(x_err, dtype=float)
    if x_err.shape != (12,) or not np.all(np.isfinite(x_err)):
        raise ValueError(f"x_err must be 12 finite numbers, got shape {x_err.shape}")
    traj = SetpointTrajectory("hover", duration, [(0.0, 0.0, 2.0)], (), [psi_ref], (), {})
    kw = {} if hysteresis is None else {"hysteresis": hysteresis}
    ctl = Controller(table, feedback=feedback, scheduler="sector", force=True, **kw)
    x0 = np.array([0.0, 0.0, 2.0, 0, 0, psi_ref, 0, 0, 0, 0, 0, 0]) + x_err
    res = simulate(ctl, traj, plant=Plant(table.params), x0=x0)
    ok = converged(res, psi_ref, **tol)
    if why:
        return ok, ("" if ok else "diverged" if res.diverged else "not settled")
    return ok


def bisect_direction(table, name: str, d, *, s0: float = 0.25, s_max: float = 64.0,
                     max_doublings: int = 9, n_bisect: int = 8, **kw) -> DirectionResult:
    """Largest converging scale along ``d`` (module docstring); ``kw`` to :func:`run_from`."""
    d = np.asarray(d, dtype=float)
    if not (0 < s0 <= s_max) or max_doublings < 0 or n_bisect < 0:
        raise ValueError("need 0 < s0 <= s_max, max_doublings >= 0, n_bisect >= 0")
    if d[_I["psi"]]:  # a yaw error beyond pi is a smaller one the other way
        s_max = min(s_max, math.pi / abs(d[_I["psi"]]))
    runs = 0
    lo, hi, reason = 0.0, None, ""
    s = min(s0, s_max)
    for _ in range(max_doublings + 1):
        runs += 1
        ok, why = run_from(table, s * d, why=True, **kw)
        if ok:
            lo = s
            if s >= s_max:
                break
            s = min(2.0 * s, s_max)
        else:
            hi, reason = s, why
            break
    if hi is not None:
        for _ in range(n_bisect):
            mid = 0.5 * (lo + hi)
            runs += 1
            ok, why = run_from(table, mid * d, why=True, **kw)
            if ok:
                lo = mid
            else:
                hi, reason = mid, why
    return DirectionResult(name, tuple(d.tolist()), float(lo), hi, runs, reason)


def _job(args):
    table_path, name, d, kw = args
    from gs_core.table import GainTable

    return bisect_direction(GainTable.load(table_path), name, np.asarray(d), **kw)


def sample_roa(table, directions: dict | None = None, *, workers: int = 1, table_path=None,
               **kw) -> list[DirectionResult]:
    """:func:`bisect_direction` for every direction (default :data:`DIRECTIONS`), in order;
    with ``workers`` > 1 in that many processes (they load the table from ``table_path``)."""
    directions = DIRECTIONS if directions is None else directions
    items = list(directions.items())
    if workers <= 1 or table_path is None:
        return [bisect_direction(table, n, d, **kw) for n, d in items]
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=workers) as ex:
        return list(ex.map(_job, [(str(table_path), n, np.asarray(d).tolist(), kw)
                                  for n, d in items]))
