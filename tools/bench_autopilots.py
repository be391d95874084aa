"""The real autopilots side by side (``gsq bench --only autopilots``): the thesis' tangent-yaw
circle, helix and Lissajous (raised to z = 2, 6, 10 m, with its z steps) on ArduCopter SITL,
PX4 SIH and PX4 SIH with its linear drag off (``SIH_KDV`` 0), flown

- by the autopilot's own position controller (:mod:`mavbridge.position_target`): position and
  yaw targets only, and with velocity, acceleration and yaw-rate feed-forward;
- by the bridge, ``gsq fly --profile ardupilot|px4 --feedforward`` (the core on the
  autopilot's attitude path) with the thesis' design, with its default ``--timing rate`` and
  with ``--timing event``;
- by the bridge with the design for the stack's identified inner loop, ``gsq fly
  --vehicle-profile arducopter-sitl|px4-sih|px4-sih-kdv0 --feedforward --timing event``
  (the thesis' design is not flown on the drag-off stack).

Every flight flies the same plan (:func:`gs_core.flight_plan.flight_plan` with its run-in and
run-out legs, both flown by the autopilot's own controller too), and the RMSE is over the
mission leg only.

Every flight gets a fresh stack (:mod:`tools.autopilots`) and is checked from its own tlog and
CSV (:mod:`mavbridge.outcome_check`): RMSE of the mission leg against the LOCAL_POSITION_NED
telemetry the flight used (the same metric for every row), disarmed per HEARTBEAT, touchdown
speed, landed per the vehicle's land detector; and the tilt command's verdict on sustained
oscillation (:mod:`gs_core.spectrum`): for the bridge the setpoints it sent (``gsq fly``'s
``tilt_oscillation``), for the autopilot's own controller its ATTITUDE_TARGET in the tlog. ArduCopter's own controller flies at
``--speedup 5`` (its tracking was unchanged within 0.3 % from 1 to 5, README); the bridge and
everything on PX4 fly in real time. ``--quick``: the circle only; ``--scenario``: the
trajectories named; ``--flight``: the flights named (keys of :data:`FLIGHTS`). All of it takes
about an hour.
The flights' tlogs and CSVs are kept in ``$GSQ_BENCH_LOGS`` if that is set (``gsq autopilot
check`` reads them), else removed.
"""
from __future__ import annotations

import csv
import json
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

#: (name, scenario, overrides for make_scenario, the same as gsq fly --set values)
TRAJECTORIES = (
    ("circle (tangent yaw)", "circle-tangent", {}),
    ("helix", "helix", {}),
    ("Lissajous z 2-6-10 m", "lissajous", {"z_levels": [2.0, 6.0, 10.0]}),
)
#: speedup of the autopilot's own controller flights; the bridge flies in real time
OWN_SPEEDUP = {"arducopter": 5.0, "px4": 1.0}
HOVER_THRUST = {"arducopter": 0.39, "px4": 0.5}
#: the flights of every (stack, trajectory)
ALL_FLIGHTS = ("own_pos_yaw", "own_feedforward", "bridge_rate", "bridge_event", "bridge_profile")
#: the stacks, in table order: label, kind (tools.autopilots), options of tools.autopilots.start,
#: the shipped inner-loop profile identified on it (gs_core/profiles), the flights flown on it
STACKS = (("arducopter", "arducopter", {}, "arducopter-sitl", ALL_FLIGHTS),
          ("px4", "px4", {}, "px4-sih", ALL_FLIGHTS),
          ("px4 SIH drag off", "px4", {"sih_kdv": 0.0}, "px4-sih-kdv0",
           ("own_pos_yaw", "own_feedforward", "bridge_profile")))
