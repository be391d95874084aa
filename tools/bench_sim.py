"""Offline simulation benchmark: real-time factor of the 30 s Lissajous (plant RK4 at 1 kHz,
core at 100 Hz, PI output feedback, sector scheduler), with the core step's share."""
from __future__ import annotations

import time

import numpy as np


def run(args) -> list[dict]:
    from gs_core.config import Config
    from gs_core.controller import Controller
    from gs_core.design import build_table
    from gs_core.reference import make_scenario
    from sim.closed_loop import simulate

    table, _ = build_table(Config())
    reps = 1 if getattr(args, "quick", False) else 5
    rows = []
    for feedback in ("output", "state"):
        rtf = []
        for _ in range(reps):
            ctl = Controller(table, feedback=feedback, scheduler="sector")
            t0 = time.perf_counter()
            res = simulate(ctl, make_scenario("lissajous"))
            wall = time.perf_counter() - t0
            assert not res.diverged
            rtf.append(res.t_end / wall)
        rows.append({"feedback": feedback, "realtime_factor_median": float(np.median(rtf)),
                     "realtime_factor_min": float(np.min(rtf)), "runs": reps})
    print("gsq simulate --scenario lissajous (30 s, plant 1 kHz, core 100 Hz, PI, sector):")
    print("| feedback | real-time factor (median) | min |")
    print("|---|---:|---:|")
    for r in rows:
        print(f"| {r['feedback']} | {r['realtime_factor_median']:.0f}x | {r['realtime_factor_min']:.0f}x |")
    return rows
