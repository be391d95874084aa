"""Step backends side by side (docs/backend.md): ``Controller.step`` of the numpy core and of
the compiled C step (gs_cstep) on the same inputs, round robin, and the offline 30 s Lissajous
(``gsq simulate --scenario lissajous``: plant RK4 at 1 kHz, core at 100 Hz, PI, output
feedback, sector) with each backend: all numpy (plant and core in Python, as without a C
compiler), the numpy core with the plant's RK4 in C, and the C step with the plant's RK4 in C;
and the profile model's step (a vehicle-profile table: the state predictor over the delay) on
both backends, for the shipped px4-sih profile and the 0.3 s example profile of docs/."""
from __future__ import annotations

import contextlib
import os
import time

import numpy as np


@contextlib.contextmanager
def _disabled(on: bool):
    """GSQ_CSTEP_DISABLE for the duration (the C plant integrator reads it per call)."""
    from gs_cstep import DISABLE_ENV

    old = os.environ.get(DISABLE_ENV)
    if on:
        os.environ[DISABLE_ENV] = "1"
    try:
        yield
    finally:
        if on:
            if old is None:
                del os.environ[DISABLE_ENV]
            else:
                os.environ[DISABLE_ENV] = old


def bench_steps(tables: dict, backends: list[str], reps: int, block: int) -> list[dict]:
    from gs_core.controller import Controller
    from gs_cstep import CController

    from tools.bench_core import _inputs, step_rows, time_steps

    modes = [("pi", "output"), ("p", "output"), ("pi", "state")]
    klass = {"numpy": Controller, "c": CController}
    ctrls = {(c, fb, b): klass[b](tables[c], feedback=fb, scheduler="sector")
             for c, fb in modes for b in backends}
    inputs = {fb: _inputs(block, fb) for fb in ("state", "output")}
    samples = time_steps(ctrls, {m: inputs[m[1]] for m in ctrls}, reps)
    rows = step_rows(samples, ("control", "feedback", "backend"))
    base = {(r["control"], r["feedback"]): r["median_us"] for r in rows if r["backend"] == "numpy"}
    for r in rows:
        r["numpy_over_this"] = round(base[(r["control"], r["feedback"])] / r["median_us"], 1)
    return rows


#: the profile tables of the profile rows: shipped profile or example file (docs/)
PROFILES = (("px4-sih", "px4-sih"), ("0.3 s example", "vehicle-profile-0.3.example.toml"))


def bench_profile_steps(backends: list[str], reps: int, block: int) -> list[dict]:
    """Controller.step of profile tables (PI, output feedback y (6,), sector) by backend, with
    the hover reference (4,) and with the full reference (16,) of the feed-forward given
    ahead by the delay (``preview``, as gsq fly runs it)."""
    from pathlib import Path

    from gs_core.config import Config
    from gs_core.controller import Controller
    from gs_core.design import build_table
    from gs_core.reference import make_scenario
    from gs_core.vehicle_profile import resolve_profile
    from gs_cstep import CController

    from tools.bench_core import step_rows, time_steps

    docs = Path(__file__).resolve().parent.parent / "docs"
    klass = {"numpy": Controller, "c": CController}
    ctrls, inputs = {}, {}
    circle = make_scenario("circle-tangent")
    for name, ref in PROFILES:
        prof = resolve_profile(str(docs / ref) if ref.endswith(".toml") else ref)
        table = build_table(Config(), profile=prof)[0]
        p = table.params
        for ff in (False, True):
            ys, rs = [], []
            for k in range(block):
                t = 0.01 * k
                o = circle.output(t)
                ys.append(np.array([o[0], o[1], o[2], 0.0, 0.0, o[3]]) + 0.01)
                rs.append(circle.full(t + table.model.n_delay * table.dt, p) if ff else o)
            for b in backends:
                key = (name, "full, preview" if ff else "hover (4,)", b)
                ctrls[key] = klass[b](table, feedback="output", scheduler="sector", preview=ff)
                inputs[key] = (ys, rs)
    samples = time_steps(ctrls, inputs, reps)
    rows = step_rows(samples, ("profile", "reference", "backend"))
    base = {(r["profile"], r["reference"]): r["median_us"] for r in rows if r["backend"] == "numpy"}
    for r in rows:
        r["numpy_over_this"] = round(base[(r["profile"], r["reference"])] / r["median_us"], 1)
    return rows


