"""sim: the simulated vehicle and the offline closed-loop simulation.

- :mod:`sim.plant`: :class:`~sim.plant.Plant`, the nonlinear model (4.4) of
  :mod:`gs_core.model` integrated with fixed-step RK4 at its own rate (default 1 kHz), with
  optional actuator limits, measurement noise and a constant wind disturbance. Pure: no I/O.
- :mod:`sim.closed_loop`: :func:`~sim.closed_loop.simulate`, a :class:`gs_core.Controller`
  flying a reference trajectory against a :class:`~sim.plant.Plant`, returning a
  :class:`~sim.closed_loop.SimResult`.
- :mod:`sim.metrics`: :func:`~sim.metrics.metrics`, the JSON-safe summary of a run.
"""
from .closed_loop import SimResult, simulate
from .metrics import metrics
from .plant import Plant

__all__ = ["Plant", "SimResult", "simulate", "metrics"]
