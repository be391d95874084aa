"""``gsq replay``: feed a recorded flight through the controller and write what it would have sent.

Reads a MAVLink telemetry log (.tlog), an ArduPilot dataflash log (.bin) or a PX4 ULog (.ulg)
(docs/replay.md lists the messages and fields used), steps the core at its fixed dt on the log's
own timestamps (the observer predicts between samples; gaps longer than the stale timeout
reset the controller, as the bridge's failsafe would), and writes one CSV row per control step
(measurement, reference, u, sector, sigma, x_hat, SET_ATTITUDE_TARGET fields, and the vehicle's
own attitude targets where the log has them). Optional: a .tlog of the SET_ATTITUDE_TARGET
messages, a JSON summary, a figure. The same log and table give byte-identical files.

Examples::

    gsq replay flight.tlog --table table.npz -o flight.replay.csv --tlog flight.sp.tlog
    gsq replay log.ulg --table table.npz --reference path.csv --json summary.json --plot out.png
    gsq replay 00000002.BIN --table table.npz --config gsq.toml --stale-timeout 1.0

Exit codes: 0 replayed; 2 a user error or a log with nothing usable (one line on stderr).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

__all__ = ["register", "run"]


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "replay", help="replay a flight log (.tlog, .bin, .ulg) through the controller",
        description=__doc__.split("\n\n")[0] + "\n\n" + "\n\n".join(__doc__.split("\n\n")[1:]),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", metavar="LOG", help="the flight log (.tlog, .bin or .ulg)")
    g = p.add_argument_group("controller")
    g.add_argument("--table", required=True, metavar="NPZ", help="gain table (gsq design --out)")
    g.add_argument("--scheduler", choices=("fixed", "switch", "sector", "interp", "exact"),
                   help="gain scheduler (default: the table's)")
    g.add_argument("--force", action="store_true",
                   help="accept a schedule whose worst yaw deviation exceeds delta_crit")
    r = g.add_mutually_exclusive_group()
    r.add_argument("--reference", metavar="CSV",
                   help="reference trajectory (t, x, y, z, psi); t = 0 at the first position sample")
    r.add_argument("--hold-first", action="store_true",
                   help="hold the first measured position and yaw (the default)")
    g = p.add_argument_group("bridge settings (defaults: [bridge] of --config, else the bridge's)")
    g.add_argument("--config", metavar="TOML", help="project config; its [bridge] table is used")
    g.add_argument("--stale-timeout", type=float, metavar="S",
                   help="position age that stops and resets the controller (default 0.5 s)")
    g.add_argument("--hover-thrust", type=float, help="normalised hover thrust (default 0.5)")
    g.add_argument("--max-tilt-deg", type=float, help="setpoint tilt limit (default 35)")
    g.add_argument("--max-rate-dps", type=float, help="setpoint body-rate limit (default 220)")
    g.add_argument("--no-rates", action="store_true",
                   help="attitude and thrust only (type_mask 7), no body rates")
    g = p.add_argument_group("log")
    g.add_argument("--source", choices=("auto", "tlog", "dataflash", "ulog"), default="auto",
                   help="log format (default: from the file's first bytes)")
    g.add_argument("--position-source", default="auto", metavar="NAME",
                   help="LOCAL_POSITION_NED, ODOMETRY, GLOBAL_POSITION_INT (tlog); XKF1, NKF1, "
                        "POS (.bin); default: the first the log has")
    g.add_argument("--time-base", choices=("record", "vehicle"), default="record",
                   help="tlog: record stamps (when received, default) or the vehicle's "
                        "time_boot_ms")
    g.add_argument("--sysid", type=int, help="the vehicle's system id (tlog; default: detected)")
    g.add_argument("--targets", choices=("auto", "ATTITUDE_TARGET", "SET_ATTITUDE_TARGET"),
                   default="auto",
                   help="tlog: compare with the vehicle's ATTITUDE_TARGET or with the "
                        "SET_ATTITUDE_TARGET sent to it (e.g. by the bridge); default: the first "
                        "the log has")
    g.add_argument("--start", type=float, metavar="S",
                   help="start the controller at S seconds after the log's start (the grid "
                        "anchor; reference t = 0); default: the first position sample")
    g = p.add_argument_group("output")
    g.add_argument("-o", "--output", metavar="CSV",
                   help="setpoint CSV (default: ./<log name>.replay.csv)")
    g.add_argument("--tlog", metavar="PATH", help="also write the SET_ATTITUDE_TARGET messages")
    g.add_argument("--json", metavar="PATH", help="summary as JSON ('-' for stdout)")
    g.add_argument("--plot", metavar="PNG", help="path, reference, our attitude/thrust vs theirs")
    g.add_argument("--quiet", action="store_true", help="no summary on stdout")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


# -- helpers -----------------------------------------------------------------------------
def _mapping(args, g: float):
    from mavbridge.config import BridgeConfig
    from mavbridge.setpoint import SetpointMapping

    cfg = BridgeConfig.from_toml(args.config) if args.config else BridgeConfig()
    cfg = cfg.with_overrides(stale_timeout=args.stale_timeout, hover_thrust=args.hover_thrust,
                             max_tilt_deg=args.max_tilt_deg, max_rate_dps=args.max_rate_dps)
    mapping = SetpointMapping(hover_thrust=cfg.hover_thrust, g=g,
                              max_tilt=math.radians(cfg.max_tilt_deg),
                              max_rate=math.radians(cfg.max_rate_dps),
                              thrust_min=cfg.thrust_min, thrust_max=cfg.thrust_max,
                              send_rates=not args.no_rates)
    return cfg, mapping


class _Progress:
    """tqdm on stderr when it is a terminal (and not --no-progress), else nothing."""

    def __init__(self, enabled: bool) -> None:
        self.bar = None
        self.enabled = enabled and sys.stderr.isatty()

    def start(self, desc: str, total: float, unit: str) -> None:
        self.close()
        if not self.enabled:
            return
        try:
            from tqdm import tqdm
        except ImportError:  # pragma: no cover - tqdm is in the cli extra
            self.enabled = False
            return
        self.bar = tqdm(total=total, desc=desc, unit=unit, leave=False, file=sys.stderr,
                        dynamic_ncols=True)

    def to(self, n: float) -> None:
        if self.bar is not None:
            self.bar.update(n - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _fmt_counts(d: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in d.items())


def summarise(log, stats: dict, steps, comparison: dict, table, args, stale: float) -> dict:
    """The JSON summary (deterministic: no wall-clock times)."""
    stats = dict(stats)
    anchor = stats.pop("anchor_us", None)
    span = None
    if len(steps):
        span = [(int(steps.t_us[0]) - log.t0_us) * 1e-6, (int(steps.t_us[-1]) - log.t0_us) * 1e-6]
    return {
        "log": log.summary(),
        "table": {"path": str(args.table), "control": table.control, "dt": table.dt,
                  "sectors": table.n_sectors, "hash": table.content_hash},
        "reference": {"csv": str(args.reference)} if args.reference else "hold first sample",
        "stale_timeout_s": stale,
        "replay": {**stats, "steps_span_s": span,
                   "anchor_s": None if anchor is None else (anchor - log.t0_us) * 1e-6,
                   "predicted_steps": int(len(steps) - int(steps.new_meas.sum())) if len(steps) else 0},
        "their_targets": comparison,
    }


def print_summary(s: dict, outputs: list[str], elapsed: float, file=sys.stdout) -> None:
    lg, rp = s["log"], s["replay"]
    out = [f"gsq replay: {lg['path']} ({lg['format']}; time: {lg['time_base']})",
           f"  position: {lg['position_source']}",
           f"  yaw:      {lg['yaw_source']}"]
    if rp["steps_span_s"]:
        a, b = rp["steps_span_s"]
        out.append(f"  time span: {a:.3f} .. {b:.3f} s of the log ({b - a:.3f} s); "
                   f"log {lg['log_span_s']:.3f} s")
    out.append(f"  samples: {lg['position_samples']} position accepted, {rp['samples_used']} used, "
               f"{rp['samples_superseded']} superseded (> 1 per control period); "
               f"{lg['yaw_samples']} yaw")
    out.append(f"  steps: {rp['steps']} ({rp['predicted_steps']} predicted between samples) at "
               f"{1 / s['table']['dt']:.0f} Hz")
    rej = lg["rejected"]
    if rej:
        out.append("  rejected: " + "; ".join(f"{k}: {_fmt_counts(v)}" for k, v in rej.items()))
    else:
        out.append("  rejected: none")
    if rp["samples_dropped"]:
        out.append(f"  dropped at replay: {_fmt_counts(rp['samples_dropped'])}")
    out.append(f"  gaps (> {s['stale_timeout_s']:g} s stale timeout): {rp['gaps']}"
               + (f", longest {rp['gap_longest_s']:.3f} s, total {rp['gap_total_s']:.3f} s"
                  if rp["gaps"] else "")
               + f"; controller resets {rp['resets']}")
    if rp["refused_steps"]:
        out.append(f"  refused steps: {_fmt_counts(rp['refused_steps'])}")
    if rp["steps_with_stale_yaw"]:
        out.append(f"  steps with a yaw older than the stale timeout: {rp['steps_with_stale_yaw']} "
                   f"(oldest {rp['max_yaw_age_s']:.3f} s)")
    cmp_ = s["their_targets"]
    if cmp_:
        parts = []
        for ax in ("roll", "pitch", "yaw", "thrust"):
            c = cmp_.get(ax, {"n": 0})
            if not c["n"]:
                parts.append(f"{ax} n/a")
            elif ax == "thrust":
                parts.append(f"thrust rms {c['rms']:.3f} max {c['max_abs']:.3f}")
            else:
                parts.append(f"{ax} rms {math.degrees(c['rms']):.2f} deg max "
                             f"{math.degrees(c['max_abs']):.2f} deg")
        out.append(f"  ours - theirs ({lg['targets_source']}): " + ", ".join(parts))
    else:
        out.append("  their targets: none in the log")
    for n in lg["notes"]:
        out.append(f"  note: {n}")
    out.append(f"  wrote: {', '.join(outputs)} ({elapsed:.2f} s)")
    print("\n".join(out), file=file)


def plot(path, log, steps, theirs, s: dict) -> None:
    """Measured path and reference (top view and z), our roll/pitch, yaw and thrust vs theirs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    t = (steps.t_us - log.t0_us) * 1e-6
    tp = (log.position.t_us - log.t0_us) * 1e-6
    # break the lines where the controller was stopped (gaps)
    cut = np.nonzero(np.diff(steps.t_us) > 1.5 * round(s["table"]["dt"] * 1e6))[0] + 1
    t = np.insert(t, cut, np.nan)
    ref = np.insert(steps.ref, cut, np.nan, axis=0)
    theirs = np.insert(theirs, cut, np.nan, axis=0)
    fig, ax = plt.subplots(2, 3, figsize=(15, 8))
    a = ax[0, 0]
    a.plot(log.position.pos[:, 0], log.position.pos[:, 1], ".", ms=2, label="measured")
    a.plot(ref[:, 0], ref[:, 1], "k--", lw=1, label="reference")
    a.set_xlabel("x east [m]"), a.set_ylabel("y north [m]"), a.set_aspect("equal", "datalim")
    a.legend(fontsize=8), a.set_title("path (ENU)")
    a = ax[0, 1]
    a.plot(tp, log.position.pos[:, 2], ".", ms=2, label="measured z")
    a.plot(t, ref[:, 2], "k--", lw=1, label="reference z")
    a.set_xlabel("t [s]"), a.set_ylabel("z up [m]"), a.legend(fontsize=8)
    panels = [(ax[0, 2], 3, "thrust [0..1]", 1.0), (ax[1, 0], 0, "roll [deg]", 180 / math.pi),
              (ax[1, 1], 1, "pitch [deg]", 180 / math.pi), (ax[1, 2], 2, "yaw [deg]", 180 / math.pi)]
    ours = np.insert(np.column_stack([steps.euler, steps.thrust]), cut, np.nan, axis=0)
    for a, c, label, k in panels:
        a.plot(t, ours[:, c] * k, lw=0.8, label="ours")
        if np.isfinite(theirs[:, c]).any():
            a.plot(t, theirs[:, c] * k, lw=0.8, label="theirs")
        a.set_xlabel("t [s]"), a.set_ylabel(label), a.legend(fontsize=8)
    fig.suptitle(f"gsq replay: {Path(s['log']['path']).name} ({s['log']['position_source'].split(' (')[0]})")
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})
    plt.close(fig)


