"""``gsq simulate``: offline closed-loop simulation of a thesis scenario (no network).

Designs the gain table once (or loads one with ``--table``), builds the controller, flies the
scenario against the nonlinear plant (RK4 at ``--plant-rate``, default 1 kHz), prints a short
summary and optionally writes the metrics JSON (``--json``, keys in :mod:`sim.metrics`) and a
figure (``--plot``: one PNG, panels in :mod:`tools.plots`).

Examples::

    gsq simulate --scenario circle-tangent --scheduler fixed --feedback state --control p
    gsq simulate --scenario lissajous --scheduler sector --psi-tol 0.5236 --control pi \\
        --feedback output --x-hat-error 0.5,0.2 --duration 30 --json out.json --plot out.png
    gsq simulate --scenario helix --set turns=2 --set duration=40 --noise 0.02,0.01 --seed 1

Initial state (``--start``): by default the vehicle starts on the reference the controller is
given: hovering at C^T r(0) (at rest) without ``--feedforward``, on the full flatness reference
x_ref(0) (with its velocity and attitude) with it.

Exit codes: 0 the run completed, 1 it diverged (the JSON still holds the metrics and the
reason), 2 a user error (bad option or file, or a schedule refused because its worst yaw
deviation exceeds delta_crit; ``--force`` runs it anyway).
"""
from __future__ import annotations

import argparse
import math
import sys

__all__ = ["register", "run", "simulate_case", "simulate_run", "prepare_case", "case_metrics",
           "make_plant", "add_scenario_options", "add_controller_options", "trajectory_from_args",
           "table_and_config", "config_from_args", "table_sector_width"]

_CONFIG_IGNORE = ("vehicle", "bridge", "hil", "sim")

_DESCRIPTION = """\
Offline closed-loop simulation (no network): design the gain table once (or load --table),
fly a scenario against the nonlinear model (4.4) integrated with RK4 at --plant-rate, print a
short summary, and write the metrics JSON (--json) and one PNG figure (--plot)."""

_EPILOG = """\
examples:
  gsq simulate --scenario circle-tangent --scheduler fixed --feedback state --control p
  gsq simulate --scenario lissajous --scheduler sector --psi-tol 0.5236 --control pi \\
      --feedback output --x-hat-error 0.5,0.2 --duration 30 --json out.json --plot out.png
  gsq simulate --scenario helix --set turns=2 --set duration=40 --noise 0.02,0.01 --seed 1

initial state (--start auto): hovering at C^T r(0) without --feedforward, on the full
reference x_ref(0) with it.
exit codes: 0 completed, 1 diverged (the JSON holds the reason), 2 user error (including a
schedule refused because its worst yaw deviation exceeds delta_crit; --force runs it)."""


def add_scenario_options(p: argparse.ArgumentParser) -> None:
    """The scenario options shared by ``gsq simulate`` and ``gsq fly`` (read back by
    :func:`trajectory_from_args`): --scenario, --set, --scenario-file, --reference."""
    g = p.add_argument_group("scenario")
    g.add_argument("--scenario", default=None,
                   help="hover, step, circle, circle-tangent, helix or lissajous "
                        "(default circle-tangent, or the scenario-file's 'scenario')")
    g.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="scenario parameter override, repeatable (e.g. radius=3, "
                        "z_levels=[0,2,4]); values are TOML literals")
    g.add_argument("--scenario-file", metavar="TOML",
                   help="scenario parameters as TOML keys (optional key scenario = \"name\"); "
                        "--set wins over the file")
    g.add_argument("--reference", metavar="CSV",
                   help="fly a CSV trajectory (columns t, x, y, z, psi) instead of a scenario")


