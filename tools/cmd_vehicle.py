"""``gsq vehicle``: the built-in simulated quadcopter, a MAVLink vehicle on loopback.

See docs/vehicle.md for the wire contract (identity, modes, streams, lockstep, failsafes).
"""
from __future__ import annotations

import argparse

_DESCRIPTION = """\
A simulated quadcopter that speaks MAVLink 2 (pymavlink): the nonlinear model (4.4) at
--plant-rate with an autopilot-like attitude loop that tracks SET_ATTITUDE_TARGET, motor limits
and lag, and a ground. Ground stations and SDKs (MAVSDK, MAVProxy, QGroundControl) accept it as
a PX4 (default) or ArduCopter multicopter; the bridge (gsq fly) flies it."""

_EPILOG = """\
configuration file (--config FILE, table [vehicle]; the flags below override it):
  connect, gcs, autopilot, sysid, gcs_sysids, lockstep, lockstep_period, plant_rate,
  hover_thrust, inner_loop, home, noise, height_error, horizontal_error, estimate_bands,
  airframe_drag, wind,
  latency, loss_in, loss_out, seed, log, signing_key, duration, ready_file, stats_file,
  stats_interval
                                   (same meaning as the flags)
  att_wn = 25.0, att_zeta = 0.8    roll/pitch attitude loop natural frequency rad/s, damping
  yaw_wn = 12.0, yaw_zeta = 0.9    yaw loop
  motor_tau = 0.02                 motor time constant, s
  max_body_rate = 20.0             largest accepted setpoint body rate, rad/s
  offboard_loss_timeout = 1.0      PX4 COM_OF_LOSS_T, s
  offboard_fresh = 0.5             PX4: OFFBOARD needs a setpoint this recent, s
  failsafe_hold = 1.0              PX4 failsafe: hold level at hover thrust, then land, s
  land_speed                       landing descent m/s (PX4 0.7, ArduPilot 0.5)
  land_disarm_delay = 2.0          PX4 COM_DISARM_LAND, s
  preflight_disarm = 10.0          PX4 COM_DISARM_PRFLT, s (0: off)
  guid_timeout = 3.0               ArduPilot GUID_TIMEOUT, s
  guid_options = 0                 ArduPilot GUID_OPTIONS (8: thrust is raw thrust)
  speed_up = 2.5, speed_down = 1.5 ArduPilot WPNAV_SPEED_UP/DN, m/s (thrust as climb rate)
  gcs_sysids = []                  only these source system ids may send untargeted messages
  bundle_datagrams = "auto"        UDP: one datagram per instant (as PX4) or per message (as
                                   pymavlink); auto: per instant in lockstep, per message else
  motor_input = "", motor_timeout = 0.1, motor_f_max = 0 (m g), motor_thrust_model = 1.0,
  motor_node = 0                   HIL motor-command input (docs/hil.md)
  [vehicle.rates]   NAME = Hz      stream rates: HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE,
                                   HOME_POSITION, LOCAL_POSITION_NED, GLOBAL_POSITION_INT,
                                   ODOMETRY, ATTITUDE_QUATERNION, ATTITUDE_TARGET, ATTITUDE
  [vehicle.limits]  u1_min = 0, u1_max = 19.6, u_ang_max = [60, 60, 30]   motor limits on u
  [vehicle.params]  physical parameters (default: the file's [params], else Appendix A)

default stream rates: PX4 LOCAL_POSITION_NED, ATTITUDE, ATTITUDE_QUATERNION 50 Hz, ODOMETRY
30 Hz, GLOBAL_POSITION_INT 10 Hz, ATTITUDE_TARGET 10 Hz, SYS_STATUS, EXTENDED_SYS_STATE,
HEARTBEAT 1 Hz, HOME_POSITION 0.5 Hz; ArduPilot: HEARTBEAT only until SET_MESSAGE_INTERVAL.

examples:
  gsq vehicle                                        # PX4 on udpin:127.0.0.1:14540
  gsq vehicle --gcs udpin:127.0.0.1:14550 --log flight.tlog
  gsq vehicle --connect udpout:127.0.0.1:14540       # for MAVSDK listening on udpin://:14540
  gsq vehicle --autopilot ardupilot --connect tcpin:127.0.0.1:5760
  gsq vehicle --lockstep --noise 0.02,0.01 --seed 3
  gsq vehicle --motor-input udp_multicast            # HIL: motor commands from gsq hil

Ctrl-C (SIGINT) or SIGTERM stops it cleanly (exit 0) after one statistics line."""


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{what} must be {n} comma-separated numbers, got {text!r}") from None
    if len(vals) != n:
        raise ValueError(f"{what} must be {n} comma-separated numbers, got {text!r}")
    return vals


