"""Running the cases of a ``gsq sweep``: one row of metrics per case, stored as they finish so
that an interrupted sweep resumes where it stopped, spread over Dask workers.

A case runs exactly what ``gsq simulate`` runs with the case's arguments
(:func:`tools.cmd_simulate.simulate_case`); the gain table of each design is computed once per
worker process (:func:`_design`). A row holds the case's key (:attr:`Case.key`), the
``engine`` that ran it (``single``: one at a time; ``batch``: :mod:`sim.batch`), the metrics
of ``gsq simulate`` (vectors split into ``_0`` .. ``_3`` columns; the wall-clock time left
out, so that a table depends on the spec alone) or the ``error`` that stopped the case.

Store (:class:`Store`): one JSON line per finished case in ``runs.jsonl``, appended and
flushed as each task finishes; a line cut short by an interruption is ignored on reading.

Execution (:func:`execute`): tasks of a few cases each, on

- ``"inline"``: this process, one task after the other (no Dask; for debugging);
- ``None`` (default): a :class:`distributed.LocalCluster` of ``workers`` single-threaded
  worker processes on 127.0.0.1 (default: every core);
- ``"tcp://HOST:PORT"``: the user's Dask scheduler (its workers need gsq installed).
"""
from __future__ import annotations

import functools
import json
import os
import sys
from pathlib import Path

__all__ = ["run_case", "run_task", "Store", "execute", "row_of_metrics", "TASK_CASES",
           "TaskFailed", "FLAT_DICTS"]

#: one-at-a-time cases per Dask task (small: a finished task is what a resume keeps)
TASK_CASES = 2
#: metrics that depend on the machine, not on the case: not in the table
_WALL = ("wall_s", "realtime_factor")
#: metrics that repeat the case's parameters or are not scalars: not in the table
_SKIP = ("scenario_params", "x_hat0_error", "wind", "output_noise", "state_noise",
         "model_error")

#: dict metrics flattened into columns: name -> (its verdict, the column ``name``; its numeric
#: fields, the columns ``name_<field>``; None where the run has no verdict). The others (the
#: axis, the reason) are text the table leaves out.
FLAT_DICTS = {"tilt_oscillation": ("oscillation", ("freq_hz", "amp_deg", "peak_frac",
                                                   "held_frac", "windows", "onset_s"))}

_DESIGNS: dict = {}


class TaskFailed(RuntimeError):
    """A task raised on a worker (e.g. gsq missing or of another version there)."""

_MAX_DESIGNS = 16


@functools.lru_cache(maxsize=1)
def _parser():
    import argparse

    from tools import cmd_simulate

    p = argparse.ArgumentParser(prog="gsq", exit_on_error=False)
    cmd_simulate.register(p.add_subparsers())
    return p


def parse_case(argv) -> "object":
    """The ``gsq simulate`` arguments of a case, parsed (ValueError when they do not parse)."""
    import argparse

    try:
        return _parser().parse_args(["simulate", *argv])
    except (argparse.ArgumentError, SystemExit) as e:
        raise ValueError(f"gsq simulate {' '.join(argv)}: {e}") from None


def _design_key(args) -> tuple:
    return tuple(getattr(args, k, None) for k in (
        "config", "table", "scheduler", "psi_tol", "control", "wu", "w_sigma", "force",
        "feedback", "vehicle_profile", "design_model"))


def _design(args):
    """:func:`tools.cmd_simulate.table_and_config` of ``args``, once per design per process."""
    from tools.cmd_simulate import table_and_config

    key = _design_key(args)
    if key not in _DESIGNS:
        if len(_DESIGNS) >= _MAX_DESIGNS:
            _DESIGNS.pop(next(iter(_DESIGNS)))
        _DESIGNS[key] = table_and_config(args, profile_ok=True)
    return _DESIGNS[key]


def row_of_metrics(m: dict) -> dict:
    """The table columns of a ``gsq simulate`` metrics dict (module docstring): scalars as
    they are, vectors as ``k_0`` .. ``k_3``, the dicts of :data:`FLAT_DICTS` as their verdict
    and numeric fields; the wall-clock time and the metrics that repeat the case's
    parameters left out."""
    row = {}
    for k, v in m.items():
        if k in _WALL or k in _SKIP:
            continue
        if isinstance(v, list):
            for i, x in enumerate(v):
                row[f"{k}_{i}"] = x
        elif isinstance(v, dict):
            if k in FLAT_DICTS:
                verdict, fields = FLAT_DICTS[k]
                row[k] = v.get(verdict)
                for f in fields:
                    row[f"{k}_{f}"] = v.get(f)
        else:
            row[k] = v
    return row


