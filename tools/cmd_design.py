"""``gsq design``: precompute a psi-sector gain table (6.1) and print its per-sector summary."""
from __future__ import annotations

import argparse
import math
import sys


def add_design_options(p: argparse.ArgumentParser) -> None:
    """The options of ``gsq design`` (read back by :func:`config_from_args`)."""
    g = p.add_argument_group("design (defaults: the thesis' values, or --config)")
    g.add_argument("--config", help="TOML config (tables params, design, observer, limits, schedule)")
    g.add_argument("--control", choices=("p", "pi"), help="P (thesis §5.2) or PI (§5.3) control")
    g.add_argument("--psi-tol", type=float, help="sector width / switch tolerance, rad (2 pi / n)")
    g.add_argument("--wu", type=float, help="R = wu * I4 (thesis: 0.001 or 1)")
    g.add_argument("--w-sigma", type=float, help="Q_sigma = w_sigma * I4 (PI)")
    g.add_argument("--dt", type=float, help="fixed step of the core, s")
    g.add_argument("--observer", choices=("kalman", "place"), help="observer gain design")
    g.add_argument("--observer-factor", type=float, help="'place': poles this many times faster")
    g.add_argument("--scheduler", choices=("fixed", "switch", "sector", "interp", "exact"),
                   help="scheduler the table is for (switch: a fine table)")
    g.add_argument("--force", action="store_true",
                   help="accept a schedule whose worst yaw deviation exceeds delta_crit")
    g.add_argument("--vehicle-profile", metavar="NAME|TOML",
                   help="design for a vehicle flown through attitude setpoints with this inner "
                        "loop (a shipped name, e.g. arducopter-sitl, or a TOML file with a "
                        "[profile] table; the profile model, docs/design.md)")


def config_from_args(args):
    """The Config of ``--config`` with the command-line overrides applied
    (:func:`tools.cmd_simulate.config_from_args`, the one implementation)."""
    from tools.cmd_simulate import config_from_args as _config

    return _config(args, design_profile=bool(getattr(args, "vehicle_profile", None)))


def profile_from_args(args):
    """The VehicleProfile of --vehicle-profile, or None (a bad file is a UserError)."""
    from tools.cmd_simulate import profile_from_args as _p

    return _p(args)


def check_schedule(table, cfg, feedback: str) -> str:
    """Build-time check of the schedule against delta_crit; returns a warning (or raises)."""
    from gs_core.controller import Controller

    c = Controller(table, feedback=feedback, scheduler=cfg.schedule.scheduler,
                   psi_tol=cfg.design.psi_tol, force=cfg.schedule.force)
    return c.schedule_warning


def register(sub) -> None:
    p = sub.add_parser("design", help="precompute a psi-sector gain table (.npz)",
                       description=__doc__)
    add_design_options(p)
    p.add_argument("--out", required=True, help="output table file (.npz)")
    p.add_argument("--feedback", choices=("state", "output"), default="output",
                   help="feedback mode the schedule check uses (default output)")
    p.add_argument("--quiet", action="store_true", help="no per-sector lines")
    g = p.add_argument_group("region of attraction (docs/roa.md; thesis §6.1)")
    g.add_argument("--roa", action="store_true",
                   help="certified estimates per sector (frozen and switched; about 3 s), "
                        "printed and stored in the table's metadata")
    g.add_argument("--roa-sample", action="store_true",
                   help="with --roa: also the sampled estimate (bisection of the nonlinear "
                        "closed loop per direction, a few hundred 20 s runs) and the check "
                        "that the certified set lies inside it")
    g.add_argument("--roa-json", metavar="FILE", help="with --roa: the full report as JSON")
    g.add_argument("--roa-plot", metavar="FILE",
                   help="with --roa: plot the certified ellipses (state and output feedback, "
                        "frozen and switched) and, with --roa-sample, the sampled boundary in "
                        "2-D slices")
    g.add_argument("--roa-workers", type=int, default=1, metavar="N",
                   help="processes for --roa-sample (default 1)")
    g.add_argument("--roa-at", choices=("centre", "edge"), default="centre",
                   help="hover yaw of the report: sector 1's centre (default) or just inside "
                        "its edge (the largest frozen yaw deviation of (6.1))")
    p.set_defaults(func=run)


