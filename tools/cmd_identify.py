"""``gsq identify``: estimate a vehicle profile (inner-loop response, hover thrust, drag).

From a flight log (``gsq identify LOG``: .tlog with SET_ATTITUDE_TARGET or ATTITUDE_TARGET and
ATTITUDE; ArduPilot .bin with ATT DesRoll/Roll/DesPitch/Pitch/DesYaw/Yaw and CTUN ThO/ThH; PX4
.ulg with vehicle_attitude_setpoint and vehicle_attitude), or from a short automatic manoeuvre
on a connected vehicle (``gsq identify --connect URL``: small attitude doublets per axis and a
thrust doublet at a safe height, abort on any limit, then the autopilot's own LAND). Writes
the profile as TOML (``[profile]``, gs_core.vehicle_profile) and optionally a figure of
measured vs modelled response per axis. docs/identify.md has the method and the numbers.

With ``--drag-only PROFILE`` only the drag (linear and, where the logs cover a speed range,
quadratic) is fitted, from one or more logs that need nothing but the measured attitude and
positions (a bridge flight's tlog, or a ground station's of any flight mode); everything else
is the given profile's (a shipped name or a TOML file).

Examples::

    gsq identify flight.tlog -o my-vehicle.toml --plot fit.png
    gsq identify --drag-only arducopter-sitl circles-40.tlog circles-20.tlog circles-10.tlog
    gsq identify --connect udpin:127.0.0.1:14540 -o px4.toml --plot px4.png
    gsq identify --connect tcp:127.0.0.1:5790 --speedup 5 -o arducopter.toml

Exit codes: 0 profile written; 2 a user error, a log without what is needed (the message
names what is missing) or a refused/aborted manoeuvre with too little data.
"""
from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from pathlib import Path

__all__ = ["register", "run", "data_from_log"]

#: what each log format must contain, for the refusal message
NEEDS = {
    "tlog": ("attitude setpoints (SET_ATTITUDE_TARGET sent to the vehicle, or its "
             "ATTITUDE_TARGET)", "the measured attitude (ATTITUDE)"),
    "dataflash": ("attitude targets (ATT DesRoll, DesPitch, DesYaw)",
                  "the measured attitude (ATT Roll, Pitch, Yaw)"),
    "ulog": ("attitude setpoints (vehicle_attitude_setpoint q_d)",
             "the measured attitude (vehicle_attitude q)"),
}


def register(subparsers) -> None:
    doc = __doc__
    p = subparsers.add_parser(
        "identify", help="estimate a vehicle profile from a log or a short manoeuvre",
        description=doc.split("\n\n")[0] + "\n\n" + "\n\n".join(doc.split("\n\n")[1:]),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", nargs="*", metavar="LOG",
                   help="a flight log (.tlog, .bin, .ulg); several with --drag-only")
    p.add_argument("--connect", metavar="URL",
                   help="fly the manoeuvre on this vehicle instead (pymavlink connection string)")
    p.add_argument("-o", "--out", metavar="TOML", help="write the profile here (default: print)")
    p.add_argument("--plot", metavar="PNG", help="measured vs modelled response per axis")
    p.add_argument("--json", metavar="FILE", help="write the fit and summary as JSON")
    p.add_argument("--name", help="profile name (default: from the log or the autopilot)")
    p.add_argument("--note", help="appended to the profile's source (e.g. how the vehicle was "
                                  "started)")
    p.add_argument("--angle-boost", choices=("auto", "yes", "no"), default="auto",
                   help="does the autopilot divide the thrust by cos(tilt)? auto: ArduPilot yes, "
                        "PX4 no (a log's HEARTBEAT or format), else whichever fits the vertical "
                        "balance better")
    p.add_argument("--delay-max", type=float, default=1.0, metavar="S",
                   help="largest attitude delay considered (default 1 s)")
    p.add_argument("--drag-only", metavar="PROFILE",
                   help="fit only the drag, from the LOGs (attitude and positions suffice); the "
                        "rest of the profile is PROFILE's (a shipped name or a TOML file)")
    p.add_argument("--quadratic-min-speed", type=float, default=None, metavar="M/S",
                   help="the horizontal speed (95th percentile) a flight must reach for the "
                        "quadratic drag fit (default 2 m/s; a tenth of the moving samples must "
                        "also be at half of it or slower)")
    g = p.add_argument_group("log")
    g.add_argument("--window", metavar="T0,T1",
                   help="fit only this part, s since the log's start (default: in the air)")
    g = p.add_argument_group("manoeuvre (--connect; SI units, angles in degrees)")
    g.add_argument("--speedup", type=float, default=1.0,
                   help="the vehicle's simulation speed-up (ArduCopter SITL --speedup); the "
                        "manoeuvre steps on the vehicle's clock")
    g.add_argument("--height", type=float, default=5.0, help="manoeuvre height, m (default 5)")
    g.add_argument("--amplitude", type=float, default=10.0,
                   help="attitude step, deg (default 10; yaw 2x)")
    g.add_argument("--step", type=float, default=1.0, help="step duration, s (default 1)")
    g.add_argument("--settle", type=float, default=3.0, help="hold between steps, s (default 3)")
    g.add_argument("--thrust-step", type=float, default=0.05, help="thrust step (default 0.05)")
    g.add_argument("--band", type=float, default=3.0, help="abort outside height +- band, m")
    g.add_argument("--max-distance", type=float, default=15.0,
                   help="abort beyond this distance from the take-off point, m (default 15)")
    g.add_argument("--max-time", type=float, default=120.0,
                   help="abort after this much vehicle time, s (default 120)")
    g.add_argument("--hover-guess", type=float,
                   help="thrust to start from (default: MOT_THST_HOVER / MPC_THR_HOVER)")
    g.add_argument("--tlog", metavar="FILE", help="record the manoeuvre's MAVLink traffic")
    p.set_defaults(func=run)