def add_controller_options(p: argparse.ArgumentParser, *, feedback: bool = True) -> None:
    """The controller options shared by ``gsq simulate`` and ``gsq fly`` (read back by
    :func:`table_and_config`): --config, --table, --scheduler, --psi-tol, --control, --wu,
    --w-sigma, --feedforward, --force, and --feedback if ``feedback``."""
    g = p.add_argument_group("controller")
    g.add_argument("--config", metavar="TOML", help="gs_core config (params, design, observer, "
                                                    "limits, schedule)")
    g.add_argument("--table", metavar="NPZ",
                   help="use a saved gain table instead of designing one (control mode, weights "
                        "and dt then come from the table)")
    g.add_argument("--scheduler", choices=("fixed", "switch", "sector", "interp", "exact"),
                   help="gain scheduler (default: the config's, sector)")
    g.add_argument("--psi-tol", type=float, metavar="RAD",
                   help="sector width (sector, interp; must be 2 pi / n) or switch tolerance")
    g.add_argument("--control", choices=("p", "pi"), help="P or PI (default: the config's, pi)")
    if feedback:
        g.add_argument("--feedback", choices=("state", "output"), default="output",
                       help="full state, or (x, y, z, psi) with the observer (default output)")
    g.add_argument("--wu", type=float, metavar="W", help="R = W I4 (default 0.001)")
    g.add_argument("--w-sigma", type=float, metavar="W", help="Q_sigma = W I4 (PI; default 1)")
    g.add_argument("--feedforward", action="store_true",
                   help="give the controller the flatness feedforward (x_ref, u_ref)")
    g.add_argument("--force", action="store_true",
                   help="run a schedule whose worst yaw deviation exceeds delta_crit")
    g.add_argument("--no-design-cache", action="store_true",
                   help="design the table even where the design cache holds it "
                        "(tools.design_cache; GSQ_CACHE_DIR= switches the cache off)")


def add_profile_options(p: argparse.ArgumentParser) -> None:
    """--vehicle-profile and --design-model of ``gsq simulate`` (read by :func:`table_and_config`
    with ``profile_ok`` and by :func:`run`)."""
    g = p.add_argument_group("vehicle flown through attitude setpoints")
    g.add_argument("--vehicle-profile", metavar="NAME|TOML",
                   help="fly the plant behind an inner loop that realises this profile (a "
                        "shipped name, e.g. arducopter-sitl, or a TOML file with a [profile] "
                        "table: attitude lag and delay, hover thrust, angle boost, drag) and "
                        "design for it (the profile model)")
    g.add_argument("--design-model", choices=("profile", "thesis"), default=None,
                   help="with --vehicle-profile: design for the profile (default) or use the "
                        "thesis model (4.4) mapped like the bridge's attitude_setpoint (the "
                        "observer's next-step attitude), for comparison")


def profile_from_args(args):
    """The VehicleProfile of --vehicle-profile, or None."""
    from gs_core.vehicle_profile import resolve_profile

    from tools.cli import UserError

    path = getattr(args, "vehicle_profile", None)
    if getattr(args, "design_model", None) and not path:
        raise UserError("--design-model needs --vehicle-profile")
    if not path:
        return None
    try:
        return resolve_profile(path)  # a shipped name (e.g. arducopter-sitl) or a TOML file
    except ValueError as e:
        raise UserError(str(e)) from None


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate", help="closed-loop simulation of a scenario against the nonlinear model",
        description=_DESCRIPTION, epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_scenario_options(p)
    g = p.add_argument_group("run")
    g.add_argument("--duration", type=float, metavar="S",
                   help="simulated time, s (default: the trajectory's duration)")
    g.add_argument("--start", choices=("auto", "reference", "hover"), default="auto",
                   help="initial state (default auto: hover at C^T r(0), or x_ref(0) with "
                        "--feedforward)")
    add_controller_options(p, feedback=True)
    from tools.step_backend import add_step_backend_option

    # numpy by default: gsq sweep's batched runs are bit-identical to it (sim.batch)
    add_step_backend_option(p, default="numpy")
    add_profile_options(p)
    g = p.add_argument_group("plant")
    g.add_argument("--plant-rate", type=float, default=1000.0, metavar="HZ",
                   help="RK4 rate of the plant, a multiple of the control rate (default 1000)")
    g.add_argument("--noise", metavar="STD",
                   help="measurement noise std: 'pos,yaw' (m, rad), 4 values (x,y,z,psi) or 12 "
                        "(full state); state feedback gets pos on x,y,z and yaw on the angles")
    g.add_argument("--wind", metavar="WX,WY,WZ",
                   help="constant disturbance acceleration, world ENU, m/s^2")
    g.add_argument("--x-hat-error", metavar="POS,YAW",
                   help="initial estimate error (output feedback): 'pos,yaw' adds pos m to x, y, "
                        "z and yaw rad to psi; or 12 values")
    g.add_argument("--model-error", metavar="KEY=FRAC,...",
                   help="the plant's true parameters off the design's by a fraction: mass, "
                        "inertia (I1, I2, I3), drag (k1..k6), e.g. mass=0.1,drag=-0.2 "
                        "(sim.model_error)")
    g.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    g = p.add_argument_group("output")
    g.add_argument("--json", metavar="PATH", help="write the metrics JSON ('-' for stdout)")
    g.add_argument("--plot", metavar="PNG", help="write the figure (one PNG with all panels)")
    g.add_argument("--quiet", action="store_true", help="no summary")
    p.set_defaults(func=run)


