"""``gsq replay``: feed a recorded flight through the controller and write what it would have sent.

Reads a MAVLink telemetry log (.tlog), an ArduPilot dataflash log (.bin) or a PX4 ULog (.ulg)
(docs/replay.md lists the messages and fields used), steps the core at its fixed dt on the log's
own timestamps (the observer predicts between samples; gaps longer than the stale timeout
reset the controller, as the bridge's failsafe would), and writes one CSV row per control step
(measurement, reference, u, sector, sigma, x_hat, SET_ATTITUDE_TARGET fields, and the vehicle's
own attitude targets where the log has them). Optional: a .tlog of the SET_ATTITUDE_TARGET
messages, a JSON summary, a figure. The same log and table give byte-identical files.

Reference: --reference CSV if given, else the log's own position target (tlog
SET_POSITION_TARGET_LOCAL_NED / POSITION_TARGET_LOCAL_NED, .bin PSCN/PSCE/PSCD, .ulg
trajectory_setpoint), else the first sample held; the summary says which. With the log's target,
the controller starts where the vehicle starts flying it and commands are compared only over
the segments where it flew it (GUIDED/OFFBOARD, armed, in the air, target fresh).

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

import numpy as np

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
    from tools.step_backend import add_step_backend_option

    # numpy by default: a replay is byte-identical run to run and across machines with it
    add_step_backend_option(g, default="numpy")
    r = g.add_mutually_exclusive_group()
    r.add_argument("--reference", metavar="CSV",
                   help="reference trajectory (t, x, y, z, psi); t = 0 at the first position sample")
    r.add_argument("--log-target", nargs="?", const="auto", metavar="NAME",
                   help="the log's own position target as the reference (the default when the "
                        "log has one): POSITION_TARGET_LOCAL_NED, SET_POSITION_TARGET_LOCAL_NED "
                        "(tlog), PSCN/PSCE/PSCD (.bin), trajectory_setpoint (.ulg); no NAME: "
                        "the one setting the most of x, y, z, yaw")
    r.add_argument("--hold-first", action="store_true",
                   help="hold the first measured position and yaw (the default for a log "
                        "without a position target)")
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
    g.add_argument("--time-base", choices=("auto", "record", "vehicle"), default="auto",
                   help="tlog: record stamps (when received) or the vehicle's time_boot_ms; "
                        "auto (default): the vehicle's when its clock ran more than 10 %% off "
                        "the record clock (a sped-up SITL), else the record stamps")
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


def _fmt_cmp(cmp_: dict) -> str:
    parts = []
    for ax in ("roll", "pitch", "yaw", "thrust"):
        if ax not in cmp_:
            continue
        c = cmp_[ax]
        if not c["n"]:
            parts.append(f"{ax} n/a")
        elif ax == "thrust":
            parts.append(f"thrust rms {c['rms']:.3f} max {c['max_abs']:.3f}")
        else:
            parts.append(f"{ax} rms {math.degrees(c['rms']):.2f} deg max "
                         f"{math.degrees(c['max_abs']):.2f} deg")
    return ", ".join(parts)


def _fmt_counts(d: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in d.items())


def log_reference(log, name: str, anchor_us, max_age_us: int):
    """The reference from the log's own position target (``name`` or ``"auto"``).

    Returns ``(info, reference callable or None, segments or None, anchor_us)``: with a target,
    the segments where the vehicle flew it and the grid anchor (``anchor_us`` if given, else
    the first segment's start, else the first target sample); without one (``auto`` only), the
    first sample held and why. Raises ValueError for a named target the log lacks.
    """
    from mavwire import frames
    from mavbridge.logs.flight_state import flight_segments
    from mavbridge.logs.targets import pick_target
    from mavbridge.replay.reference import target_reference

    pick = pick_target(log.position_targets, name)
    if pick is None:
        return ({"kind": "hold", "why": "the log has no position target (POSITION_TARGET_LOCAL_NED, "
                 "SET_POSITION_TARGET_LOCAL_NED, PSCN/PSCE/PSCD or trajectory_setpoint) and no "
                 "--reference was given"}, None, None, anchor_us)
    src, tgt = pick
    segments = flight_segments(tgt, log.flight_state, max_age_us, log.t_end_us)
    if anchor_us is None:
        anchor_us = segments[0].t0_us if segments else int(tgt.t_us[0])
    yaw_fb, yaw_from = (log.yaw.t_us, log.yaw.psi), f"the measured yaw ({log.yaw_source})"
    if log.targets is not None and len(log.targets):
        z = np.zeros(len(log.targets))
        psi = np.asarray(frames.model_euler_from_mavlink(z, z, log.targets.yaw)[2], dtype=float).reshape(-1)
        yaw_fb, yaw_from = (log.targets.t_us, psi), f"the attitude target's yaw ({log.targets.source})"
    ref, used = target_reference(tgt, anchor_us, yaw_fallback=yaw_fb,
                                 position_fallback=(log.position.t_us, log.position.pos))
    info = {"kind": "log target", "source": src, "what": tgt.source, "samples": len(tgt),
            "fields": {k: (tgt.source if v == "target" else
                           (yaw_from if k == "psi" else "the measured position")) for k, v in used.items()},
            "flight_state": log.flight_state.source if log.flight_state is not None else
            "unknown (the log has no flight mode records): segments by target freshness only"}
    return info, ref, segments, anchor_us


def _segments_json(log, segments) -> list | None:
    if segments is None:
        return None
    return [[(a - log.t0_us) * 1e-6, (b - log.t0_us) * 1e-6] for a, b in segments]


def summarise(log, stats: dict, steps, comparison: dict, table, args, stale: float,
              ref_info: dict | None = None, segments=None, mask=None, vs_attitude=None) -> dict:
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
        "reference": ref_info or ({"kind": "csv", "csv": str(args.reference)} if args.reference
                                  else {"kind": "hold"}),
        "segments_s": _segments_json(log, segments),
        "compared_steps": int(len(steps) if mask is None else np.count_nonzero(mask)),
        "stale_timeout_s": stale,
        "replay": {**stats, "steps_span_s": span,
                   "anchor_s": None if anchor is None else (anchor - log.t0_us) * 1e-6,
                   "predicted_steps": int(len(steps) - int(steps.new_meas.sum())) if len(steps) else 0},
        "their_targets": comparison,
        "vs_measured_attitude": vs_attitude or {},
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
    ref = s["reference"]
    if ref["kind"] == "log target":
        out.append(f"  reference: the log's position target: {ref['what']}, {ref['samples']} samples")
        for k, v in ref["fields"].items():
            if v != ref["what"]:
                out.append(f"    {k}: not set by the target: {v}")
        segs = s["segments_s"]
        out.append(f"  flying the target ({ref['flight_state']}, target not older than "
                   f"{s['stale_timeout_s']:g} s): " + (", ".join(
                       f"{a:.3f} .. {b:.3f} s ({b - a:.3f} s)" for a, b in segs) or "never"))
        out.append(f"  compared over {len(segs)} segment(s): {s['compared_steps']} steps")
    elif ref["kind"] == "csv":
        out.append(f"  reference: {ref['csv']}")
    else:
        out.append("  reference: the first sample held" + (f" ({ref['why']})" if ref.get("why") else ""))
    cmp_ = s["their_targets"]
    if cmp_:
        out.append(f"  ours - theirs ({lg['targets_source']}): " + _fmt_cmp(cmp_))
    else:
        out.append("  their targets: none in the log")
    if s.get("vs_measured_attitude"):
        out.append("  ours - the measured attitude: " + _fmt_cmp(s["vs_measured_attitude"]))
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
    from gs_core.table import GainTable
    from mavbridge import logs
    from mavbridge.logs.flight_state import in_segments
    from mavbridge.replay import OutputWriter, compare_targets, measured_as_targets, replay
    from tools.cli import UserError
    from tools.step_backend import make_controller

    t_start = time.perf_counter()
    table = GainTable.load(args.table)
    cfg, mapping = _mapping(args, table.params.g)
    stale = cfg.stale_timeout
    scheduler = args.scheduler or table.config.schedule.scheduler
    ctl = make_controller(args, table, "gsq replay", say_numpy=False, feedback="output",
                          scheduler=scheduler, force=args.force)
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
        ref_info, segments = {"kind": "hold", "why": "--hold-first"}, None
        if args.reference:
            ref_info = {"kind": "csv", "csv": str(args.reference)}
        elif not args.hold_first:
            try:
                ref_info, reference, segments, anchor = log_reference(log, args.log_target or "auto",
                                                                      anchor, max_age_us)
            except ValueError as e:
                raise UserError(f"{args.log}: {e}") from None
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
    mask = None if segments is None else in_segments(steps.t_us, segments)
    theirs, comparison = compare_targets(steps, log.targets, max_age_us)
    if mask is not None:
        comparison = compare_targets(steps, log.targets, max_age_us, mask=mask)[1]
    vs_att = {}
    if log.attitude is not None:
        vs_att = compare_targets(steps, measured_as_targets(log.attitude), max_age_us, mask=mask)[1]
        vs_att.pop("thrust", None)
    s = summarise(log, stats, steps, comparison, table, args, stale, ref_info, segments, mask, vs_att)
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
