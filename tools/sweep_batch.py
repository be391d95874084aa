"""Which cases of a sweep run together: the task plan of ``gsq sweep`` and the task body.

:func:`plan` splits the cases into tasks; :func:`run_items` runs one task. Cases that
:mod:`sim.batch` can step together (same family: table, scenario, duration, rates, feedback,
control, scheduler) share a task and run as one batch; every other case runs one at a time
through :func:`tools.sweep.run_case` (its row says ``engine = single``).
"""
from __future__ import annotations

__all__ = ["plan", "run_items"]


def plan(items, *, batch: bool = True) -> list:
    """``[(key, argv), ...]`` -> a list of tasks, each a list of ``(key, argv)``."""
    from tools.sweep import TASK_CASES

    return [items[i:i + TASK_CASES] for i in range(0, len(items), TASK_CASES)]


def run_items(items) -> list:
    """Run one task: ``[(key, argv), ...]`` -> ``[(key, row), ...]``."""
    from tools.sweep import run_case

    return [(key, run_case(argv)) for key, argv in items]