# -- option parsing ------------------------------------------------------------------

def _floats(opt: str, text: str, sizes: tuple[int, ...]) -> list[float]:
    from tools.cli import UserError

    try:
        vals = [float(v) for v in text.replace(" ", "").split(",") if v != ""]
    except ValueError:
        raise UserError(f"{opt} {text!r}: expected comma-separated numbers") from None
    if len(vals) not in sizes:
        raise UserError(f"{opt} {text!r}: expected {' or '.join(map(str, sizes))} numbers, "
                        f"got {len(vals)}")
    if not all(map(math.isfinite, vals)):
        raise UserError(f"{opt} {text!r}: values must be finite")
    return vals


def _noise(text: str | None):
    """(output std (4,), state std (12,)) from --noise."""
    from gs_core.model import IPSI, IX, IY, IZ

    from tools.cli import UserError

    if text is None:
        return None, None
    v = _floats("--noise", text, (2, 4, 12))
    if min(v) < 0:
        raise UserError(f"--noise {text!r}: std must be >= 0")
    if len(v) == 12:
        return [v[IX], v[IY], v[IZ], v[IPSI]], v
    out = [v[0], v[0], v[0], v[1]] if len(v) == 2 else v
    state = [out[0], out[1], out[2], out[3], out[3], out[3]] + [0.0] * 6
    return out, state


def _x_hat_error(text: str | None):
    if text is None:
        return None
    v = _floats("--x-hat-error", text, (2, 12))
    if len(v) == 12:
        return v
    return [v[0], v[0], v[0], 0.0, 0.0, v[1]] + [0.0] * 6


def _model_error(text: str | None) -> dict:
    """{key: fraction} of --model-error ('' or None: {})."""
    from sim.model_error import KEYS

    from tools.cli import UserError

    if not text:
        return {}
    out: dict = {}
    for item in text.replace(" ", "").split(","):
        key, sep, val = item.partition("=")
        if not sep or key not in KEYS:
            raise UserError(f"--model-error {text!r}: expected KEY=FRAC with KEY one of "
                            f"{', '.join(KEYS)}")
        try:
            v = float(val)
        except ValueError:
            raise UserError(f"--model-error {item!r}: {val!r} is not a number") from None
        if not (math.isfinite(v) and v > -1.0):
            raise UserError(f"--model-error {item!r}: a fraction must be finite and > -1")
        out[key] = v
    return out


def _toml_value(opt: str, key: str, text: str):
    import tomllib

    from tools.cli import UserError

    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        raise UserError(f"{opt} {key}={text}: not a number, array or quoted string") from None


def _scenario_overrides(args) -> tuple[str | None, dict]:
    """(scenario name from the file or None, overrides) from --scenario-file and --set."""
    import tomllib

    from tools.cli import UserError

    name = None
    over: dict = {}
    if args.scenario_file:
        try:
            with open(args.scenario_file, "rb") as fh:
                d = tomllib.load(fh)
        except FileNotFoundError:
            raise UserError(f"scenario file not found: {args.scenario_file}") from None
        except tomllib.TOMLDecodeError as e:
            raise UserError(f"scenario file {args.scenario_file} is not valid TOML: {e}") from None
        name = d.pop("scenario", None)
        if name is not None and not isinstance(name, str):
            raise UserError(f"scenario file {args.scenario_file}: 'scenario' must be a string")
        for k, v in d.items():
            if isinstance(v, dict):
                raise UserError(f"scenario file {args.scenario_file}: [{k}] tables are not "
                                f"scenario parameters; write plain keys")
        over.update(d)
    for item in args.overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UserError(f"--set {item!r}: expected KEY=VALUE")
        over[key] = _toml_value("--set", key, text.strip())
    return name, over


