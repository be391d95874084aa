"""Core benchmarks: ``Controller.step`` per mode, cost per switch, table build time."""
from __future__ import annotations

import math
import time

import numpy as np


def time_steps(ctrls: dict, inputs: dict, reps: int) -> dict:
    """Per-step times (ns) of each controller of ``ctrls`` on its ``inputs[key] = (ys, rs)``,
    ``reps`` times round robin (every case sees the same machine load), reset before each pass."""
    samples = {m: [] for m in ctrls}
    clock = time.perf_counter_ns
    for _ in range(reps):
        for m, ctl in ctrls.items():
            ctl.reset()
            ys, rs = inputs[m]
            out = samples[m]
            for y, r in zip(ys, rs):
                t0 = clock()
                ctl.step(y, r)
                out.append(clock() - t0)
    return samples


def step_rows(samples: dict, names: tuple, extra=None) -> list[dict]:
    """One row per case of :func:`time_steps`' ``samples``: its key's parts under ``names``,
    ``extra(key)``'s fields, then the median and p99 step time in us (the first 10 steps of
    each case, the warm-up, left out)."""
    rows = []
    for m, ns in samples.items():
        med, p99 = _percentiles(ns[10:])
        row = dict(zip(names, m))
        if extra is not None:
            row.update(extra(m))
        row.update(median_us=round(med, 2), p99_us=round(p99, 2))
        rows.append(row)
    return rows


def _percentiles(ns: list[int]) -> tuple[float, float]:
    a = np.array(ns) / 1000.0
    return float(np.median(a)), float(np.percentile(a, 99))


def _inputs(n: int, feedback: str) -> tuple[list, list]:
    """A circle with tangent yaw (one turn per 20 s) as measurement/reference sequence."""
    ys, rs = [], []
    for k in range(n):
        t = 0.01 * k
        w = 2 * math.pi / 20
        p = (5 * math.sin(w * t), -5 * math.cos(w * t), 2.0, w * t)
        r = np.array(p)
        if feedback == "output":
            y = np.array(p) + 0.01
        else:
            y = np.zeros(12)
            y[[0, 1, 2, 5]] = p
        ys.append(y)
        rs.append(r)
    return ys, rs


def bench_steps(tables: dict, reps: int, block: int) -> list[dict]:
    from gs_core.controller import Controller

    modes = [(c, fb, s) for c in ("p", "pi") for fb in ("state", "output")
             for s in ("fixed", "switch", "sector", "interp", "exact")]
    ctrls = {}
    for c, fb, s in modes:
        table = tables[(c, "fine" if s == "switch" else "sector")]
        ctrls[(c, fb, s)] = Controller(table, feedback=fb, scheduler=s, force=True)
    inputs = {fb: _inputs(block, fb) for fb in ("state", "output")}
    samples = time_steps(ctrls, {m: inputs[m[1]] for m in modes}, reps)
    return step_rows(samples, ("control", "feedback", "scheduler"))


def bench_switch_cost(table_fine, n: int) -> dict:
    from gs_core.schedule import OnlineSwitchScheduler
    from gs_core.schedule import SwitchScheduler

    tol = math.pi / 6
    res = {}
    for name, sch in (("table", SwitchScheduler(table_fine, psi_tol=tol)),
                      ("online", OnlineSwitchScheduler(table_fine, psi_tol=tol))):
        sch.update(0.0)
        ts = []
        for k in range(1, n + 1):
            psi = k * (tol + 0.01)  # every call is a switch
            t0 = time.perf_counter_ns()
            sch.update(psi)
            ts.append(time.perf_counter_ns() - t0)
        assert sch.switches == n
        res[name] = _percentiles(ts)[0]
    return {"table_switch_us": round(res["table"], 2), "online_switch_us": round(res["online"], 1),
            "ratio_online_over_table": round(res["online"] / res["table"], 1)}


