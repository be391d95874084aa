"""Sweep throughput (``gsq bench --only sweep``): runs per second of the 30 s Lissajous (PI,
output feedback, sector scheduler, plant 1 kHz, core 100 Hz; per run its own wind, model error,
noise and seed), one at a time vs batched (:mod:`sim.batch`), for each step backend (the
cases' ``step_backend``: ``numpy``, the numpy core, and ``c``, the C step, where the C module
is available), on 1 core (this process), on every core (a local Dask cluster) and on a
two-worker Dask cluster on loopback (real ``dask scheduler`` / ``dask worker`` processes),
side by side in one run.

Every number is measured through the sweep's own task body (:func:`tools.sweep.run_task`:
case set-up, the run, the metrics). The batched rows run all ``--quick``-dependent N cases
(1,000 by default); the one-at-a-time rows run a sample (each run takes about as long as any
other, so the rate of a sample is the rate of the sweep): half of it just before the batch and
half just after (4 + 4 per worker by default), so that a change of the machine's load during
the batch moves both sides of the ratio. In this process (the 1-core row) the rates are also
taken in CPU time (``time.process_time``), which the other jobs on a shared machine move less
than the wall clock. Designing the table is left out (each worker designs it once before the
clock starts), and so are the imports: each worker runs one case both ways first.

Ratios: batched over one at a time with the same backend in the same place (the fair one; on 1
core also in CPU time), and batched over one at a time on 1 core with the same backend and with
the numpy core; "per core" divides a rate by the number of workers.
"""
from __future__ import annotations

import os
import tempfile
import time

SPEC = {
    "sweep": {"seed": 1},
    "fixed": {"scenario": "lissajous", "duration": 30.0, "scheduler": "sector",
              "control": "pi", "feedback": "output", "noise_pos": 0.02, "noise_yaw": 0.01},
    "random": {"wind_x": {"dist": "uniform", "low": -1.0, "high": 1.0},
               "wind_y": {"dist": "uniform", "low": -1.0, "high": 1.0},
               "mass_error": {"dist": "normal", "mean": 0.0, "std": 0.05}},
}


#: the step backends compared (the C step where its module is available)
BACKENDS = ("numpy", "c")


def _items(n: int, backend: str = "numpy") -> list:
    """The bench's ``n`` cases with ``step_backend = backend`` (the same draws for each
    backend)."""
    from tools.sweep_spec import parse_spec

    spec = dict(SPEC, sweep={"seed": 1, "repeat": n},
                fixed={**SPEC["fixed"], "step_backend": backend})
    return [(c.key, c.argv) for c in parse_spec(spec, where="bench").cases()]


def _warm(argvs) -> int:
    """Design the table of each case of ``argvs`` in this process and run the case once, one
    at a time and batched (outside the timed part: the first run also imports what the
    metrics use, scipy.signal among them, over a second here, which would otherwise fall on
    the first timed sample)."""
    from tools.sweep import _design, parse_case, run_task

    for argv in argvs:
        _design(parse_case(argv))
        run_task((False, [("warm", argv)]))
        run_task((True, [("warm", argv)]))
    return os.getpid()


def _rate_inline(tasks) -> tuple[float, float]:
    """(runs/s of wall time, runs/s of this process's CPU time) of ``tasks`` run here."""
    from tools.sweep import run_task

    n = sum(len(t[1]) for t in tasks)
    t0, c0 = time.perf_counter(), time.process_time()
    for t in tasks:
        run_task(t)
    return n / (time.perf_counter() - t0), n / (time.process_time() - c0)


def _rate_client(client, tasks) -> tuple[float, None]:
    """(runs/s of wall time, None) of ``tasks`` on the Dask ``client``'s workers."""
    from distributed import wait

    from tools.sweep import run_task

    n = sum(len(t[1]) for t in tasks)
    t0 = time.perf_counter()
    futs = [client.submit(run_task, t, pure=False) for t in tasks]
    wait(futs)
    for f in futs:
        f.result()
    return n / (time.perf_counter() - t0), None


def _combined(a, b, n_a: int, n_b: int):
    """The rate of n_a runs at rate a and then n_b at rate b (None where either is None)."""
    if a is None or b is None:
        return None
    return (n_a + n_b) / (n_a / a + n_b / b)


def _pair(run, items, workers: int, n_single: int) -> dict:
    """One-at-a-time and batched rates with ``run(tasks)``: ``n_single`` one-at-a-time runs
    per worker before the batch and as many after it (one rate of all of them), the batch
    between (module docstring). Rates in runs/s, wall time and, where ``run`` measures it,
    CPU time (else None)."""
    from tools.sweep_batch import plan

    k = n_single * workers
    if n_single < 1 or 2 * k > len(items):
        raise ValueError(f"the one-at-a-time sample needs 1 <= n_single and 2 x {n_single} "
                         f"x {workers} workers <= {len(items)} cases")
    before = [(False, items[i:i + 1]) for i in range(k)]
    after = [(False, items[i:i + 1]) for i in range(k, 2 * k)]
    s1 = run(before)
    b = run(plan(items, batch=True, workers=workers))
    s2 = run(after)
    return {"single_runs_s": _combined(s1[0], s2[0], len(before), len(after)),
            "batch_runs_s": b[0],
            "single_cpu_runs_s": _combined(s1[1], s2[1], len(before), len(after)),
            "batch_cpu_runs_s": b[1]}


