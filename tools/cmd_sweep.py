"""``gsq sweep SPEC``: every case of a spec (grids and seeded draws over the options of
``gsq simulate``; :mod:`tools.sweep_spec`), run on every local core or on a Dask cluster,
into one table with heat maps and the worst cases (docs/sweep.md).

Writes into ``--out`` (default ``out/sweep``): ``runs.jsonl`` (the finished cases, appended as
they finish: run the same command again to resume), ``sweep.csv`` (the table),
``worst.md`` (the worst cases with their commands), and with ``[plot] x, y`` in the spec
``success_rate.png``, ``rmse.png`` and ``oscillation.png``.

Exit codes: 0 every case ran (diverged runs are results, not errors), 1 some cases could not
run (their ``error`` column says why), 2 a bad spec or option.
"""
from __future__ import annotations

import argparse
import sys

__all__ = ["register", "run"]


def register(sub) -> None:
    p = sub.add_parser("sweep", help="many closed-loop runs from a spec of grids and random "
                                     "draws, on all cores or a Dask cluster",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", metavar="SPEC", help="the sweep spec (TOML, docs/sweep.md)")
    p.add_argument("--out", default="out/sweep", metavar="DIR",
                   help="output directory (default out/sweep); a sweep found there resumes")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT|inline",
                   help="a Dask scheduler to run on (default: a local cluster of --workers "
                        "processes); 'inline' runs in this process without Dask")
    p.add_argument("--connect-timeout", type=float, default=30.0, metavar="S",
                   help="seconds to wait for the --scheduler (default 30)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes of the local cluster (default: every core)")
    p.add_argument("--no-batch", action="store_true",
                   help="run every case one at a time (default: batch the cases that can be)")
    p.add_argument("--dry-run", action="store_true",
                   help="list the cases (their commands) and stop")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from tools import sweep, sweep_report
    from tools.cli import UserError
    from tools.sweep_spec import SpecError, load_spec

    try:
        spec = load_spec(args.spec)
    except SpecError as e:
        raise UserError(str(e)) from None
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers must be >= 1, got {args.workers}")
    sch = args.scheduler
    if sch is not None and sch != "inline" and not sch.startswith(("tcp://", "tls://")):
        raise UserError(f"--scheduler {sch!r}: expected tcp://HOST:PORT (or inline)")
    cases = spec.cases()
    if args.dry_run:
        for c in cases:
            print(f"{c.index}\t{c.key}\t{c.command}")
        return 0
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot create {out}: {e.strerror}") from None
    store = sweep.Store(out)
    try:
        rows = sweep.execute(cases, store, scheduler=sch, workers=args.workers,
                             batch=not args.no_batch, progress=not args.quiet,
                             connect_timeout=args.connect_timeout)
    except sweep.TaskFailed as e:
        raise UserError(str(e)) from None
    except OSError as e:
        if sch not in (None, "inline"):
            raise UserError(f"cannot reach the Dask scheduler {sch}: {e}") from None
        raise
    cols, recs = sweep_report.records(spec, cases, rows)
    sweep_report.write_csv(out / "sweep.csv", cols, recs)
    n_worst = spec.plot["worst"]
    (out / "worst.md").write_text(sweep_report.worst_markdown(recs, n_worst), encoding="utf-8")
    if spec.plot["x"] is not None:
        sweep_report.heatmaps(recs, spec.plot["x"], spec.plot["y"], spec.plot["bins"], out)
    errors = [r for r in recs if r["error"]]
    if not args.quiet:
        n = len(recs)
        ok = sum(r["success"] for r in recs)
        div = sum(bool(r.get("diverged")) for r in recs)
        eng = {e: sum(r["engine"] == e for r in recs) for e in ("batch", "single")}
        print(f"gsq sweep: {n} runs ({eng['batch']} batched, {eng['single']} one at a time): "
              f"{ok} succeeded, {div} diverged, {len(errors)} could not run; table "
              f"{out / 'sweep.csv'}")
        print(f"worst {min(n_worst, n)} (also in {out / 'worst.md'}):")
        for r in sweep_report.worst(recs, min(n_worst, 5)):
            what = r["error"] or r.get("diverged_reason") or f"rmse {r.get('rmse_pos_m'):.4g} m"
            print(f"  case {r['case']}: {what}\n    {r['command']}")
    if errors:
        print(f"gsq sweep: {len(errors)} case(s) could not run, e.g. case {errors[0]['case']}: "
              f"{errors[0]['error']}", file=sys.stderr)
        return 1
    return 0