def _source(args) -> str:
    parts = ["gsq", "identify"]
    if args.drag_only:
        parts += ["--drag-only", Path(args.drag_only).name]   # a file by its name, as the logs
    if args.quadratic_min_speed is not None:
        parts += ["--quadratic-min-speed", f"{args.quadratic_min_speed:g}"]
    logs = args.log if isinstance(args.log, list) else [args.log] if args.log else []
    parts += [Path(x).name for x in logs]
    if args.connect:
        parts += ["--connect", args.connect]
        for k in ("speedup", "height", "amplitude", "step", "thrust_step"):
            parts += [f"--{k.replace('_', '-')}", f"{getattr(args, k):g}"]
    if args.window:
        parts += ["--window", args.window]
    if args.angle_boost != "auto":
        parts += ["--angle-boost", args.angle_boost]
    text = shlex.join(parts)
    return f"{text}; {args.note}" if args.note else text


def _window(text: str | None):
    if text is None:
        return None
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--window must be T0,T1 in seconds, got {text!r}") from None
    if not (math.isfinite(a) and math.isfinite(b) and b > a):
        raise ValueError(f"--window needs T1 > T0, got {text!r}")
    return a, b


def data_from_log(path, window=None):
    """(IdentifyData, LogData) of a flight log, or ValueError naming what is missing."""
    import numpy as np

    from gs_core.identify import IdentifyData
    from mavwire import frames
    from mavbridge.logs import read_log

    d = read_log(path)
    if (d.format == "tlog" and d.messages.get("SET_ATTITUDE_TARGET") and d.targets is not None
            and d.targets.source.startswith("ATTITUDE_TARGET")):
        # what was sent, not the vehicle's report of its target: ArduCopter reports the
        # target after its input shaping, which would hide the shaping's lag
        d = read_log(path, targets="SET_ATTITUDE_TARGET")
    need_sp, need_att = NEEDS[d.format]
    missing = [w for w, ok in ((need_sp, d.targets is not None), (need_att, d.attitude is not None))
               if not ok]
    if missing:
        found = ", ".join(f"{k} {v}" for k, v in sorted(d.messages.items()))
        raise ValueError(f"{path}: cannot identify: the log has no {' and no '.join(missing)} "
                         f"(found: {found or 'nothing'})")
    tg, at = d.targets, d.attitude
    hover = None
    if d.hover_thrust is not None:
        hover = float(np.median(d.hover_thrust[1]))
    if not np.any(np.isfinite(tg.thrust)) and hover is None:
        what = {"tlog": "a thrust in the setpoints", "dataflash": "CTUN ThO or ThH",
                "ulog": "a thrust in vehicle_attitude_setpoint"}[d.format]
        raise ValueError(f"{path}: cannot identify the hover thrust: the log has no {what}")
    t0 = d.t0_us
    sp = np.column_stack(frames.model_euler_from_mavlink(tg.roll, tg.pitch, tg.yaw))
    att = np.column_stack(frames.model_euler_from_mavlink(at.roll, at.pitch, at.yaw))
    t_pos = (d.position.t_us - t0) * 1e-6
    if window is None and len(d.position) > 10:   # in the air: 0.5 m above the lowest point
        z = d.position.pos[:, 2]
        air = np.nonzero(z > np.min(z) + 0.5)[0]
        if air.shape[0]:
            window = (float(t_pos[air[0]]), float(t_pos[air[-1]]))
    data = IdentifyData(t_att=(at.t_us - t0) * 1e-6, att=att, t_sp=(tg.t_us - t0) * 1e-6, sp=sp,
                        thrust=tg.thrust, t_pos=t_pos, pos=d.position.pos,
                        hover_estimate=hover, window=window,
                        notes=[f"setpoints: {tg.source}; attitude: {at.source}", *d.notes])
    return data, d