def _place(rows, where: str, workers: int, run, items_of, n_single: int) -> None:
    """Append one row per backend of ``items_of`` measured with ``run(tasks)``."""
    for backend, items in items_of.items():
        rows.append({"where": where, "workers": workers, "backend": backend,
                     **_pair(run, items, workers, n_single)})


def ratios(rows) -> list[dict]:
    """Add the ratios of the module docstring to measured rows.

    Parameters
    ----------
    rows : list of dict
        As :func:`measure` builds them: ``where``, ``workers``, ``backend`` and the rates
        ``single_runs_s``, ``batch_runs_s``, ``single_cpu_runs_s``, ``batch_cpu_runs_s``
        (runs/s; the CPU ones None where not measured). The baselines are the rows measured
        in this process (``workers == 1`` and ``where`` starting with "1 core"), one per
        backend, the numpy one among them.

    Returns
    -------
    list of dict
        ``rows`` itself, each with ``batch_per_core_runs_s`` (runs/s), ``batch_over_single``,
        ``batch_over_single_cpu`` (None without CPU times), ``batch_over_1core_single`` (the
        same backend's baseline) and ``batch_over_1core_single_numpy``.
    """
    base = {r["backend"]: r["single_runs_s"] for r in rows
            if r["workers"] == 1 and r["where"].startswith("1 core")}
    for r in rows:
        r["batch_per_core_runs_s"] = r["batch_runs_s"] / r["workers"]
        r["batch_over_single"] = r["batch_runs_s"] / r["single_runs_s"]
        cpu = r.get("single_cpu_runs_s"), r.get("batch_cpu_runs_s")
        r["batch_over_single_cpu"] = None if None in cpu else cpu[1] / cpu[0]
        r["batch_over_1core_single"] = r["batch_runs_s"] / base[r["backend"]]
        r["batch_over_1core_single_numpy"] = r["batch_runs_s"] / base["numpy"]
    return rows


def measure(n: int, n_single: int, *, clusters: bool = True) -> tuple[list[dict], list[str], str]:
    """Measure the sweep's throughput, one at a time and batched, per step backend.

    Parameters
    ----------
    n : int
        Cases batched in each place (the bench's Lissajous, :data:`SPEC`).
    n_single : int
        One-at-a-time runs per worker before the batch, and as many after it; ``2 n_single
        workers`` must not exceed ``n``.
    clusters : bool
        Also measure on a local Dask cluster of every core and on a two-worker cluster on
        loopback (default); else in this process only.

    Returns
    -------
    rows : list of dict
        One per place and backend, the rates in runs/s with :func:`ratios` added.
    backends : list of str
        ``numpy``, and ``c`` where the C step is available.
    why : str
        Why the C step is not available, or "".
    """
    import gs_cstep

    why = gs_cstep.available()
    backends = [b for b in BACKENDS if b == "numpy" or not why]
    items_of = {b: _items(n, b) for b in backends}
    firsts = [items[0][1] for items in items_of.values()]   # one case per backend
    _warm(firsts)
    rows: list[dict] = []
    _place(rows, "1 core (in process)", 1, _rate_inline, items_of, n_single)
    if clusters:
        from distributed import Client, LocalCluster

        from tools.dask_loopback import loopback_cluster

        cores = os.cpu_count() or 1
        with LocalCluster(n_workers=cores, threads_per_worker=1, processes=True,
                          host="127.0.0.1", dashboard_address=None) as cluster, \
                Client(cluster) as client:
            client.run(_warm, firsts)
            _place(rows, f"all cores (local cluster, {cores} workers)", cores,
                   lambda t: _rate_client(client, t), items_of, n_single)
        with tempfile.TemporaryDirectory() as tmp, loopback_cluster(2, tmp) as address, \
                Client(address) as client:
            client.run(_warm, firsts)
            _place(rows, "Dask, 2 workers on loopback", 2, lambda t: _rate_client(client, t),
                   items_of, n_single)
    return ratios(rows), backends, why


def run(args) -> list[dict]:
    quick = getattr(args, "quick", False)
    n = 64 if quick else 1000
    n_single = 1 if quick else 4
    rows, backends, why = measure(n, n_single)
    print(f"sweep of {n} runs of the 30 s Lissajous (PI, output feedback, sector; per run wind, "
          f"model error, noise); one at a time: a sample of {n_single} per worker before the "
          f"batch and {n_single} after it; step backends: {', '.join(backends)}"
          + (f" (C step: {why})" if why else ""))
    print("| where | backend | one at a time, runs/s | batched, runs/s | batched per core, "
          "runs/s | batched / one at a time | the same in CPU time "
          "| batched / (1 core, one at a time, same backend) "
          "| batched / (1 core, one at a time, numpy) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        cpu = r["batch_over_single_cpu"]
        print(f"| {r['where']} | {r['backend']} | {r['single_runs_s']:.2f} | "
              f"{r['batch_runs_s']:.1f} | {r['batch_per_core_runs_s']:.1f} | "
              f"{r['batch_over_single']:.1f}x | {'' if cpu is None else f'{cpu:.1f}x'} | "
              f"{r['batch_over_1core_single']:.1f}x | "
              f"{r['batch_over_1core_single_numpy']:.1f}x |")
    return rows