def run_case(argv) -> dict:
    """One case, one at a time: the row of ``gsq simulate`` with ``argv``."""
    from tools.cli import UserError
    from tools.cmd_simulate import simulate_case

    try:
        args = parse_case(argv)
        _, _, _, m = simulate_case(args, _design(args), progress=False, note=False)
    except (UserError, ValueError, FileNotFoundError) as e:
        return {"engine": "single", "error": str(e) or type(e).__name__}
    return {"engine": "single", "error": None, **row_of_metrics(m)}


def run_task(task) -> list:
    """A Dask task ``(batch, [(key, argv), ...])`` -> ``[(key, row), ...]`` (with ``batch``
    :mod:`sim.batch` runs the cases it can batch together, the others run one at a time)."""
    from tools import sweep_batch

    batch, items = task
    return sweep_batch.run_items(items, batch=batch)


class Store:
    """The finished rows of a sweep, by case key, in ``DIR/runs.jsonl`` (module docstring)."""

    def __init__(self, out_dir: str | Path) -> None:
        self.dir = Path(out_dir)
        self.path = self.dir / "runs.jsonl"

    def load(self) -> dict:
        rows = {}
        if not self.path.is_file():
            return rows
        with self.path.open(encoding="utf-8") as fh:
            for line in fh:
                try:
                    d = json.loads(line)
                    rows[d["key"]] = d["row"]
                except (json.JSONDecodeError, KeyError, TypeError):
                    continue  # a line cut short by an interruption
        return rows

    def append(self, pairs) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        with self.path.open("a", encoding="utf-8") as fh:
            for key, row in pairs:
                fh.write(json.dumps({"key": key, "row": row}, allow_nan=False) + "\n")
            fh.flush()
            os.fsync(fh.fileno())


def _tasks(cases, batch: bool, workers: int) -> list:
    """The cases to run as tasks: batchable cases of one family together, the others in
    groups of :data:`TASK_CASES` (:func:`tools.sweep_batch.plan`)."""
    from tools import sweep_batch

    return sweep_batch.plan([(c.key, c.argv) for c in cases], batch=batch, workers=workers)


def execute(cases, store: Store, *, scheduler: str | None = None, workers: int | None = None,
            batch: bool = True, progress: bool = True,
            connect_timeout: float = 30.0) -> dict:
    """Run every case not yet in ``store``; returns every row by key (stored and new).

    Parameters
    ----------
    cases : list of Case
    store : Store
    scheduler : None, "inline" or "tcp://HOST:PORT"
        Where the tasks run (module docstring).
    workers : int, optional
        Worker processes of the local cluster (default: every core).
    batch : bool
        Run batchable cases with :mod:`sim.batch` (default) or every case one at a time.
    progress : bool
        A tqdm progress bar on stderr.
    connect_timeout : float
        Seconds to wait for the scheduler of ``"tcp://..."`` (``OSError`` after that).
    """
    done = store.load()
    todo = [c for c in cases if c.key not in done]
    if not todo:
        return done
    tasks = _tasks(todo, batch, workers or (1 if scheduler == "inline" else os.cpu_count() or 1))
    bar = _bar(len(cases), len(cases) - len(todo), progress)
    try:
        for pairs in _results(tasks, scheduler, workers, connect_timeout):
            store.append(pairs)
            done.update(pairs)
            if bar is not None:
                bar.update(len(pairs))
    finally:
        if bar is not None:
            bar.close()
    return done


def _bar(total: int, initial: int, on: bool):
    if not on:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc="sweep", unit="run", file=sys.stderr,
                mininterval=0.5, smoothing=0.1)


def _results(tasks, scheduler, workers, connect_timeout):
    """Yield each task's ``[(key, row), ...]`` as it finishes."""
    if scheduler == "inline":
        for t in tasks:
            yield run_task(t)
        return
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        n = workers or os.cpu_count() or 1
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(scheduler, timeout=connect_timeout)
    try:
        futures = [client.submit(run_task, t, pure=False) for t in tasks]
        for fut in as_completed(futures):
            try:
                pairs = fut.result()
            except Exception as e:  # noqa: BLE001 - reported, the finished runs are kept
                raise TaskFailed(f"a task failed on a Dask worker ({type(e).__name__}: {e}); "
                                 f"the runs finished so far are kept (run again to resume)") \
                    from e
            yield pairs
            fut.release()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