#: the flights of each (stack, trajectory), in table order: key, what flies
FLIGHTS = (("own_pos_yaw", "own position controller, position + yaw"),
           ("own_feedforward", "own position controller, + velocity/acceleration feed-forward"),
           ("bridge_rate", "gsq fly --feedforward (thesis design, --timing rate)"),
           ("bridge_event", "gsq fly --feedforward --timing event (thesis design)"),
           ("bridge_profile", "gsq fly --vehicle-profile STACK --feedforward --timing event"))
#: ../shared/autopilots/README.md, measured there (position + yaw / with feed-forward)
README_RMSE = {("arducopter", "circle-tangent"): ("1.54", "0.27"), ("arducopter", "helix"): ("1.56", "0.18"),
               ("arducopter", "lissajous"): ("4.80", "2.23"), ("px4", "circle-tangent"): ("2.24", "0.78-0.86"),
               ("px4", "helix"): ("2.34", "0.76"), ("px4", "lissajous"): ("5.14", "2.19")}


def _short(facts) -> str:
    if facts.ok:
        return "ok"
    out = []
    for p in facts.problems:
        if p.startswith("touchdown at"):
            out.append(f"touchdown {facts.touchdown_speed_mps:.1f} m/s")
        elif "still armed" in p:
            out.append("still armed")
        elif "land detector" in p:
            out.append("disarmed before the land detector said ON_GROUND" if facts.disarmed
                       else "land detector: not ON_GROUND")
        else:
            out.append(p)
    return "FAIL: " + ", ".join(out)


#: sample period of the autopilot's ATTITUDE_TARGET stream the verdict is computed on, s
TARGET_DT = 0.02


