"""Which cases of a sweep run together: the task plan of ``gsq sweep`` and the task body.

:func:`plan` splits the cases into tasks: cases of one family (the same design, scenario and
its parameters, duration, start, feedforward, plant rate, whether an initial estimate error
is given, and the step backend) share a task of up to :data:`BATCH_MAX` runs; cases that name a vehicle profile,
and every case with ``batch=False``, go in small tasks of one-at-a-time runs.

:func:`run_items` runs one task. It builds every case exactly as ``gsq simulate`` does
(:func:`tools.cmd_simulate.prepare_case`; the cases of one family share one trajectory and
one controller, built once, as its key fixes everything they are built from), steps the
cases :func:`sim.batch.batchable` accepts together with :func:`sim.batch.simulate_batch`
(row ``engine = batch``; a family of ``step_backend = "c"`` steps the C step run by run,
one of ``numpy`` the numpy core vectorised: :func:`sim.batch.core_of`) and runs the others, and any run the batch marks
``redo``, one at a time (``engine = single``). Both give the same metrics for the same case
(tests/tools/test_sweep_batch.py).
"""
from __future__ import annotations

import math

__all__ = ["plan", "run_items", "BATCH_MAX"]

#: most runs stepped together in one task (memory: the records, about 15 kB per run per
#: simulated 1 s at 100 Hz, so 0.45 GB for 1,024 runs of 30 s; on one core a larger batch
#: spreads numpy's per-call cost of every control step over more runs)
BATCH_MAX = 1024
#: fewest runs per batched task when a family is split for parallelism
BATCH_MIN = 16


def _family(args) -> tuple | None:
    """The batch family of parsed ``gsq simulate`` args, or None (one at a time)."""
    from tools.sweep import _design_key

    if args.vehicle_profile or args.design_model:
        return None
    return (_design_key(args), args.scenario, tuple(args.overrides), args.scenario_file,
            args.reference, args.duration, args.start, args.feedforward, args.plant_rate,
            args.feedback == "output" and args.x_hat_error is not None, args.step_backend)


def plan(items, *, batch: bool = True, workers: int = 1) -> list:
    """``[(key, argv), ...]`` -> a list of tasks ``(batch, [(key, argv), ...])``; a family is
    split into at least ``workers`` tasks of at least :data:`BATCH_MIN` runs (every worker
    busy) and at most :data:`BATCH_MAX` (memory, and what an interruption loses)."""
    from tools.sweep import TASK_CASES, parse_case

    singles, families = [], {}
    for key, argv in items:
        fam = None
        if batch:
            try:
                fam = _family(parse_case(argv))
            except ValueError:
                fam = None  # reported by the one-at-a-time run
        if fam is None:
            singles.append((key, argv))
        else:
            families.setdefault(fam, []).append((key, argv))
    tasks = []
    for runs in families.values():
        size = max(BATCH_MIN, math.ceil(len(runs) / max(1, workers)))
        size = min(size, BATCH_MAX)
        tasks += [(True, runs[i:i + size]) for i in range(0, len(runs), size)]
    tasks += [(False, singles[i:i + TASK_CASES]) for i in range(0, len(singles), TASK_CASES)]
    return tasks


def run_items(items, batch: bool = True) -> list:
    """Run one task: ``[(key, argv), ...]`` -> ``[(key, row), ...]`` in the same order; with
    ``batch`` the batchable cases of each family run together, else all one at a time."""
    from sim.batch import batchable

    from tools.cli import UserError
    from tools.cmd_simulate import prepare_case
    from tools.sweep import _design, parse_case, run_case

    rows: dict = {}
    families: dict = {}
    trajectories: dict = {}  # one per family (its key fixes everything the trajectory reads)
    controllers: dict = {}   # one per family (its key fixes the design, feedback and backend)
    for key, argv in items:
        if not batch:
            rows[key] = run_case(argv)
            continue
        try:
            args = parse_case(argv)
            fam = _family(args)
            case = prepare_case(args, _design(args), trajectories.get(fam), note=False,
                                controller=controllers.get(fam))
        except (UserError, ValueError, FileNotFoundError):
            rows[key] = run_case(argv)  # the same error, as the one-at-a-time row
            continue
        if fam is not None:
            trajectories.setdefault(fam, case["trajectory"])
            controllers.setdefault(fam, case["controller"])
        if fam is None or batchable(case["controller"], case["plant"]):
            rows[key] = run_case(argv)
        else:
            families.setdefault(fam, []).append((key, argv, args, case))
    for runs in families.values():
        _run_family(runs, rows)
    return [(key, rows[key]) for key, _ in items]


def _run_family(batch: list, rows: dict) -> None:
    """Step the runs ``[(key, argv, args, case), ...]`` of one family together into ``rows``."""
    from sim.batch import simulate_batch

    from tools.cmd_simulate import case_metrics_runs
    from tools.sweep import row_of_metrics, run_case

    if batch:
        first = batch[0][3]
        kw = first["sim_kw"]
        errs = [c["sim_kw"]["x_hat0_error"] for *_, c in batch]
        results = simulate_batch(first["controller"], first["trajectory"],
                                 [c["plant"] for *_, c in batch], duration=kw["duration"],
                                 feedforward=kw["feedforward"], start=kw["start"],
                                 x_hat0_errors=None if errs[0] is None else errs, full=False)
        done = []
        for (key, argv, args, case), res in zip(batch, results):
            if res.extra.get("redo"):
                rows[key] = run_case(argv)
            else:
                done.append((key, (args, case, res)))
        # the metrics of the batch's runs together (equal to one call per run)
        for (key, _), m in zip(done, case_metrics_runs([run for _, run in done])):
            rows[key] = {"engine": "batch", "error": None, **row_of_metrics(m)}