def _trajectory(args):
    from gs_core.reference import SCENARIOS, CsvTrajectory, make_scenario

    from tools.cli import UserError

    file_name, over = _scenario_overrides(args)
    if args.reference:
        if args.scenario or file_name or over:
            raise UserError("--reference flies a CSV trajectory: drop --scenario, --set and "
                            "--scenario-file")
        return CsvTrajectory(args.reference)
    name = args.scenario or file_name or "circle-tangent"
    if name not in SCENARIOS:
        raise UserError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    return make_scenario(name, **over)


def config_from_args(args, *, design_profile: bool = False):
    """The Config of ``--config`` with the command-line overrides applied: the one way every
    command (``gsq design``, ``simulate``, ``fly``, ``hil``) turns its flags into a configuration.

    Reads the flags the command has (``getattr``; a missing flag or ``None`` keeps the file's
    value): --control, --psi-tol, --wu, --w-sigma, --dt, --observer, --observer-factor,
    --scheduler, --force. ``--wu W`` sets R = W I4 of the model being designed: ``wu_profile``
    when ``design_profile`` (a design for a vehicle profile), ``wu`` otherwise. Tables of other
    tools (``_CONFIG_IGNORE``) are skipped.
    """
    from gs_core.config import Config

    def flag(name):
        return getattr(args, name, None)

    cfg = Config.from_toml(args.config, ignore=_CONFIG_IGNORE) if flag("config") else Config()
    wu = flag("wu")
    over = {
        "design": {"control": flag("control"), "psi_tol": flag("psi_tol"),
                   "w_sigma": flag("w_sigma"), "dt": flag("dt"),
                   ("wu_profile" if design_profile else "wu"): None if wu is None else (wu,) * 4},
        "observer": {"method": flag("observer"), "factor": flag("observer_factor")},
        "schedule": {"scheduler": flag("scheduler"), "force": True if flag("force") else None},
    }
    return cfg.replace(**{name: {k: v for k, v in kv.items() if v is not None}
                          for name, kv in over.items()})


def table_sector_width(cfg) -> float:
    """Sector width of the table a scheduler needs: the fine grid for ``switch``."""
    s = cfg.schedule
    return s.switch_resolution if s.scheduler == "switch" else cfg.design.psi_tol


def _table_and_config(args, *, profile_ok: bool = False):
    """(GainTable, scheduler name, switch psi_tol or None, force).

    A profile table (designed for a vehicle profile) is refused unless ``profile_ok`` (the
    bridge does not map its command yet); with --vehicle-profile (and --design-model profile,
    the default) the table is designed for the profile."""
    from gs_core.table import GainTable

    from tools.cli import UserError

    profile = profile_from_args(args) if profile_ok else None
    design_profile = profile if getattr(args, "design_model", None) != "thesis" else None

    cfg = config_from_args(args, design_profile=design_profile is not None)
    scheduler = cfg.schedule.scheduler
    force = cfg.schedule.force
    if args.table:
        table = GainTable.load(args.table)
        for opt, val in (("--wu", args.wu), ("--w-sigma", args.w_sigma)):
            if val is not None:
                raise UserError(f"{opt} is a design option; with --table the table's design is "
                                f"used (drop {opt} or --table)")
        if args.control and args.control != table.control:
            raise UserError(f"--control {args.control} conflicts with the table "
                            f"({table.control}); the control mode comes from the table")
        tol = args.psi_tol
        if tol is not None and scheduler in ("sector", "interp") \
                and abs(tol - table.sector_width) > 1e-3:
            raise UserError(f"--psi-tol {tol:g} differs from the table's sector width "
                            f"{table.sector_width:.6g} rad (design a new table or drop --psi-tol)")
        switch_tol = None
        if scheduler == "switch":
            switch_tol = tol if tol is not None else float(table.meta["design"]["psi_tol"])
        if table.model_kind == "profile" and not profile_ok:
            raise UserError(f"{args.table} was designed for a vehicle profile "
                            f"({table.profile.name}); this command flies thesis-model tables only")
        if table.model_kind == "profile" and getattr(args, "design_model", None) == "thesis":
            raise UserError("--design-model thesis conflicts with a profile table (--table)")
        return table, scheduler, switch_tol, force

    from tools.design_cache import cached_table

    width = table_sector_width(cfg)
    if scheduler == "switch" and not force:
        # refuse before designing the fine (360-sector) table: delta_crit needs one design
        from gs_core.design import critical_yaw_deviation, design_point

        fb = getattr(args, "feedback", "output")
        dc = critical_yaw_deviation(design_point(0.0, cfg, design_profile), cfg, fb,
                                    profile=design_profile)
        worst = cfg.design.psi_tol + 0.5 * width
        if worst > dc:
            raise UserError(f"scheduler 'switch' allows a yaw deviation of up to {worst:.3f} rad "
                            f"from its design point, beyond delta_crit = {dc:.3f} rad ({fb} feedback): "
                            "the frozen closed loop is unstable there; choose a smaller psi_tol "
                            "(--force runs it anyway)")
    try:
        table, _ = cached_table(cfg, width, design_profile,
                                use_cache=not getattr(args, "no_design_cache", False))
    except ValueError as e:
        if design_profile is None:
            raise
        raise UserError(f"design for profile {design_profile.name!r} failed: {e}") from None
    switch_tol = cfg.design.psi_tol if scheduler == "switch" else None
    return table, scheduler, switch_tol, force


