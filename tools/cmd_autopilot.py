"""``gsq autopilot``: the real autopilots of ``../shared/autopilots`` (ArduCopter SITL, PX4 SIH).

Actions (docs/autopilots.md):

- ``start arducopter|px4``: start one in a scratch directory, wait until it can be armed, print
  the connection string, run until SIGINT/SIGTERM, stop it and remove the directory;
- ``fly``: fly a scenario with the autopilot's *own* position controller
  (SET_POSITION_TARGET_LOCAL_NED: GUIDED on ArduCopter, OFFBOARD on PX4; its LAND mode at the
  end), on ``--connect`` or on a stack it starts itself (``--start``), then check the outcome
  from the logs;
- ``check BASE``: the outcome facts of any flight's ``BASE.tlog`` (and ``BASE.csv``): disarmed
  per HEARTBEAT, touchdown speed, tracking RMSE (``gsq fly --log BASE`` writes both too).

Exit codes: 0 ready / flight checked OK, 1 the check failed or the stack died, 2 a user error.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

_EPILOG = """\
examples:
  gsq autopilot start arducopter --speedup 5          # prints tcp:127.0.0.1:5760, Ctrl-C stops it
  gsq autopilot start px4 --sih-kdv 0                 # udpin:127.0.0.1:14540, SIH drag off
  gsq fly --profile ardupilot --connect tcp:127.0.0.1:5760 --hover-thrust 0.39 --timing event \\
      --scenario hover --log out/ac-hover            # the bridge on it, from another shell
  gsq autopilot check out/ac-hover                    # did that flight end well?
  gsq autopilot fly --start arducopter --speedup 5 --scenario circle-tangent --feedforward \\
      --log out/ac-circle                             # ArduCopter's own controller, checked
  gsq autopilot fly --profile px4 --connect udpin:127.0.0.1:14540 --scenario helix
