"""``gsq fly``: fly the gain-scheduled core on a MAVLink vehicle (default: the built-in
simulated vehicle on UDP 127.0.0.1:14540).

The flight: connect, check the plan, take control (profile px4 / ardupilot / none), take off to
the scenario's first point, fly it, land below its last point, disarm. On a failsafe, and on
Ctrl-C or SIGTERM, the bridge hands the vehicle to the autopilot's own landing mode and watches
it land; a second Ctrl-C exits at once. The metrics JSON is written on every path.

Exit codes (mavbridge.outcome): 0 landed (disarm confirmed, touchdown under 1 m/s), 3 failsafe,
the autopilot landed it, 4 aborted (stopped by the user), 5 diverged, 6 disarm refused (still
armed), 7 link lost, 8 hard landing, 2 a user error (bad option or reference, the vehicle refused
control before take-off), 1 an internal error.
"""
from __future__ import annotations

import argparse
import sys


#: help of the flight plan's options, shared with gsq hil
RUN_ACCEL_HELP = ("mean acceleration of the run-in leg into a mission that starts moving and the run-out leg after one that ends moving, m/s^2 (0: none, the reference's velocity jumps there; default 1)")
STEP_ACCEL_HELP = ("peak vertical acceleration of the smooth transitions flown for the mission's height steps (the Lissajous'), centred on each step; tracking is scored against the steps, m/s^2 (0: fly the steps as they are; default 4.9)")

def add_bridge_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("vehicle link (defaults: [bridge] of --config, else docs/bridge.md)")
    g.add_argument("--connect", help="pymavlink connection string (default udpout:127.0.0.1:14540)")
    g.add_argument("--profile", choices=("px4", "ardupilot", "none"), help="handshake profile")
    g.add_argument("--target-system", type=int, help="vehicle system id (default: first heard)")
    g.add_argument("--rate", type=float, dest="rate_hz", help="control rate, Hz (1 / table dt)")
    g.add_argument("--timing", choices=("rate", "event"),
                   help="fixed-rate loop, or one step per period of vehicle time (lockstep)")
    g.add_argument("--stale-timeout", type=float, help="telemetry age that triggers the failsafe, s")
    g.add_argument("--hover-thrust", type=float, help="the vehicle's normalised hover thrust")
    g.add_argument("--signing-key", help="MAVLink 2 signing key file")
    g.add_argument("--connect-timeout", type=float, help="seconds to wait for the vehicle")
    g.add_argument("--climb-rate", type=float, help="average speed of the take-off leg, m/s")
    g.add_argument("--descent-rate", type=float, help="speed of the landing leg and the failsafe descent, m/s")
    g.add_argument("--run-accel", type=float, metavar="M_S2", help=RUN_ACCEL_HELP)
    g.add_argument("--step-accel", type=float, metavar="M_S2", help=STEP_ACCEL_HELP)


def bridge_config_from_args(args):
    from mavbridge.config import BridgeConfig

    cfg = BridgeConfig.from_toml(args.config) if args.config else BridgeConfig()
    return cfg.with_overrides(connect=args.connect, profile=args.profile,
                              target_system=args.target_system, rate_hz=args.rate_hz,
                              timing=args.timing, stale_timeout=args.stale_timeout,
                              hover_thrust=args.hover_thrust, signing_key=args.signing_key,
                              connect_timeout=args.connect_timeout, climb_rate=args.climb_rate,
                              descent_rate=args.descent_rate, run_accel=args.run_accel,
                              step_accel=args.step_accel)