def drag_data_from_log(path, window=None):
    """The in-air drag samples (v, a, theta, phi, psi) of a log (gs_core.identify.drag_samples)
    and the LogData, or ValueError naming what is missing (attitude and positions suffice)."""
    import numpy as np

    from gs_core.identify import drag_samples
    from mavwire import frames
    from mavbridge.logs import read_log

    d = read_log(path)
    missing = [w for w, ok in (("the measured attitude", d.attitude is not None),
                               ("positions", d.position is not None and len(d.position) > 10))
               if not ok]
    if missing:
        found = ", ".join(f"{k} {v}" for k, v in sorted(d.messages.items()))
        raise ValueError(f"{path}: cannot fit the drag: the log has no {' and no '.join(missing)} "
                         f"(found: {found or 'nothing'})")
    t0 = d.t0_us
    at = d.attitude
    att = np.column_stack(frames.model_euler_from_mavlink(at.roll, at.pitch, at.yaw))
    try:
        return drag_samples((d.position.t_us - t0) * 1e-6, d.position.pos, (at.t_us - t0) * 1e-6,
                            att, window), d
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None


#: in a --drag-only profile's source: what follows is where the rest of the profile came from
_REST = "; everything but the drag from "


def _run_drag_only(args, p, min_speed: float) -> int:
    """``--drag-only PROFILE LOG...``: the profile with the drag fitted from the logs
    (``min_speed``: the quadratic fit's, ``--quadratic-min-speed`` or its default)."""
    import dataclasses

    import numpy as np

    from gs_core.identify import drag_fit, profile_drag
    from gs_core.vehicle_profile import resolve_profile

    if args.connect:
        raise ValueError("--drag-only fits logs: give LOGs, not --connect")
    if not args.log:
        raise ValueError("--drag-only needs at least one LOG")
    if args.window and len(args.log) > 1:
        raise ValueError("--window applies to one LOG only")
    base = resolve_profile(args.drag_only)
    parts = [drag_data_from_log(path, _window(args.window))[0] for path in args.log]
    v, a, th, ph, ps = (np.concatenate([q[i] for q in parts]) for i in range(5))
    try:
        fit = drag_fit(v, a, th, ph, ps, p.g, params_drag=p.drag[0], min_speed=min_speed)
    except ValueError as e:
        raise ValueError(f"{', '.join(args.log)}: cannot fit the drag: {e}") from None
    fit["logs"] = [Path(x).name for x in args.log]
    # what the base profile had, for the record ([profile.fit.drag.replaced])
    fit["replaced"] = {"drag": base.drag, "drag_quadratic": base.drag_quadratic,
                       **{k: v for k, v in base.fit.get("drag", {}).items() if k != "replaced"}}
    drag, dq = profile_drag(fit)
    rest = base.source.split(_REST, 1)[1] if _REST in base.source else f"{base.name}: {base.source}"
    source = _source(args) + _REST + rest
    prof = dataclasses.replace(base, name=args.name or base.name, drag=drag, drag_quadratic=dq,
                               source=source, fit=dict(base.fit, drag=fit))
    _write_profile(prof, args.out)
    if args.json:
        notes = [fit["note"]] if "note" in fit else []
        Path(args.json).write_text(json.dumps({"profile": prof.to_dict(), "notes": notes},
                                              indent=2, default=str) + "\n")
    quad = (f"drag {fit['drag_linear_total']:.3f} v + {dq:.4f} v|v| (rms {fit['rms_accel_quadratic']:.3f} "
            f"m/s^2; linear alone {fit['drag_total']:.3f}, rms {fit['rms_accel']:.3f})"
            if dq else f"drag {fit['drag_total']:.3f} 1/s (rms {fit['rms_accel']:.3f} m/s^2)")
    print(f"gsq identify: {prof.name}: {quad} over {fit['samples']} samples, speed p95 "
          f"{fit['speed_p95']:.2f} m/s -> profile drag {drag:.3f} 1/s, drag_quadratic {dq:.4f} 1/m"
          + (f"; wrote {args.out}" if args.out else ""), file=sys.stderr)
    if "note" in fit:
        print(f"gsq identify: note: {fit['note']}", file=sys.stderr)
    return 0