def run(args) -> int:
    from gs_core.design import build_table

    from tools.cli import UserError
    from tools.cmd_simulate import table_sector_width

    cfg = config_from_args(args)
    width = table_sector_width(cfg)
    profile = profile_from_args(args)
    try:
        table, reports = build_table(cfg, width, profile=profile)
    except ValueError as e:
        if profile is None:
            raise
        raise UserError(f"design for profile {profile.name!r} failed: {e}") from None
    d = cfg.design
    out = sys.stdout
    if profile is not None:
        mm = table.meta["model"]
        print(f"model: profile {profile.name!r} (attitude setpoints; delays "
              f"{', '.join(str(n) for n in mm['delay_steps'])} steps for u1, theta, phi, psi; "
              f"predictor over {max(mm['delay_steps'])} steps); spectral radii include the delay",
              file=out)
        dm = mm["delay_margin"]
        print("delay margin (plant delay longer / shorter than designed, still stable): "
              + "; ".join(f"{fb} feedback +{dm[fb]['longer']:.2f} / -{dm[fb]['shorter']:.2f} s"
                          for fb in ("state", "output")), file=out)
    print(f"table: {table.n_sectors} sectors of {table.sector_width:.6f} rad "
          f"({math.degrees(table.sector_width):.3f} deg), control {d.control.upper()}, "
          f"dt {d.dt} s, R = diag({', '.join(f'{w:g}' for w in (d.wu if profile is None else d.wu_profile))}), "
          f"observer {cfg.observer.method}", file=out)
    if not args.quiet and len(reports) > 36:
        print(f"(per-sector lines are printed for up to 36 sectors; {len(reports)} here: "
              f"the worst values are summarised below)", file=out)
    elif not args.quiet:
        print(f"{'k':>4} {'psi*':>8} {'rho_state':>10} {'rho_output':>10} {'rho_obs':>8} "
              f"{'abscissa_c':>10} ranks(ctrb/obsv/2.17/pi)", file=out)
        for r in reports:
            rk = r.ranks
            print(f"{r.k + 1:>4} {r.psi_star:8.4f} {r.rho_state:10.6f} {r.rho_output:10.6f} "
                  f"{r.rho_observer:8.5f} {r.abscissa_cont:10.4f} "
                  f"{rk['ctrb']}/{rk['obsv']}/{rk['rank_2_17']}/{rk['ctrb_pi']}", file=out)
    m = table.meta["margins"]
    print(f"stability margin (1 - spectral radius, discrete): state {1 - m['rho_state_max']:.5f}, "
          f"with observer {1 - m['rho_output_max']:.5f}, observer alone {1 - m['rho_observer_max']:.5f}; "
          f"max |L| = {m['L_norm_max']:.3g}", file=out)
    dc = table.delta_crit
    print(f"delta_crit (largest frozen |psi - psi*| that stays stable): state feedback "
          f"{dc['state']:.3f} rad, output feedback {dc['output']:.3f} rad", file=out)
    worst = {"fixed": math.inf, "switch": d.psi_tol, "sector": table.sector_width / 2,
             "interp": table.sector_width / 2, "exact": 0.0}[cfg.schedule.scheduler]
    print(f"scheduler {cfg.schedule.scheduler}: worst |psi - psi*| = {worst:.3f} rad", file=out)
    warning = check_schedule(table, cfg, args.feedback)  # raises ValueError when refused
    if warning:
        print(f"warning: {warning}", file=sys.stderr)
    if getattr(args, "roa", False):
        table = _roa(args, table, out)
    elif getattr(args, "roa_sample", False) or getattr(args, "roa_json", None) \
            or getattr(args, "roa_plot", None):
        raise UserError("--roa-sample, --roa-json and --roa-plot need --roa")
    digest = table.save(args.out)
    print(f"wrote {args.out} (sha256 {digest[:16]})", file=out)
    return 0


def _roa(args, table, out):
    """``--roa``: the region-of-attraction report (tools/roa_report.py); returns the table
    with the report's summary in its metadata (``meta["roa"]``)."""
    import dataclasses
    import json
    import tempfile
    from pathlib import Path

    from tools.cli import UserError
    from tools import roa_report

    if table.model_kind != "thesis":
        raise UserError("--roa: the thesis model only (not a --vehicle-profile table)")
    if args.roa_workers < 1:
        raise UserError(f"--roa-workers must be >= 1, got {args.roa_workers}")
    with tempfile.TemporaryDirectory() as tmp:
        path = None
        if args.roa_sample and args.roa_workers > 1:
            path = Path(tmp) / "table.npz"
            table.save(path)
        rep = roa_report.build_report(table, sample=args.roa_sample, workers=args.roa_workers,
                                      table_path=path, plot_rays=8 if args.roa_plot else 0,
                                      at=args.roa_at)
    for line in roa_report.format_report(rep):
        print(line, file=out)
    data = roa_report.json_ready(rep)
    if args.roa_json:
        Path(args.roa_json).write_text(json.dumps(data, indent=1) + "\n")
        print(f"wrote {args.roa_json}", file=out)
    if args.roa_plot:
        roa_report.plot_report(rep, args.roa_plot)
        print(f"wrote {args.roa_plot}", file=out)
    summary = {k: data[k] for k in ("feedback", "yaw_band", "frozen_c_min", "switched_c_min",
                                    "at", "psi_ref")}
    summary["frozen"] = {k: data["frozen"][0][k] for k in ("c", "binding", "bounds")}
    summary["switched"] = {k: data["switched"][0][k] for k in ("c", "binding", "bounds", "note")}
    summary["output"] = {k: data["output"][k] for k in ("c", "binding", "bounds")}
    summary["output_switched"] = {k: data["output_switched"][k]
                                  for k in ("c", "binding", "bounds", "note")}
    if "sampled" in data:
        summary["sampled"] = {r["name"]: r["s"] for r in data["sampled"]["directions"]}
        summary["certified_inside_sampled"] = data["sampled"]["certified_inside_sampled"]
        so = data["sampled"]["output"]
        summary["sampled_output"] = {r["name"]: r["s"] for r in so["directions"]}
        summary["certified_output_inside_sampled"] = so["certified_inside_sampled"]
    return dataclasses.replace(table, meta={**table.meta, "roa": summary})