def bench_profile_step(reps: int, block: int, delays=(0.2, 0.3)) -> list[dict]:
    """Controller.step of the profile model (predictor over the delay) vs the thesis model,
    PI, sector, output feedback, with and without the full (feedforward) reference; round
    robin so that every case sees the same load. Ratios are to the thesis model's median."""
    from gs_core.config import Config
    from gs_core.controller import Controller
    from gs_core.design import build_table
    from gs_core.reference import make_scenario
    from gs_core.vehicle_profile import AxisResponse, VehicleProfile

    cases = {"thesis": build_table(Config())[0]}
    for d in delays:
        prof = VehicleProfile(name=f"bench-{d}", hover_thrust=0.39, angle_boost=True,
                              roll=AxisResponse(8.0, 0.9, d), pitch=AxisResponse(8.0, 0.9, d),
                              yaw=AxisResponse(5.0, 1.0, d))
        cases[f"profile {d:g} s"] = build_table(Config(), profile=prof)[0]
    traj = make_scenario("circle-tangent")
    ctrls, inputs = {}, {}
    for name, table in cases.items():
        c = Controller(table)
        for ff in (False, True):
            ctrls[(name, ff)] = c
            ys, rs = [], []
            for k in range(block):
                t = 0.01 * k
                full = traj.full(t, c.params)
                x = full[:12]
                y = x[[0, 1, 2, 5]] if table.model_kind == "thesis" else x[[0, 1, 2, 3, 4, 5]]
                ys.append(np.array(y) + 0.001)
                rs.append(full if ff else np.asarray(traj.output(t)))
            inputs[(name, ff)] = (ys, rs)
    samples = time_steps(ctrls, inputs, reps)
    rows = step_rows(samples, ("model", "feedforward"), lambda m: {"n_delay": ctrls[m].n_delay})
    base = {r["feedforward"]: r["median_us"] for r in rows if r["model"] == "thesis"}
    for r in rows:
        r["ratio"] = round(r["median_us"] / base[r["feedforward"]], 2)
    return rows


def bench_build(cfg, sizes=(12, 36, 360)) -> list[dict]:
    from gs_core.design import build_table

    rows = []
    for n in sizes:
        t0 = time.perf_counter()
        build_table(cfg, 2 * math.pi / n)
        rows.append({"sectors": n, "build_s": round(time.perf_counter() - t0, 3)})
    return rows


def run(args) -> list[dict]:
    from gs_core.config import Config
    from gs_core.design import build_table

    quick = getattr(args, "quick", False)
    cfgs = {c: Config().replace(design={"control": c}) for c in ("p", "pi")}
    tables = {}
    for c, cfg in cfgs.items():
        tables[(c, "sector")] = build_table(cfg)[0]
        tables[(c, "fine")] = build_table(cfg, cfg.schedule.switch_resolution)[0]
    rows = bench_steps(tables, reps=2 if quick else 6, block=300 if quick else 1000)
    print("Controller.step, microseconds per step (one measurement per step):")
    print(f"| control | feedback | {'scheduler':9} | median | p99 |")
    print("|---|---|---|---:|---:|")
    for r in rows:
        print(f"| {r['control']} | {r['feedback']} | {r['scheduler']:9} | {r['median_us']:.1f} | {r['p99_us']:.1f} |")
    sw = bench_switch_cost(tables[("pi", "fine")], 20 if quick else 100)
    print(f"\ncost per switch (switch scheduler, PI): table lookup {sw['table_switch_us']} us, "
          f"online Riccati {sw['online_switch_us']} us: online/table = {sw['ratio_online_over_table']}x")
    prof = bench_profile_step(reps=2 if quick else 6, block=300 if quick else 1000)
    print("\nController.step, thesis model vs profile model (PI, sector, output feedback; "
          "microseconds per step, ratio to the thesis model):")
    print("| model | feedforward | n_delay | median | p99 | ratio |")
    print("|---|---|---:|---:|---:|---:|")
    for r in prof:
        print(f"| {r['model']} | {'yes' if r['feedforward'] else 'no'} | {r['n_delay']} | "
              f"{r['median_us']:.1f} | {r['p99_us']:.1f} | {r['ratio']:.2f} |")
    build = bench_build(cfgs["pi"], (12, 36) if quick else (12, 36, 360))
    print("\ntable build time (PI, all checks): " +
          ", ".join(f"{b['sectors']} sectors {b['build_s']} s" for b in build))
    return [{"step": rows}, {"switch": sw}, {"profile_step": prof}, {"build": build}]
