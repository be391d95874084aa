"""Replay benchmark (``gsq bench --only replay``): a synthetic one-hour 50 Hz tlog
(:mod:`tools.synthlog`, ``--quick``: 2 minutes) and every shared real log found in
``<repo>/../shared/logs``.

Per log: time to read it, to step the controller over it (with the setpoint mapping), to write
the CSV and the SET_ATTITUDE_TARGET tlog, the total, and the speed-up against the log's own
duration (position samples' span). The issue's target: one hour of 50 Hz in under a minute.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

SHARED_LOGS = Path(__file__).resolve().parents[1].parent / "shared" / "logs"
REAL_LOGS = ("arducopter-stabilize.tlog", "arducopter-stabilize.bin", "arduplane-quadplane.tlog",
             "px4-quad-sample.ulg", "arducopter-poshold-no-position.tlog")


def bench_one(name: str, path: Path, table, out_dir: Path) -> dict:
    from gs_core.controller import Controller
    from mavbridge.logs import read_log
    from mavbridge.replay import compare_targets, replay, write_csv, write_setpoint_tlog

    clock = time.perf_counter
    t0 = clock()
    try:
        log = read_log(path)
    except ValueError as e:
        return {"log": name, "refused": str(e).split(": ")[1]}
    t1 = clock()
    steps, stats = replay(Controller(table), log.position, log.yaw)
    theirs, _ = compare_targets(steps, log.targets, 500_000)
    t2 = clock()
    write_csv(out_dir / f"{name}.csv", steps, log.t0_us, theirs)
    t3 = clock()
    write_setpoint_tlog(out_dir / f"{name}.sp.tlog", steps, epoch_offset_us=log.epoch_offset_us or 0,
                        boot_origin_us=log.t0_us)
    t4 = clock()
    p = log.position.t_us
    span = (int(p[-1]) - int(p[0])) * 1e-6
    total = t4 - t0
    return {"log": name, "span_s": round(span, 1), "position_samples": len(log.position),
            "steps": len(steps), "read_s": round(t1 - t0, 3), "replay_s": round(t2 - t1, 3),
            "csv_s": round(t3 - t2, 3), "tlog_s": round(t4 - t3, 3), "total_s": round(total, 3),
            "speedup": round(span / total, 1) if total > 0 else None,
            "us_per_step": round((t2 - t1) / max(len(steps), 1) * 1e6, 1)}


def bench_cli(path: Path, table_path: Path, out_dir: Path) -> float:
    """Wall time of ``gsq replay LOG --table T -o CSV --tlog TLOG --quiet`` (in-process)."""
    from tools.cli import main

    t0 = time.perf_counter()
    rc = main(["replay", str(path), "--table", str(table_path), "-o", str(out_dir / "cli.csv"),
               "--tlog", str(out_dir / "cli.tlog"), "--quiet", "--no-progress"])
    if rc != 0:
        raise RuntimeError(f"gsq replay failed on {path} (exit {rc})")
    return time.perf_counter() - t0


def run(args) -> list[dict]:
    from gs_core.config import Config
    from gs_core.design import build_table
    from tools.synthlog import write_synthetic_tlog

    quick = getattr(args, "quick", False)
    duration = 120.0 if quick else 3600.0
    table = build_table(Config())[0]
    rows = []
    with tempfile.TemporaryDirectory(prefix="gsq-bench-replay-") as tmp:
        tmp = Path(tmp)
        syn = tmp / "synthetic.tlog"
        t0 = time.perf_counter()
        info = write_synthetic_tlog(syn, duration, 50.0)
        gen = time.perf_counter() - t0
        print(f"synthetic log: {duration:.0f} s at 50 Hz, {info.records} records, "
              f"{info.bytes / 1e6:.1f} MB (generated in {gen:.1f} s, not timed below)")
        rows.append(bench_one(f"synthetic-{duration:.0f}s-50Hz.tlog", syn, table, tmp))
        table.save(tmp / "table.npz")
        cli_s = bench_cli(syn, tmp / "table.npz", tmp)
        rows[0]["cli_total_s"] = round(cli_s, 3)
        rows[0]["cli_speedup"] = round(rows[0]["span_s"] / cli_s, 1)
        for name in REAL_LOGS:
            path = SHARED_LOGS / name
            if path.is_file():
                rows.append(bench_one(name, path, table, tmp))
    print("\nreplay = read log + step the core (and map setpoints) + write CSV + write tlog:")
    print("| log | span s | samples | steps | read s | replay s | CSV s | tlog s | total s | "
          "speed-up | us/step |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        if "refused" in r:
            print(f"| {r['log']} | refused: {r['refused']} |||||||||")
            continue
        print(f"| {r['log']} | {r['span_s']} | {r['position_samples']} | {r['steps']} | "
              f"{r['read_s']} | {r['replay_s']} | {r['csv_s']} | {r['tlog_s']} | {r['total_s']} | "
              f"{r['speedup']}x | {r['us_per_step']} |")
    syn_row = rows[0]
    print(f"\n`gsq replay` end to end on the synthetic log (CSV + tlog; the files are formatted in "
          f"a second process while the core steps): {syn_row['cli_total_s']:.1f} s, "
          f"{syn_row['cli_speedup']}x real time")
    if not quick:
        verdict = "meets" if syn_row["cli_total_s"] < 60 else "MISSES"
        print(f"one hour at 50 Hz: {verdict} the under-a-minute target "
              f"(phases one after the other: {syn_row['total_s']:.1f} s)")
    return rows
