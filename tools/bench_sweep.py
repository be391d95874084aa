"""Sweep throughput (``gsq bench --only sweep``): runs per second of the 30 s Lissajous (PI,
output feedback, sector scheduler, plant 1 kHz, core 100 Hz; per run its own wind, model error,
noise and seed), one at a time vs batched (:mod:`sim.batch`), on 1 core (this process), on
every core (a local Dask cluster) and on a two-worker Dask cluster on loopback (real
``dask scheduler`` / ``dask worker`` processes), side by side in one run.

Every number is measured through the sweep's own task body (:func:`tools.sweep.run_task`:
case set-up, the run, the metrics). The batched rows run all ``--quick``-dependent N cases
(1,000 by default); the one-at-a-time rows run a sample (4 per worker; each run takes about as
long as any other, so the rate of a sample is the rate of the sweep). Designing the table is
left out (each worker designs it once before the clock starts).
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


def _items(n: int) -> list:
    from tools.sweep_spec import parse_spec

    spec = dict(SPEC, sweep={"seed": 1, "repeat": n})
    return [(c.key, c.argv) for c in parse_spec(spec, where="bench").cases()]


def _warm(argv) -> int:
    """Design the table of ``argv`` in this process (outside the timed part)."""
    from tools.sweep import _design, parse_case

    _design(parse_case(argv))
    return os.getpid()


def _rate_inline(tasks) -> float:
    from tools.sweep import run_task

    n = sum(len(t[1]) for t in tasks)
    t0 = time.perf_counter()
    for t in tasks:
        run_task(t)
    return n / (time.perf_counter() - t0)


def _rate_client(client, tasks) -> float:
    from distributed import wait

    from tools.sweep import run_task

    n = sum(len(t[1]) for t in tasks)
    t0 = time.perf_counter()
    futs = [client.submit(run_task, t, pure=False) for t in tasks]
    wait(futs)
    for f in futs:
        f.result()
    return n / (time.perf_counter() - t0)


def _pair(run, items, workers: int, n_single: int):
    """(one-at-a-time runs/s, batched runs/s) with ``run(tasks)``."""
    from tools.sweep_batch import plan

    singles = [(False, items[i:i + 1]) for i in range(n_single * workers)]
    return run(singles), run(plan(items, batch=True, workers=workers))


def run(args) -> list[dict]:
    from distributed import Client, LocalCluster

    from tools.dask_loopback import loopback_cluster

    quick = getattr(args, "quick", False)
    n = 64 if quick else 1000
    n_single = 1 if quick else 4
    items = _items(n)
    cores = os.cpu_count() or 1
    _warm(items[0][1])
    rows = []
    s, b = _pair(_rate_inline, items, 1, n_single)
    rows.append({"where": "1 core (in process)", "workers": 1, "single_runs_s": s,
                 "batch_runs_s": b})
    with LocalCluster(n_workers=cores, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as client:
        client.run(_warm, items[0][1])
        s, b = _pair(lambda t: _rate_client(client, t), items, cores, n_single)
    rows.append({"where": f"all cores (local cluster, {cores} workers)", "workers": cores,
                 "single_runs_s": s, "batch_runs_s": b})
    with tempfile.TemporaryDirectory() as tmp, loopback_cluster(2, tmp) as address, \
            Client(address) as client:
        client.run(_warm, items[0][1])
        s, b = _pair(lambda t: _rate_client(client, t), items, 2, n_single)
    rows.append({"where": "Dask, 2 workers on loopback", "workers": 2, "single_runs_s": s,
                 "batch_runs_s": b})
    base = rows[0]["single_runs_s"]
    print(f"sweep of {n} runs of the 30 s Lissajous (PI, output feedback, sector; per run wind, "
          f"model error, noise); one at a time: a sample of {n_single} per worker")
    print("| where | one at a time, runs/s | batched, runs/s | batched / one at a time | "
          "batched / (1 core, one at a time) |")
    print("|---|---:|---:|---:|---:|")
    for r in rows:
        r["batch_over_single"] = r["batch_runs_s"] / r["single_runs_s"]
        r["batch_over_1core_single"] = r["batch_runs_s"] / base
        print(f"| {r['where']} | {r['single_runs_s']:.2f} | {r['batch_runs_s']:.1f} | "
              f"{r['batch_over_single']:.1f}x | {r['batch_over_1core_single']:.1f}x |")
    return rows