def attitude_target_tilt(tlog: str | Path, csv_path: str | Path, mission, dt: float = TARGET_DT):
    """The autopilot's own tilt command over the mission leg of a position-target flight: the
    vehicle's ATTITUDE_TARGET quaternions in ``tlog`` between the first and last ``mission``
    step of ``csv_path`` (vehicle time), interpolated onto a grid of ``dt``, as
    :func:`gs_core.spectrum.world_tilt`; ``None`` when the tlog has fewer than 10 of them."""
    from pymavlink import mavutil

    from gs_core.spectrum import world_tilt
    from mavwire.frames import model_euler_from_quat_ned_frd

    with open(csv_path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    steps = [float(r["step_time"]) for r in rows if r["phase"] == "mission"]
    if not steps:
        return None
    t0, t1 = min(steps), max(steps)
    conn = mavutil.mavlink_connection(str(tlog), dialect="common", robust_parsing=True)
    t, q = [], []
    try:
        while True:
            msg = conn.recv_match(type="ATTITUDE_TARGET")
            if msg is None:
                break
            ts = msg.time_boot_ms * 1e-3
            qq = np.array(msg.q, dtype=float)
            if t0 - dt <= ts <= t1 + dt and (not t or ts > t[-1]) and abs(np.linalg.norm(qq) - 1.0) < 1e-3:
                t.append(ts)
                q.append(qq)
    finally:
        conn.close()
    if len(t) < 10:
        return None
    theta, phi, psi = model_euler_from_quat_ned_frd(np.array(q))
    att = np.column_stack([theta, phi, np.unwrap(psi)])
    grid = np.arange(max(t0, t[0]), min(t1, t[-1]), dt)
    return world_tilt(np.column_stack([np.interp(grid, t, att[:, i]) for i in range(3)]))


def _verdict_of(tilt, mission, dt: float) -> dict:
    from gs_core.params import Params
    from gs_core.spectrum import oscillation, reference_tilt

    if tilt is None:
        return {"oscillation": None, "reason": "no ATTITUDE_TARGET in the tlog"}
    return oscillation(tilt, dt, reference=reference_tilt(mission, Params(), dt))


def _tag(start: dict) -> str:
    return "".join(f"-{k}{v:g}" for k, v in sorted(start.items()))


def own_controller(kind: str, scenario: str, over: dict, feedforward: bool, tmp: Path, start: dict | None = None) -> dict:
    from gs_core.reference import make_scenario
    from mavbridge.position_target import fly_and_check
    from tools import autopilots

    start = start or {}
    base = tmp / f"{kind}{_tag(start)}-{scenario}-own-{'ff' if feedforward else 'pos'}"
    mission = make_scenario(scenario, **over)
    t0 = time.monotonic()
    with autopilots.running(kind, speedup=OWN_SPEEDUP[kind], **start) as ap:
        rec, facts = fly_and_check(ap.connect, ap.profile, mission, feedforward=feedforward,
                                   log_base=str(base))
    try:
        verdict = _verdict_of(attitude_target_tilt(f"{base}.tlog", f"{base}.csv", mission), mission, TARGET_DT)
    except (OSError, ValueError) as e:
        verdict = {"oscillation": None, "reason": f"no spectrum: {e}"}
    return {"rmse_pos_m": facts.rmse_pos_m, "outcome": _short(facts), "ok": facts.ok, "loop_outcome": rec.outcome,
            "touchdown_mps": facts.touchdown_speed_mps, "samples": facts.mission_samples,
            "tilt_oscillation": verdict, "skipped_steps": rec.skipped, "wall_s": round(time.monotonic() - t0, 1)}


def bridge(kind: str, scenario: str, over: dict, tmp: Path, timing: str, *, vehicle_profile: str | None = None,
           start: dict | None = None) -> dict:
    from mavbridge.outcome_check import check_flight
    from tools import autopilots
    from tools.procs import gsq_command

    start = start or {}
    base = tmp / f"{kind}{_tag(start)}-{scenario}-bridge-{timing}{'-profile' if vehicle_profile else ''}"
    sets = [a for k, v in over.items() for a in ("--set", f"{k}={json.dumps(v)}")]
    # a profile design carries its own hover thrust (the profile's)
    design = (["--vehicle-profile", vehicle_profile] if vehicle_profile
              else ["--hover-thrust", str(HOVER_THRUST[kind])])
    t0 = time.monotonic()
    with autopilots.running(kind, speedup=1.0, **start) as ap:
        cmd = gsq_command("fly", "--profile", ap.profile, "--connect", ap.connect, "--timing", timing,
                          "--feedforward", "--scenario", scenario, *sets, *design,
                          "--log", str(base), "--json", f"{base}.json")
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
            rc, said = p.returncode, next((ln for ln in p.stdout.splitlines() if ln.startswith("outcome:")), "")
        except subprocess.TimeoutExpired:
            rc, said = None, "timed out"
    if not Path(f"{base}.tlog").exists():
        return {"rmse_pos_m": None, "outcome": f"no log (exit {rc})", "ok": False, "gsq_fly_said": said,
                "exit_code": rc, "wall_s": round(time.monotonic() - t0, 1)}
    facts = check_flight(f"{base}.tlog", f"{base}.csv" if Path(f"{base}.csv").exists() else None)
    m = json.loads(Path(f"{base}.json").read_text()) if Path(f"{base}.json").exists() else {}
    return {"rmse_pos_m": facts.rmse_pos_m, "outcome": _short(facts), "ok": facts.ok,
            "touchdown_mps": facts.touchdown_speed_mps, "max_pos_err_m": facts.max_pos_err_m,
            "tilt_oscillation": m.get("tilt_oscillation") or {"oscillation": None, "reason": "no metrics JSON"},
            "gsq_fly_said": said.replace("outcome: ", ""), "exit_code": rc, "steps": m.get("steps"),
            "wall_s": round(time.monotonic() - t0, 1)}


def flight(key: str, kind: str, scenario: str, over: dict, tmp: Path, start: dict, profile: str) -> dict:
    """The flight ``key`` of :data:`FLIGHTS` on a fresh stack (``profile``: the stack's shipped
    vehicle profile, flown by ``bridge_profile``)."""
    if key.startswith("own_"):
        return own_controller(kind, scenario, over, key == "own_feedforward", tmp, start)
    return bridge(kind, scenario, over, tmp, "rate" if key == "bridge_rate" else "event",
                  vehicle_profile=profile if key == "bridge_profile" else None, start=start)


def _f(v, spec=".2f") -> str:
    return "-" if v is None else format(v, spec)


def _osc(v: dict | None) -> str:
    """The verdict column: yes/no with the peak (axis, Hz, +-deg), or why there is none."""
    if not v or v.get("oscillation") is None:
        return "- (" + (v or {}).get("reason", "no verdict") + ")"
    peak = f"{v['axis']} {v['freq_hz']:.2f} Hz +-{v['amp_deg']:.1f} deg"
    return ("YES, " if v["oscillation"] else "no; peak ") + peak


def trajectories(args) -> tuple:
    """The TRAJECTORIES flown: the first with ``--quick``, those of ``--scenario`` if given."""
    trajs = TRAJECTORIES[:1] if getattr(args, "quick", False) else TRAJECTORIES
    only = getattr(args, "scenario", None)
    return tuple(t for t in trajs if t[1] in only) if only else trajs


def flights(args, flown: tuple) -> tuple:
    """The flights of :data:`FLIGHTS` flown on a stack that flies ``flown``: those of
    ``--flight`` if given (``gsq bench --flight bridge_profile``: the profile design alone, a
    quarter of the bench's time), else all of ``flown``."""
    only = getattr(args, "flight", None)
    return tuple(k for k in flown if not only or k in only)


def run(args) -> list[dict]:
    from tools import autopilots

    reason = autopilots.missing()
    if reason:
        print(f"(skipped: {reason})")
        return []
    trajs = trajectories(args)
    rows = []
    keep = os.environ.get("GSQ_BENCH_LOGS")
    with tempfile.TemporaryDirectory(prefix="gsq-bench-autopilots-") as d:
        tmp = Path(keep or d)
        tmp.mkdir(parents=True, exist_ok=True)
        for label, kind, start, profile, flown in STACKS:
            flown = flights(args, flown)
            if not flown:
                continue
            for name, scenario, over in trajs:
                row = {"stack": label, "trajectory": name, "scenario": scenario, "overrides": over,
                       "profile": profile, "start": start,
                       "readme": None if start else README_RMSE.get((kind, scenario))}
                for key, _ in FLIGHTS:
                    row[key] = flight(key, kind, scenario, over, tmp, start, profile) if key in flown else None
                rows.append(row)
                print(f"  {label} {name}: " + ", ".join(
                    f"{k} {_f(row[k]['rmse_pos_m'])} m ({row[k]['outcome']})" for k, _ in FLIGHTS if row[k]),
                    flush=True)
    print("\nRMSE of the mission leg vs LOCAL_POSITION_NED (outcome and touchdown checked from each flight's "
          "tlog; tilt command: gs_core.spectrum's verdict on sustained oscillation and its peak):")
    print("| stack | trajectory | flown by | RMSE (m) | outcome | touchdown (m/s) | sustained oscillation of the "
          "tilt command | README RMSE (pos+yaw / ff) | gsq fly said, exit |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        readme = " / ".join(r["readme"]) if r["readme"] else "-"
        for key, label in FLIGHTS:
            if key == "bridge_profile":
                label = label.replace("STACK", r["profile"])
            f = r[key]
            if f is None:
                continue
            said = f"{f.get('gsq_fly_said') or '-'}, exit {f.get('exit_code')}" if key.startswith("bridge") else "-"
            print(f"| {r['stack']} | {r['trajectory']} | {label} | {_f(f['rmse_pos_m'])} | {f['outcome']} | "
                  f"{_f(f.get('touchdown_mps'))} | {_osc(f.get('tilt_oscillation'))} | "
                  f"{readme if key.startswith('own') else '-'} | {said} |")
    return rows