def register(sub) -> None:
    from tools.cmd_simulate import add_controller_options, add_profile_options, add_scenario_options

    p = sub.add_parser("fly", help="fly a scenario on a MAVLink vehicle", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    add_scenario_options(p)
    add_controller_options(p, feedback=False)
    add_profile_options(p)
    from tools.step_backend import add_step_backend_option

    add_step_backend_option(p)
    add_bridge_options(p)
    g = p.add_argument_group("output")
    g.add_argument("--log", metavar="BASE", help="write BASE.tlog (MAVLink both ways) and BASE.csv "
                   "(one row per control step: telemetry, setpoint, sector, sigma, x_hat)")
    g.add_argument("--json", metavar="PATH", help="metrics JSON (the keys of gsq simulate)")
    g.add_argument("--plot", metavar="PNG", help="path and states against the reference")
    p.set_defaults(func=run)


def run(args) -> int:
    from gs_core.flight_plan import flight_plan

    from mavbridge.bridge import Bridge, BridgeError
    from mavbridge.link import Link
    from mavbridge.outcome import exit_code
    from tools.cli import UserError
    from tools.procs import on_stop_signals
    from tools.cmd_simulate import profile_from_args, table_and_config, trajectory_from_args
    from tools.flight_report import flight_metrics, print_summary, write_outputs
    from tools.step_backend import make_controller

    cfg = bridge_config_from_args(args)
    if not args.table and cfg.table:
        args.table = cfg.table
    mission = trajectory_from_args(args)
    table, scheduler, switch_tol, force = table_and_config(args, profile_ok=True)
    profile = table.profile if table.model_kind == "profile" else profile_from_args(args)
    if profile is not None and args.hover_thrust is None:
        cfg = cfg.with_overrides(hover_thrust=profile.hover_thrust)  # the vehicle's, identified
    import dataclasses
    import math

    lim = table.limits
    if table.model_kind == "profile":  # never zero throttle in the air
        limits = dataclasses.replace(lim, u1_min=max(lim.u1_min, cfg.air_u1_min * table.params.g))
    else:
        # the thesis model through an autopilot: the tilt is limited where it is sent (the
        # setpoint's max_tilt_deg; the autopilot tracks the attitude); the core's braking on its
        # own integrated attitude (for motors and offline runs) only fights the autopilot's lag
        # (PX4 SIH, tangent-yaw circle with feed-forward: 2.49 m RMSE with it, 0.71 m without)
        limits = dataclasses.replace(lim, max_tilt=math.inf)
    ctl = make_controller(args, table, "gsq fly", feedback="output", scheduler=scheduler,
                          psi_tol=switch_tol, force=force, preview=table.model_kind == "profile",
                          limits=limits)
    if ctl.schedule_warning:
        print(f"gsq fly: warning: {ctl.schedule_warning}", file=sys.stderr)
    key = None
    if cfg.signing_key:
        from mavwire.signing import load_key

        key = load_key(cfg.signing_key)
    link = Link(cfg.connect, source_system=cfg.source_system, source_component=cfg.source_component,
                target_system=cfg.target_system, target_component=cfg.target_component,
                signing_key=key, tlog=f"{args.log}.tlog" if args.log else None)

    def plan(start, psi):
        return flight_plan(mission, start, psi, climb_rate=cfg.climb_rate,
                           descent_rate=cfg.descent_rate, spool=cfg.spool_s, run_accel=cfg.run_accel,
                           step_accel=cfg.step_accel)

    bridge = Bridge(cfg, link, ctl, plan, feedforward=args.feedforward,
                    echo=lambda s: print(s, flush=True))

    error = None
    try:
        with on_stop_signals(lambda name: bridge.request_stop(f"{name} received")):
            bridge.run()
    except BridgeError as e:
        error = UserError(str(e))
    except Exception as e:  # an internal error: still tell what happened, then re-raise
        bridge.result.outcome = "error"
        bridge.result.messages.append(f"internal error: {e!r}")
        error = e
    finally:
        link.close()
        result = bridge.result
        m = flight_metrics(bridge, result, mission, scheduler=scheduler, feedforward=args.feedforward)
        m["step_backend"] = getattr(ctl, "backend", "numpy")
        if error is not None:
            m["error"] = str(error)
        print_summary(m, result)
        write_outputs(bridge, result, m, json_path=args.json, plot_path=args.plot,
                      csv_path=f"{args.log}.csv" if args.log else None, mission=mission)
    if error is not None:
        raise error
    return exit_code(result.outcome)