# -- the command -------------------------------------------------------------------------
def run(args) -> int:
    from gs_core.controller import Controller
    from gs_core.table import GainTable
    from mavbridge import logs
    from mavbridge.replay import OutputWriter, compare_targets, replay
    from tools.cli import UserError

    t_start = time.perf_counter()
    table = GainTable.load(args.table)
    cfg, mapping = _mapping(args, table.params.g)
    stale = cfg.stale_timeout
    scheduler = args.scheduler or table.config.schedule.scheduler
    ctl = Controller(table, feedback="output", scheduler=scheduler, force=args.force)
    if ctl.schedule_warning:
        print(f"gsq replay: warning: {ctl.schedule_warning}", file=sys.stderr)
    reference = None
    if args.reference:
        from gs_core.reference import CsvTrajectory

        reference = CsvTrajectory(args.reference).output
    out_csv = Path(args.output) if args.output else Path(Path(args.log).name + ".replay.csv")
    for p in (out_csv, args.tlog, args.json if args.json != "-" else None, args.plot):
        if p and Path(p).resolve() == Path(args.log).resolve():
            raise UserError(f"output {p} would overwrite the log")

    prog = _Progress(not args.no_progress)
    writer = None
    try:
        prog.start("reading", 1.0, "log")
        log = logs.read_log(args.log, source=args.source, position_source=args.position_source,
                            time_base=args.time_base, sysid=args.sysid, targets=args.targets,
                            progress=prog.to)
        anchor = None
        if args.start is not None:
            if not (math.isfinite(args.start) and args.start >= 0):
                raise UserError(f"--start {args.start}: must be a time >= 0 s")
            anchor = log.t0_us + int(round(args.start * 1e6))
        max_age_us = int(round(stale * 1e6))
        # long logs: format the files in a second process while the core steps
        parallel = len(log.position) > 20000 and (os.cpu_count() or 1) > 1
        writer = OutputWriter(out_csv, args.tlog, t0_us=log.t0_us, parallel=parallel,
                              tlog={"epoch_offset_us": log.epoch_offset_us or 0,
                                    "boot_origin_us": log.t0_us, "target_system": log.sysid or 1})

        def on_chunk(chunk, anchor_us):
            writer.add(chunk, anchor_us, compare_targets(chunk, log.targets, max_age_us)[0])

        prog.start("replaying", len(log.position), "sample")
        steps, stats = replay(ctl, log.position, log.yaw, reference, stale_timeout=stale,
                              mapping=mapping, anchor_us=anchor, progress=prog.to,
                              on_chunk=on_chunk, chunk=10000)
        prog.close()
        writer.close()
    finally:
        prog.close()
        if writer is not None:
            writer.close()
    if len(steps) == 0:
        for p in (out_csv, args.tlog):
            if p:
                Path(p).unlink(missing_ok=True)
        why = _fmt_counts(stats["samples_dropped"]) or "no step could run"
        raise UserError(f"{args.log}: nothing to replay: no control step ran ({why})")
    theirs, comparison = compare_targets(steps, log.targets, max_age_us)
    s = summarise(log, stats, steps, comparison, table, args, stale)
    outputs = [f"{out_csv} ({len(steps)} rows)"]
    if args.tlog:
        outputs.append(f"{args.tlog} ({len(steps)} SET_ATTITUDE_TARGET)")
    s["outputs"] = {"csv": str(out_csv), "tlog": args.tlog, "plot": args.plot}
    if args.json:
        text = json.dumps(s, indent=2, sort_keys=True)
        if args.json == "-":
            print(text)
        else:
            Path(args.json).write_text(text + "\n")
            outputs.append(str(args.json))
    if args.plot:
        plot(args.plot, log, steps, theirs, s)
        outputs.append(str(args.plot))
    if not args.quiet:
        print_summary(s, outputs, time.perf_counter() - t_start,
                      file=sys.stderr if args.json == "-" else sys.stdout)
    return 0