def bench_lissajous(table, cases: list[tuple[str, str]], reps: int) -> list[dict]:
    from gs_core.controller import Controller
    from gs_core.reference import make_scenario
    from gs_cstep import CController
    from sim.closed_loop import simulate

    klass = {"numpy": Controller, "c": CController}
    rtf = {c: [] for c in cases}
    u_ref = None
    for _ in range(reps):  # interleaved
        for core, plant in cases:
            with _disabled(plant == "python"):
                ctl = klass[core](table, feedback="output", scheduler="sector")
                t0 = time.perf_counter()
                res = simulate(ctl, make_scenario("lissajous"))
                wall = time.perf_counter() - t0
            assert not res.diverged and res.t_end >= 30.0
            if u_ref is None:
                u_ref = res.u
            # every backend flies the same flight (bit for bit where numpy runs OpenBLAS' FMA
            # kernel, docs/backend.md)
            assert np.abs(res.u - u_ref).max() <= 1e-9
            rtf[(core, plant)].append(res.t_end / wall)
    return [{"core": c, "plant_rk4": p, "realtime_factor_median": round(float(np.median(v)), 1),
             "realtime_factor_min": round(float(np.min(v)), 1), "runs": reps}
            for (c, p), v in rtf.items()]


def run(args) -> list[dict]:
    import gs_cstep
    from gs_core.config import Config
    from gs_core.design import build_table

    quick = getattr(args, "quick", False)
    why = gs_cstep.available()
    backends = ["numpy"] if why else ["numpy", "c"]
    if why:
        print(f"(C step unavailable: {why}; numpy rows only)")
    tables = {c: build_table(Config().replace(design={"control": c}))[0] for c in ("p", "pi")}
    steps = bench_steps(tables, backends, reps=2 if quick else 6, block=300 if quick else 1000)
    print("Controller.step by backend, sector scheduler, microseconds per step (one measurement "
          "per step; numpy/this = the numpy core's median over this one's):")
    print("| control | feedback | backend | median | p99 | numpy/this |")
    print("|---|---|---|---:|---:|---:|")
    for r in steps:
        print(f"| {r['control']} | {r['feedback']} | {r['backend']} | {r['median_us']:.2f} | "
              f"{r['p99_us']:.2f} | {r['numpy_over_this']:.1f} |")
    prof = bench_profile_steps(backends, reps=2 if quick else 6, block=200 if quick else 600)
    print("\nthe profile model's step (PI, output feedback y (6,), sector; the state predictor over "
          "the profile's delay) by backend, microseconds per step:")
    print("| profile | reference | backend | median | p99 | numpy/this |")
    print("|---|---|---|---:|---:|---:|")
    for r in prof:
        print(f"| {r['profile']} | {r['reference']} | {r['backend']} | {r['median_us']:.2f} | "
              f"{r['p99_us']:.2f} | {r['numpy_over_this']:.1f} |")
    cases = [("numpy", "python")] + ([] if why else [("numpy", "c"), ("c", "c")])
    liss = bench_lissajous(tables["pi"], cases, reps=1 if quick else 5)
    print("\noffline 30 s Lissajous (plant RK4 1 kHz, core 100 Hz, PI, output, sector), "
          "real-time factor:")
    print("| core step | plant RK4 | median | min |")
    print("|---|---|---:|---:|")
    for r in liss:
        print(f"| {r['core']} | {r['plant_rk4']} | {r['realtime_factor_median']:.0f}x | "
              f"{r['realtime_factor_min']:.0f}x |")
    return [{"step": steps}, {"profile_step": prof}, {"lissajous": liss}]