#: public names of the helpers other subcommands (``gsq fly``) reuse
trajectory_from_args = _trajectory
table_and_config = _table_and_config


def _progress(n_steps: int):
    """A tqdm wrapper on long runs when stderr is a terminal, else None."""
    if n_steps < 1000 or not sys.stderr.isatty():
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is in the cli extra
        return None
    return lambda it: tqdm(it, desc="simulate", unit="step", leave=False, file=sys.stderr,
                           mininterval=0.25)


def _fmt(v, spec=".3g") -> str:
    return "-" if v is None else format(v, spec)


def _summary(m: dict, res) -> list[str]:
    tol = "" if m["psi_tol"] is None else f" psi_tol {m['psi_tol']:.4g} rad,"
    lines = [
        f"{m['scenario']}: {m['scheduler']}{tol} {m['control'].upper()}, {m['feedback']} feedback"
        f"{', feedforward' if m['feedforward'] else ''}; {m['duration_s']:g} s at "
        f"{1.0 / m['dt_s']:.0f} Hz, plant {m['plant_rate_hz']:.0f} Hz",
        f"  tracking: rmse pos {_fmt(m['rmse_pos_m'])} m (x {_fmt(m['rmse_x_m'])}, y "
        f"{_fmt(m['rmse_y_m'])}, z {_fmt(m['rmse_z_m'])}), max {_fmt(m['max_pos_err_m'])} m, "
        f"final {_fmt(m['final_pos_err_m'])} m; rmse yaw {_fmt(m['rmse_yaw_rad'])} rad, final "
        f"{_fmt(m['final_yaw_err_rad'])} rad",
        "  inputs: peak |u| " + " ".join(_fmt(v) for v in m["u_peak"]) + "; max jump "
        + " ".join(_fmt(v) for v in m["u_jump_max"]) + f"; switches {m['switches']}",
    ]
    if m["feedback"] == "output":
        lines.append(f"  observer error at 3 s: {_fmt(m['observer_err_at_3s'])}")
    lines.append(f"  tilt command: {m['tilt_oscillation']['reason']}")
    if m.get("schedule_warning"):
        lines.append(f"  warning: {m['schedule_warning']}")
    rt = f"{m['wall_s']:.2f} s wall, {_fmt(m['realtime_factor'], '.0f')}x real time"
    if m["diverged"]:
        lines.append(f"  DIVERGED at t = {m['t_end_s']:.2f} s: {m['diverged_reason']} ({rt})")
    else:
        lines.append(f"  ok ({rt})")
    return lines