"""


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        if not sep or not name.strip():
            raise ValueError
        return name.strip().upper(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE (a number), got {text!r}") from None


def _add_stack_options(p: argparse.ArgumentParser, *, required: bool) -> None:
    g = p.add_argument_group("stack")
    if required:
        g.add_argument("kind", choices=("arducopter", "px4"), help="which autopilot")
    g.add_argument("--speedup", type=float, default=None,
                   help="vehicle time per wall second (ArduCopter --speedup, PX4 PX4_SIM_SPEED_FACTOR; "
                        "default 1)")
    g.add_argument("--instance", type=int, help="instance N (ports shift; default: first free)")
    g.add_argument("--param", action="append", default=[], type=_param, metavar="NAME=VALUE",
                   help="parameter preset, repeatable (ArduCopter defaults file, PX4 PX4_PARAM_*)")
    g.add_argument("--sih-kdv", type=float, help="PX4 SIH linear drag SIH_KDV, N s/m (stock 1)")
    g.add_argument("--keep", action="store_true", help="keep the scratch directory (its output, logs)")


def register(sub) -> None:
    p = sub.add_parser("autopilot", help="start the real autopilots (ArduCopter SITL, PX4 SIH), fly "
                       "their own position controller, check flight outcomes", description=__doc__,
                       epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    acts = p.add_subparsers(dest="action", metavar="ACTION")
    acts.required = True

    s = acts.add_parser("start", help="start one and wait until it can be armed; Ctrl-C stops it")
    _add_stack_options(s, required=True)
    s.add_argument("--ready-file", metavar="PATH", help="write the connection facts (JSON) here when ready")
    s.add_argument("--ready-timeout", type=float, metavar="S", help="wall seconds to wait for ready")
    s.set_defaults(func=run_start)

    f = acts.add_parser("fly", help="fly a scenario with the autopilot's own position controller",
                        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=_EPILOG)
    from tools.cmd_simulate import add_scenario_options

    add_scenario_options(f)
    g = f.add_argument_group("vehicle")
    g.add_argument("--connect", help="pymavlink connection string of a running stack")
    g.add_argument("--profile", choices=("ardupilot", "px4"), help="the stack behind --connect")
    g.add_argument("--start", choices=("arducopter", "px4"), help="start this stack for the flight instead")
    _add_stack_options(f, required=False)
    g = f.add_argument_group("targets")
    g.add_argument("--feedforward", action="store_true",
                   help="send velocity, acceleration and yaw rate too (else position and yaw)")
    g.add_argument("--rate", type=float, default=50.0, help="targets per second of vehicle time (50)")
    g.add_argument("--climb-rate", type=float, default=1.0, help="average speed of the take-off leg, m/s")
    g = f.add_argument_group("output")
    g.add_argument("--log", metavar="BASE", help="write BASE.tlog and BASE.csv (default: a temporary pair)")
    g.add_argument("--json", metavar="PATH", help="the record and the checked facts as JSON")
    g.add_argument("--rmse-bound", type=float, metavar="M", help="fail the check above this position RMSE")
    f.set_defaults(func=run_fly)

    c = acts.add_parser("check", help="the outcome facts of a flight's BASE.tlog (+ BASE.csv)")
    c.add_argument("base", help="BASE (reads BASE.tlog and, if present, BASE.csv) or a .tlog path")
    c.add_argument("--csv", help="the flight's CSV (default BASE.csv if it exists)")
    c.add_argument("--rmse-bound", type=float, metavar="M", help="fail above this position RMSE")
    c.add_argument("--max-touchdown-speed", type=float, default=1.0, help="m/s (default 1)")
    c.add_argument("--json", action="store_true", help="print the facts as JSON")
    c.set_defaults(func=run_check)


def _start_kwargs(args) -> dict:
    return dict(speedup=args.speedup or 1.0, instance=args.instance, params=dict(args.param) or None,
                sih_kdv=args.sih_kdv, keep_scratch=args.keep)


def run_start(args) -> int:
    from tools import autopilots
    from tools.cli import UserError
    from tools.procs import on_stop_signals

    if autopilots.missing(args.kind):
        raise UserError(autopilots.missing(args.kind))
    stop = []
    with on_stop_signals(lambda name: stop.append(name)):
        try:
            ap = autopilots.start(args.kind, ready_timeout=args.ready_timeout, **_start_kwargs(args))
        except autopilots.AutopilotError as e:
            print(f"gsq autopilot: {e}", file=sys.stderr)
            return 1
        try:
            r = ap.ready
            print(f"gsq autopilot: {ap.kind} instance {ap.instance} ready in {r['wall_s']:.1f} s "
                  f"({r['vehicle_s']:.1f} s vehicle time, speedup {ap.speedup:g}); scratch {ap.scratch}",
                  flush=True)
            print(f"gsq autopilot: connect with {ap.connect}  (e.g. gsq fly --profile {ap.profile} "
                  f"--connect {ap.connect}{' --hover-thrust 0.39' if ap.kind == 'arducopter' else ''})",
                  flush=True)
            if args.ready_file:
                Path(args.ready_file).write_text(json.dumps(
                    {"kind": ap.kind, "instance": ap.instance, "connect": ap.connect, "profile": ap.profile,
                     "sysid": ap.sysid, "speedup": ap.speedup, "scratch": str(ap.scratch),
                     "pid": ap.proc.pid, "ready": ap.ready}) + "\n")
            while not stop:
                if not ap.alive:
                    print(f"gsq autopilot: {ap.kind} exited with code {ap.proc.returncode}\n{ap.output_tail()}",
                          file=sys.stderr)
                    return 1
                time.sleep(0.2)
            print(f"gsq autopilot: {stop[0]}: stopping {ap.kind}", flush=True)
        finally:
            ap.stop()
    return 0


def run_fly(args) -> int:
    from tools.cli import UserError
    from tools.cmd_simulate import trajectory_from_args

    if bool(args.start) == bool(args.connect):
        raise UserError("give either --connect (with --profile) or --start arducopter|px4")
    if args.connect and not args.profile:
        raise UserError("--connect needs --profile ardupilot|px4")
    mission = trajectory_from_args(args)
    with tempfile.TemporaryDirectory(prefix="gsq-autopilot-fly-") as tmp:
        if args.log:
            base = args.log
            Path(base).parent.mkdir(parents=True, exist_ok=True)
        else:
            base = str(Path(tmp) / "flight")
        return _fly(args, mission, base)


def _fly(args, mission, base: str) -> int:
    from mavbridge.position_target import fly_and_check
    from tools import autopilots
    from tools.cli import UserError
    from tools.procs import on_stop_signals

    ap = None
    try:
        if args.start:
            if autopilots.missing(args.start):
                raise UserError(autopilots.missing(args.start))
            try:
                ap = autopilots.start(args.start, **_start_kwargs(args))
            except autopilots.AutopilotError as e:
                print(f"gsq autopilot: {e}", file=sys.stderr)
                return 1
            print(f"gsq autopilot: {ap.kind} ready in {ap.ready['wall_s']:.1f} s on {ap.connect}", flush=True)
            connect, profile = ap.connect, ap.profile
        else:
            connect, profile = args.connect, args.profile
        rec, facts = fly_and_check(connect, profile, mission, feedforward=args.feedforward, log_base=base,
                                   rate_hz=args.rate, climb_rate=args.climb_rate, rmse_bound=args.rmse_bound,
                                   echo=lambda s: print(s, flush=True),
                                   wrap=lambda fl: on_stop_signals(lambda n: fl.request_stop(f"{n} received")))
    except TimeoutError as e:
        raise UserError(str(e)) from None
    finally:
        if ap is not None:
            ap.stop()
    print(f"flight (as the loop saw it): {rec.outcome}" + (f" ({rec.reason})" if rec.reason else "")
          + f"; {rec.steps} steps, {rec.skipped} skipped, {rec.vehicle_s:.1f} s vehicle time in {rec.wall_s:.1f} s")
    print(f"checked from {base}.tlog/.csv: {facts.summary()}")
    if args.json:
        Path(args.json).write_text(json.dumps({"record": {k: v for k, v in vars(rec).items() if k != "rows"},
                                               "facts": facts.as_dict()}, indent=2, default=str) + "\n")
    return 0 if facts.ok and rec.outcome == "landed" else 1


def run_check(args) -> int:
    from mavbridge.outcome_check import check_flight

    base = args.base[:-5] if args.base.endswith(".tlog") else args.base
    tlog = Path(f"{base}.tlog")
    if not tlog.is_file():
        raise FileNotFoundError(f"no tlog {tlog}")
    csv_path = args.csv or (f"{base}.csv" if Path(f"{base}.csv").is_file() else None)
    facts = check_flight(tlog, csv_path, rmse_bound=args.rmse_bound, max_touchdown_speed=args.max_touchdown_speed)
    print(json.dumps(facts.as_dict(), indent=2, default=str) if args.json else facts.summary())
    return 0 if facts.ok else 1