def register(subparsers) -> None:
    p = subparsers.add_parser("vehicle", help="run the simulated MAVLink quadcopter",
                              description=_DESCRIPTION, epilog=_EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_argument_group("link")
    g.add_argument("--config", metavar="TOML", help="vehicle configuration ([vehicle] table)")
    g.add_argument("--connect", metavar="URL",
                   help="main endpoint, a pymavlink connection string "
                        "(default udpin:127.0.0.1:14540, PX4 SITL's offboard port; port 0 picks "
                        "a free one, see --ready-file)")
    g.add_argument("--gcs", metavar="URL", help="second endpoint, e.g. udpin:127.0.0.1:14550")
    g.add_argument("--autopilot", choices=("px4", "ardupilot"),
                   help="wire personality (default px4)")
    g.add_argument("--sysid", type=int, help="our MAVLink system id (default 1)")
    g.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key file (64 hex chars, or a passphrase as in "
                        "MAVProxy's 'signing setup'); unsigned or badly signed input is rejected")
    g = p.add_argument_group("time")
    g.add_argument("--lockstep", action="store_true", default=None,
                   help="simulated time advances only with setpoints (one period each)")
    g.add_argument("--lockstep-period", type=float, metavar="S",
                   help="simulated time per setpoint in lockstep (default 0.01)")
    g.add_argument("--plant-rate", type=float, metavar="HZ", help="RK4 rate (default 1000)")
    g.add_argument("--duration", type=float, metavar="S",
                   help="exit after this many wall-clock seconds (default: run until stopped)")
    g = p.add_argument_group("vehicle")
    g.add_argument("--inner-loop", choices=("ideal", "ardupilot", "px4", "auto"),
                   help="attitude loop: auto (default: the --autopilot's, as the real stacks do "
                        "it), ardupilot (input shaping ATC_INPUT_TC 0.15 s, angle boost, "
                        "spool-up, hover 0.39), px4 (P + rate PI, SIH drag 1 N s/m, hover "
                        "0.49), or ideal (PD, wn 25 rad/s; the chapter-5 comparisons) "
                        "(docs/vehicle.md)")
    g.add_argument("--guid-options", type=int, metavar="N",
                   help="ArduPilot GUID_OPTIONS (8: thrust is raw thrust, as the bridge needs; "
                        "default 0)")
    g.add_argument("--hover-thrust", type=float, metavar="T",
                   help="normalised thrust that hovers (default PX4 0.5, ArduPilot 0.39)")
    g.add_argument("--home", metavar="LAT,LON,ALT",
                   help="home position, deg, deg, m AMSL (default 47.397742,8.545594,488)")
    g = p.add_argument_group("HIL motor input (docs/hil.md)")
    g.add_argument("--motor-input", metavar="CANSPEC",
                   help="fly DroneCAN RawCommand motor commands from this CAN bus (udp_multicast"
                        "[:GROUP[:PORT]], virtual[:CH], socketcan:IF) instead of attitude setpoints: "
                        "no attitude loop; armed while commands arrive")
    g.add_argument("--motor-timeout", type=float, metavar="S",
                   help="motors stop when no command came for this long (default 0.1)")
    g.add_argument("--motor-f-max", type=float, metavar="N",
                   help="rotor force at full command, N (default m g); must match gsq hil's")
    g = p.add_argument_group("faults (all seeded)")
    g.add_argument("--noise", metavar="POS_STD,YAW_STD",
                   help="telemetry noise std: position m, yaw rad")
    g.add_argument("--height-error", metavar="STD,TAU",
                   help="estimator height error on the reported z: std m, correlation time s; 0,0: "
                        "none; auto (default): the inner loop's (px4: PX4 SIH's EKF, 0.35,6; "
                        "ardupilot: ArduCopter SITL's EKF, 0.007,2.4; ideal: none)")
    g.add_argument("--horizontal-error", metavar="STD,TAU",
                   help="the same on the reported x and y; auto (default): px4: PX4 SIH's EKF "
                        "in the air, 0.15,4.5; ardupilot: ArduCopter SITL's, 0.007,2.3; ideal: none")
    g.add_argument("--estimate-bands", choices=("auto", "px4", "ardupilot", "none"),
                   help="the estimate errors' faster part (0.08-2.56 Hz, on x, y and z), in "
                        "octave bands: px4: PX4 SIH's EKF in the air; ardupilot: ArduCopter "
                        "SITL's; auto (default): the inner loop's (ideal: none)")
    g.add_argument("--airframe-drag", choices=("auto", "ardupilot-sitl", "none"),
                   help="drag beyond the params' linear one: ardupilot-sitl: ArduPilot SITL's "
                        "frame drag (rotor momentum drag + quadratic body drag, in body axes); "
                        "auto (default): ardupilot-sitl with the ardupilot inner loop, else none")
    g.add_argument("--wind", metavar="WX,WY,WZ",
                   help="constant disturbance acceleration, world ENU, m/s^2")
    g.add_argument("--latency", type=float, metavar="S", help="added telemetry latency, s")
    g.add_argument("--loss-in", type=float, metavar="P", help="drop incoming datagrams with P")
    g.add_argument("--loss-out", type=float, metavar="P", help="drop outgoing packets with P")
    g.add_argument("--seed", type=int, help="seed of noise, loss (default 0)")
    g = p.add_argument_group("output")
    g.add_argument("--log", metavar="FILE.tlog", help="record both directions as a .tlog")
    g.add_argument("--ready-file", metavar="PATH",
                   help="write this JSON file (endpoints, bound ports, pid) once bound")
    g.add_argument("--stats-file", metavar="PATH",
                   help="write this JSON file at exit: the counters of the statistics line and "
                        "the wire latency of the controller (docs/vehicle.md)")
    p.set_defaults(func=run)


def config_from_args(args):
    """The VehicleConfig of --config with the flags applied."""
    from sim.vehicle.config import load_config

    cfg = load_config(args.config)
    ch = {}
    for flag, key in (("connect", "connect"), ("gcs", "gcs"), ("autopilot", "autopilot"),
                      ("sysid", "sysid"), ("signing_key", "signing_key"),
                      ("lockstep", "lockstep"), ("lockstep_period", "lockstep_period"),
                      ("plant_rate", "plant_rate"), ("duration", "duration"),
                      ("hover_thrust", "hover_thrust"), ("latency", "latency"),
                      ("inner_loop", "inner_loop"), ("guid_options", "guid_options"),
                      ("loss_in", "loss_in"), ("loss_out", "loss_out"), ("seed", "seed"),
                      ("log", "log"), ("ready_file", "ready_file"), ("stats_file", "stats_file"),
                      ("motor_input", "motor_input"), ("motor_timeout", "motor_timeout"),
                      ("motor_f_max", "motor_f_max"), ("estimate_bands", "estimate_bands"),
                      ("airframe_drag", "airframe_drag")):
        v = getattr(args, flag, None)
        if v is not None:
            ch[key] = v
    if args.home is not None:
        ch["home"] = _floats(args.home, 3, "--home")
    if args.noise is not None:
        ch["noise"] = _floats(args.noise, 2, "--noise")
    if args.wind is not None:
        ch["wind"] = _floats(args.wind, 3, "--wind")
    for key, flag in (("height_error", "--height-error"), ("horizontal_error", "--horizontal-error")):
        v = getattr(args, key)
        if v is not None:
            ch[key] = "auto" if v.strip() == "auto" else _floats(v, 2, flag)
    return cfg.replace(**ch) if ch else cfg


def run(args) -> int:
    from sim.vehicle.server import run as serve

    return serve(config_from_args(args))