def prepare_case(args, design=None, trajectory=None, *, note: bool = True,
                 controller=None) -> dict:
    """Everything ``gsq simulate`` builds from ``args`` before it flies: ``trajectory``,
    ``table``, ``controller``, ``plant`` and the keyword arguments ``sim_kw`` of
    :func:`sim.closed_loop.simulate` (duration, feedforward, start, x_hat0_error).

    ``design``: the ``(table, scheduler, switch_tol, force)`` of :func:`table_and_config` for
    these ``args`` (``gsq sweep`` designs each table once); default: designed here.
    ``trajectory``: the trajectory of these ``args`` when already built (``gsq sweep`` builds
    one per batch family: the same scenario, parameters and files); default: built here.
    ``note``: print the step backend's note on stderr for a backend other than numpy (``gsq
    sweep`` does not, once per case).
    ``controller``: the controller of these ``args`` when already built (``gsq sweep`` builds
    one per batch family: the same design, feedback and step backend); default: built here.
    """
    from tools.cli import UserError
    from tools.step_backend import make_controller

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UserError(f"--duration must be > 0, got {args.duration}")
    if not (math.isfinite(args.plant_rate) and args.plant_rate > 0):
        raise UserError(f"--plant-rate must be > 0 Hz, got {args.plant_rate}")
    out_noise, state_noise = _noise(args.noise)
    wind = _floats("--wind", args.wind, (3,)) if args.wind else None
    x_err = _x_hat_error(args.x_hat_error)
    model_error = _model_error(getattr(args, "model_error", None))
    if trajectory is None:
        trajectory = _trajectory(args)  # cheap checks before the table design

    table, scheduler, switch_tol, force = design if design is not None else \
        _table_and_config(args, profile_ok=True)
    profile = profile_from_args(args)
    if table.model_kind == "profile" and profile is None:
        profile = table.profile  # fly the vehicle the table was designed for
    if model_error and profile is not None:
        raise UserError("--model-error applies to the thesis plant (4.4); with a vehicle "
                        "profile the inner loop's own response is the model (drop one)")
    try:  # the numpy core unless --step-backend (a sweep parameter too) says otherwise
        if controller is None:
            controller = make_controller(args, table, "gsq simulate", default="numpy",
                                         say_numpy=False, say=note, feedback=args.feedback,
                                         scheduler=scheduler, psi_tol=switch_tol, force=force)
    except UserError as e:
        hint = " (--force runs it anyway)" if "delta_crit" in str(e) else ""
        raise UserError(f"{e}{hint}") from None
    plant = make_plant(table, controller, profile, rate=args.plant_rate, wind=wind,
                       output_noise=out_noise, state_noise=state_noise, seed=args.seed,
                       model_error=model_error)
    duration = trajectory.duration if args.duration is None else args.duration
    sim_kw = dict(duration=duration, feedforward=args.feedforward, start=args.start,
                  x_hat0_error=x_err if args.feedback == "output" else None)
    return dict(trajectory=trajectory, table=table, controller=controller, plant=plant,
                sim_kw=sim_kw, model_error=model_error)


#: the reference tilts of recent cases (a sweep flies one trajectory many times)
_REF_TILT: dict = {}


def _reference_tilt(trajectory, table, dt: float, duration: float):
    """:func:`gs_core.spectrum.reference_tilt`, kept for the last few (trajectory, params)."""
    import json

    from gs_core.spectrum import reference_tilt

    key = (trajectory.name, json.dumps(trajectory.params_dict(), sort_keys=True, default=str),
           repr(table.params), dt, duration)
    if key not in _REF_TILT:
        if len(_REF_TILT) >= 8:
            _REF_TILT.pop(next(iter(_REF_TILT)))
        _REF_TILT[key] = reference_tilt(trajectory, table.params, dt, duration)
    return _REF_TILT[key]


def case_metrics(args, case: dict, res) -> dict:
    """The metrics ``gsq simulate`` reports for the run ``res`` of a :func:`prepare_case`."""
    return case_metrics_runs([(args, case, res)])[0]


def case_metrics_runs(runs) -> list[dict]:
    """:func:`case_metrics` of several runs ``[(args, case, res), ...]``, equal to one call per
    run: the runs of one trajectory and table (the same objects, as the cases of one batch
    family share them), feedback, sample period and duration get their metrics together
    (:func:`sim.metrics.metrics_runs`; the reference tilt, the table's hash and the scenario's
    parameters once)."""
    from sim.metrics import metrics_runs

    groups: dict = {}
    for i, (args, case, res) in enumerate(runs):
        key = (id(case["trajectory"]), id(case["table"]), args.feedback, res.dt, res.duration)
        groups.setdefault(key, []).append(i)
    out: list = [None] * len(runs)
    for idx in groups.values():
        args, case, res = runs[idx[0]]
        trajectory, table = case["trajectory"], case["table"]
        shared = dict(scenario_params=trajectory.params_dict(), table_hash=table.content_hash,
                      delta_crit=table.delta_crit[args.feedback])
        extras = []
        for i in idx:
            me = runs[i][1]["model_error"]
            extras.append({**shared, **({"model_error": me} if me else {})})
        ms = metrics_runs([runs[i][2] for i in idx], seeds=[runs[i][0].seed for i in idx],
                          scenario=trajectory.name,
                          reference_tilt=_reference_tilt(trajectory, table, res.dt, res.duration),
                          extras=extras)
        for i, m in zip(idx, ms):
            out[i] = m
    return out


