"""The lowest RMSE any vehicle can score against a height step: a floor for the benchmarks.

A mission with height steps (the thesis' Lissajous, z 2 -> 6 -> 10 m) is scored against its
own reference, steps included (``gs_core.flight_plan.FlightPlan.scored_output``), so every
flight pays for each step however it flies it. With the vertical acceleration bounded,
``-a_down <= z'' <= a_up`` (a multicopter: full thrust up, the autopilot's thrust floor down),
the trajectory from rest at z0 to rest at z0 + dz with the least integral of (z - step)^2 is a
quadratic programme; this solves it on a grid (cvxpy, ``dt`` s, over ``span`` s centred on the
step) and reports that integral per step and the RMSE it alone gives over a mission of
``duration`` s with ``steps`` such steps, combined with a horizontal RMSE if given.

Command line::

    python -m tools.step_bound --dz 4 --accel-up 9.81 --accel-down 6.87 --steps 2 --duration 30 --xy 0.13
"""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np

__all__ = ["min_step_cost", "main"]


def min_step_cost(dz: float, accel_up: float, accel_down: float, *, dt: float = 0.01,
                  span: float = 8.0) -> float:
    """The least integral of (z(t) - dz H(t))^2 (m^2 s) over trajectories at rest at 0 before
    and at rest at ``dz`` after, with ``-accel_down <= z'' <= accel_up`` (m/s^2).

    Raises
    ------
    ValueError
        ``dz`` not finite or 0, an acceleration not finite or <= 0, ``dt`` or ``span`` bad.
    RuntimeError
        The solver did not find the optimum (``span`` too short for the accelerations).
    """
    import cvxpy as cp

    vals = (dz, accel_up, accel_down, dt, span)
    if not all(map(math.isfinite, vals)) or dz == 0 or min(accel_up, accel_down, dt, span) <= 0 \
            or span < 20 * dt:
        raise ValueError(f"need dz != 0 and accelerations, dt, span > 0 (span >= 20 dt), got {vals}")
    if dz < 0:  # a step down is a step up with the bounds swapped
        dz, accel_up, accel_down = -dz, accel_down, accel_up
    n = int(round(span / dt))
    t = (np.arange(n) - n // 2) * dt
    ref = np.where(t >= 0.0, dz, 0.0)
    z = cp.Variable(n)
    d2 = z[2:] - 2 * z[1:-1] + z[:-2]  # the acceleration times dt^2 (well scaled)
    cons = [d2 <= accel_up * dt ** 2, d2 >= -accel_down * dt ** 2,
            z[0] == 0, z[1] == 0, z[-1] == dz, z[-2] == dz]
    prob = cp.Problem(cp.Minimize(cp.sum_squares(z - ref)), cons)
    prob.solve(solver=cp.CLARABEL)
    if prob.status != "optimal" or prob.value is None:
        raise RuntimeError(f"the step's programme ended {prob.status}; a longer span may help")
    return float(prob.value) * dt


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.step_bound", description=__doc__.split("\n\n")[0])
    ap.add_argument("--dz", type=float, required=True, help="height step, m")
    ap.add_argument("--accel-up", type=float, required=True, help="largest upward acceleration, m/s^2")
    ap.add_argument("--accel-down", type=float, required=True, help="largest downward acceleration, m/s^2")
    ap.add_argument("--steps", type=int, default=1, help="steps of that size in the mission")
    ap.add_argument("--duration", type=float, required=True, help="mission length, s")
    ap.add_argument("--xy", type=float, default=0.0, help="horizontal RMSE to combine, m")
    a = ap.parse_args(argv)
    if a.steps < 1 or not (math.isfinite(a.duration) and a.duration > 0) or not a.xy >= 0:
        ap.error("need --steps >= 1, --duration > 0, --xy >= 0")
    try:
        j = min_step_cost(a.dz, a.accel_up, a.accel_down)
    except (ValueError, RuntimeError) as e:
        print(f"step_bound: {e}", file=sys.stderr)
        return 2
    z = math.sqrt(a.steps * j / a.duration)
    print(f"least integral of the step error: {j:.3f} m^2 s per step; z RMSE floor over {a.duration:g} s "
          f"with {a.steps} step(s): {z:.3f} m; with xy {a.xy:g} m: {math.hypot(z, a.xy):.3f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
