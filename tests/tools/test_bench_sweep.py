"""``gsq bench --only sweep``'s measurement: one-at-a-time samples on both sides of the batch,
CPU-time rates in process, and the ratios of the table."""
from __future__ import annotations

import math

import pytest

from tools.bench_sweep import _combined, measure, ratios


def test_combined_rate_is_runs_over_total_time():
    # 2 runs at 1 run/s (2 s) and 2 at 2 runs/s (1 s): 4 runs in 3 s
    assert _combined(1.0, 2.0, 2, 2) == pytest.approx(4.0 / 3.0)
    assert _combined(1.0, None, 2, 2) is None


def test_ratios_of_rows():
    rows = [
        {"where": "1 core", "workers": 1, "backend": "numpy", "single_runs_s": 2.0,
         "batch_runs_s": 100.0, "single_cpu_runs_s": 2.5, "batch_cpu_runs_s": 150.0},
        {"where": "1 core", "workers": 1, "backend": "c", "single_runs_s": 4.0,
         "batch_runs_s": 120.0, "single_cpu_runs_s": None, "batch_cpu_runs_s": None},
        {"where": "2 workers", "workers": 2, "backend": "numpy", "single_runs_s": 1.0,
         "batch_runs_s": 160.0, "single_cpu_runs_s": None, "batch_cpu_runs_s": None},
        # a local cluster of one worker (a 1-CPU machine) is not the in-process baseline
        {"where": "all cores (local cluster, 1 workers)", "workers": 1, "backend": "numpy",
         "single_runs_s": 0.5, "batch_runs_s": 40.0, "single_cpu_runs_s": None,
         "batch_cpu_runs_s": None},
    ]
    ratios(rows)
    one, c, two, local = rows
    assert local["batch_over_1core_single"] == 20.0 and local["batch_over_single"] == 80.0
    assert one["batch_over_single"] == 50.0 and one["batch_over_single_cpu"] == 60.0
    assert c["batch_over_single_cpu"] is None
    assert c["batch_over_1core_single"] == 30.0 and c["batch_over_1core_single_numpy"] == 60.0
    assert two["batch_per_core_runs_s"] == 80.0
    assert two["batch_over_single"] == 160.0
    assert two["batch_over_1core_single"] == 80.0   # against the 1-core numpy sample


def test_measure_in_process_runs_real_sweep_tasks():
    rows, backends, why = measure(4, 1, clusters=False)
    assert [r["backend"] for r in rows] == backends
    assert backends[0] == "numpy" and (why != "") == ("c" not in backends)
    for r in rows:
        assert r["workers"] == 1 and r["where"].startswith("1 core")
        for key in ("single_runs_s", "batch_runs_s", "single_cpu_runs_s", "batch_cpu_runs_s"):
            assert math.isfinite(r[key]) and r[key] > 0, key
        assert r["batch_over_single"] == r["batch_runs_s"] / r["single_runs_s"]
        assert r["batch_over_single_cpu"] == r["batch_cpu_runs_s"] / r["single_cpu_runs_s"]


def test_measure_refuses_a_sample_larger_than_the_cases():
    with pytest.raises(ValueError, match="one-at-a-time sample needs"):
        measure(3, 2, clusters=False)