def run(args) -> int:
    from gs_core.identify import QUADRATIC_MIN_SPEED, identify
    from gs_core.params import Params

    if args.quadratic_min_speed is not None and not (
            args.quadratic_min_speed > 0 and math.isfinite(args.quadratic_min_speed)):
        raise ValueError(f"--quadratic-min-speed must be > 0, got {args.quadratic_min_speed}")
    min_speed = QUADRATIC_MIN_SPEED if args.quadratic_min_speed is None else args.quadratic_min_speed
    if args.drag_only:
        return _run_drag_only(args, Params(), min_speed)
    if len(args.log) > 1:
        raise ValueError("give one LOG (several only with --drag-only)")
    args.log = args.log[0] if args.log else None
    if bool(args.log) == bool(args.connect):
        raise ValueError("give a LOG or --connect URL (one of them)")
    if not (args.delay_max > 0 and math.isfinite(args.delay_max)):
        raise ValueError(f"--delay-max must be > 0, got {args.delay_max}")
    summary: dict = {}
    boost = {"yes": True, "no": False, "auto": None}[args.angle_boost]
    if args.log:
        data, log = data_from_log(args.log, _window(args.window))
        if boost is None and log.autopilot in (3, 12):   # ArduPilot boosts, PX4 does not
            boost = log.autopilot == 3
        name = args.name or Path(args.log).stem
        summary["log"] = log.summary()["path"]
    else:
        from tools.identify_flight import ManoeuvreConfig, ManoeuvreError, fly_manoeuvre

        cfg = ManoeuvreConfig(height=args.height, amplitude=args.amplitude, step=args.step,
                              settle=args.settle, thrust_step=args.thrust_step, band=args.band,
                              max_distance=args.max_distance, max_time=args.max_time,
                              speedup=args.speedup, hover_guess=args.hover_guess)
        try:
            data, summary = fly_manoeuvre(args.connect, cfg, tlog=args.tlog,
                                          say=lambda s: print(s, file=sys.stderr, flush=True))
        except ManoeuvreError as e:
            raise ValueError(str(e)) from None
        if boost is None:
            boost = summary.get("autopilot") == "ardupilot"
        name = args.name or f"{summary.get('autopilot', 'vehicle')}-identified"
        if summary.get("aborted"):
            print(f"gsq identify: the manoeuvre was aborted ({summary['aborted']}); fitting what "
                  "was recorded", file=sys.stderr)
    p = Params()
    try:
        res = identify(data, name=name, source=_source(args), g=p.g, params_drag=p.drag[0],
                       angle_boost=boost, delay_max=args.delay_max, quadratic_min_speed=min_speed)
    except ValueError as e:
        raise ValueError(f"{args.log or args.connect}: cannot identify: {e}") from None
    prof = res.profile
    _write_profile(prof, args.out)
    if args.plot:
        from tools.plots import plot_identification

        plot_identification(res, args.plot, title=f"gsq identify: {prof.name} ({prof.source})")
    out = {"profile": prof.to_dict(), "notes": res.notes,
           "manoeuvre": {k: v for k, v in summary.items() if k != "log"} if args.connect else None}
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2, default=str) + "\n")
    line = ", ".join(f"{ax} wn {f.wn:.2f} zeta {f.zeta:.2f} delay {f.delay * 1000:.0f} ms "
                     f"(63 % {f.lag63 * 1000:.0f} ms, r2 {f.r2:.3f})" for ax, f in res.axes.items())
    print(f"gsq identify: {prof.name}: hover {prof.hover_thrust:.3f}, drag {prof.drag:.3f} 1/s"
          + (f" + {prof.drag_quadratic:.4f} v|v|" if prof.drag_quadratic else "") + ", "
          f"angle boost {str(prof.angle_boost).lower()}; {line}"
          + (f"; wrote {args.out}" if args.out else ""), file=sys.stderr)
    for n in res.notes:
        print(f"gsq identify: note: {n}", file=sys.stderr)
    return 0


def _write_profile(prof, out: str | None) -> None:
    """The profile's TOML to ``out`` (-o), else to stdout."""
    text = _toml(prof)
    if out:
        Path(out).write_text(text)
    else:
        sys.stdout.write(text)


def _toml(prof) -> str:
    import tomli_w

    d = prof.to_dict()
    # identified: drag_quadratic is written even when 0 (to_dict leaves it out then), next to
    # drag, so that the file shows the term was considered ([profile.fit.drag] note says why 0)
    out = {}
    for k, v in d.items():
        if k != "drag_quadratic":
            out[k] = v
        if k == "drag":
            out["drag_quadratic"] = prof.drag_quadratic
    return tomli_w.dumps({"profile": _rounded(out)})


def _rounded(v):
    if isinstance(v, float):
        return float(f"{v:.6g}")
    if isinstance(v, dict):
        return {k: _rounded(x) for k, x in v.items() if x is not None}
    if isinstance(v, (list, tuple)):
        return [_rounded(x) for x in v]
    return v