def simulate_case(args, design=None, *, progress: bool = True, note: bool = True):
    """Run the closed loop that ``gsq simulate`` with ``args`` runs, without printing or writing.

    Parameters
    ----------
    args : argparse.Namespace
        As parsed by the ``gsq simulate`` parser.
    design : tuple, optional
        As :func:`prepare_case`.
    progress : bool
        A progress bar on long runs in a terminal.
    note : bool
        As :func:`prepare_case`.

    Returns
    -------
    (trajectory, table, SimResult, metrics dict)
    """
    case, res = simulate_run(args, design, progress=progress, note=note)
    return case["trajectory"], case["table"], res, case_metrics(args, case, res)


def simulate_run(args, design=None, *, progress: bool = True, note: bool = True):
    """:func:`simulate_case`'s run: the case of :func:`prepare_case` (its controller, plant,
    trajectory, table) and the closed loop's :class:`sim.closed_loop.SimResult`."""
    from sim.closed_loop import simulate

    case = prepare_case(args, design, note=note)
    n_steps = int(math.floor(case["sim_kw"]["duration"] / case["controller"].dt + 1e-9))
    res = simulate(case["controller"], case["trajectory"], plant=case["plant"],
                   progress=_progress(n_steps) if progress else None, **case["sim_kw"])
    return case, res


def make_plant(table, controller, profile, *, rate, wind, output_noise, state_noise, seed,
               model_error=None):
    """The plant ``gsq simulate`` flies: :class:`sim.plant.Plant` of the table's params (with
    the ``model_error`` fractions of :mod:`sim.model_error`), or the inner-loop plant of
    ``profile``."""
    from sim.plant import Plant

    kw = dict(rate=rate, wind=wind, output_noise=output_noise, state_noise=state_noise,
              seed=seed)
    if profile is None:
        if model_error:
            from sim.model_error import perturbed

            params, gain = perturbed(table.params, **model_error)
            return Plant(params, input_gain=gain, **kw)
        return Plant(table.params, **kw)
    from gs_core.model import IPHI, ITHETA
    from sim.inner_loop import InnerLoopPlant, thesis_bridge_setpoint

    thesis = table.model_kind == "thesis"
    # measured roll and pitch: the noise of the attitude in --noise (as the state's)
    att_noise = None if state_noise is None else [state_noise[ITHETA], state_noise[IPHI]]
    return InnerLoopPlant(table.params, profile, measure_attitude=not thesis,
                          attitude_noise=att_noise,
                          setpoint_of=thesis_bridge_setpoint(controller) if thesis else None,
                          **kw)


def run(args) -> int:
    from sim.metrics import dumps

    from tools.cli import UserError

    from pathlib import Path

    for opt, path in (("--json", args.json), ("--plot", args.plot)):
        if path and path != "-" and not Path(path).resolve().parent.is_dir():
            raise UserError(f"{opt} {path}: directory {Path(path).parent} does not exist")
    if args.x_hat_error is not None and args.feedback == "state":
        print("gsq simulate: note: --x-hat-error has no effect with state feedback",
              file=sys.stderr)
    case, res = simulate_run(args)
    # the metrics of the case, and which step ran them (as gsq fly's and gsq hil's JSON)
    m = {**case_metrics(args, case, res),
         "step_backend": getattr(case["controller"], "backend", "numpy")}
    if not args.quiet:
        for line in _summary(m, res):
            print(line)
    if args.json:
        text = dumps(m, indent=2, sort_keys=True)
        if args.json == "-":
            print(text)
        else:
            try:
                with open(args.json, "w", encoding="utf-8") as fh:
                    fh.write(text + "\n")
            except OSError as e:
                raise UserError(f"cannot write {args.json}: {e.strerror}") from None
    if args.plot:
        from tools.plots import plot_result

        try:
            plot_result(res, args.plot, metrics=m,
                        reference_tilt=_reference_tilt(case["trajectory"], case["table"], res.dt,
                                                       res.duration))
        except OSError as e:
            raise UserError(f"cannot write {args.plot}: {e.strerror}") from None
    return 1 if res.diverged else 0
