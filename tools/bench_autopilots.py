"""The real autopilots side by side (``gsq bench --only autopilots``): the thesis' tangent-yaw
circle, helix and Lissajous (raised to z = 2, 6, 10 m, with its z steps) on ArduCopter SITL and
PX4 SIH, flown

- by the autopilot's own position controller (:mod:`mavbridge.position_target`): position and
  yaw targets only, and with velocity, acceleration and yaw-rate feed-forward;
- by the bridge, ``gsq fly --profile ardupilot|px4 --feedforward`` (the core on the
  autopilot's attitude path) as it is today, with its default ``--timing rate`` and with
  ``--timing event``.

Every flight gets a fresh stack (:mod:`tools.autopilots`) and is checked from its own tlog and
CSV (:mod:`mavbridge.outcome_check`): RMSE of the mission leg against the LOCAL_POSITION_NED
telemetry the flight used (the same metric for every column), disarmed per HEARTBEAT, touchdown
speed, landed per the vehicle's land detector. ArduCopter's own controller flies at
``--speedup 5`` (its tracking was unchanged within 0.3 % from 1 to 5, README); the bridge and
everything on PX4 fly in real time. ``--quick``: the circle only. Takes about 30 minutes.
The flights' tlogs and CSVs are kept in ``$GSQ_BENCH_LOGS`` if that is set (``gsq autopilot
check`` reads them), else removed.
"""
from __future__ import annotations

import json
import os
import subprocess
import tempfile
import time
from pathlib import Path

#: (name, scenario, overrides for make_scenario, the same as gsq fly --set values)
TRAJECTORIES = (
    ("circle (tangent yaw)", "circle-tangent", {}),
    ("helix", "helix", {}),
    ("Lissajous z 2-6-10 m", "lissajous", {"z_levels": [2.0, 6.0, 10.0]}),
)
#: speedup of the autopilot's own controller flights; the bridge flies in real time
OWN_SPEEDUP = {"arducopter": 5.0, "px4": 1.0}
HOVER_THRUST = {"arducopter": 0.39, "px4": 0.5}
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


def own_controller(kind: str, scenario: str, over: dict, feedforward: bool, tmp: Path) -> dict:
    from gs_core.reference import make_scenario
    from mavbridge.position_target import fly_and_check
    from tools import autopilots

    base = tmp / f"{kind}-{scenario}-own-{'ff' if feedforward else 'pos'}"
    t0 = time.monotonic()
    with autopilots.running(kind, speedup=OWN_SPEEDUP[kind]) as ap:
        rec, facts = fly_and_check(ap.connect, ap.profile, make_scenario(scenario, **over),
                                   feedforward=feedforward, log_base=str(base))
    return {"rmse_pos_m": facts.rmse_pos_m, "outcome": _short(facts), "ok": facts.ok, "loop_outcome": rec.outcome,
            "touchdown_mps": facts.touchdown_speed_mps, "samples": facts.mission_samples,
            "skipped_steps": rec.skipped, "wall_s": round(time.monotonic() - t0, 1)}


def bridge(kind: str, scenario: str, over: dict, tmp: Path, timing: str) -> dict:
    from mavbridge.outcome_check import check_flight
    from tools import autopilots
    from tools.procs import gsq_command

    base = tmp / f"{kind}-{scenario}-bridge-{timing}"
    sets = [a for k, v in over.items() for a in ("--set", f"{k}={json.dumps(v)}")]
    t0 = time.monotonic()
    with autopilots.running(kind, speedup=1.0) as ap:
        cmd = gsq_command("fly", "--profile", ap.profile, "--connect", ap.connect, "--timing", timing,
                          "--feedforward", "--scenario", scenario, *sets, "--hover-thrust", str(HOVER_THRUST[kind]),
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
            "gsq_fly_said": said.replace("outcome: ", ""), "exit_code": rc, "steps": m.get("steps"),
            "wall_s": round(time.monotonic() - t0, 1)}


def _f(v, spec=".2f") -> str:
    return "-" if v is None else format(v, spec)


def run(args) -> list[dict]:
    from tools import autopilots

    reason = autopilots.missing()
    if reason:
        print(f"(skipped: {reason})")
        return []
    trajs = TRAJECTORIES[:1] if getattr(args, "quick", False) else TRAJECTORIES
    rows = []
    keep = os.environ.get("GSQ_BENCH_LOGS")
    with tempfile.TemporaryDirectory(prefix="gsq-bench-autopilots-") as d:
        tmp = Path(keep or d)
        tmp.mkdir(parents=True, exist_ok=True)
        for kind in ("arducopter", "px4"):
            for name, scenario, over in trajs:
                row = {"stack": kind, "trajectory": name, "scenario": scenario, "overrides": over,
                       "own_pos_yaw": own_controller(kind, scenario, over, False, tmp),
                       "own_feedforward": own_controller(kind, scenario, over, True, tmp),
                       "bridge_rate": bridge(kind, scenario, over, tmp, "rate"),
                       "bridge_event": bridge(kind, scenario, over, tmp, "event"),
                       "readme": README_RMSE.get((kind, scenario))}
                rows.append(row)
                print(f"  {kind} {name}: " + ", ".join(
                    f"{k} {_f(row[k]['rmse_pos_m'])} m ({row[k]['outcome']})"
                    for k in ("own_pos_yaw", "own_feedforward", "bridge_rate", "bridge_event")), flush=True)
    print("\nRMSE of the mission leg vs LOCAL_POSITION_NED, m (outcome checked from each flight's tlog):")
    print("| stack | trajectory | own position controller, position + yaw | own, + velocity/acceleration "
          "feed-forward | README (pos+yaw / ff) | gsq fly --feedforward (--timing rate) | "
          "gsq fly --feedforward --timing event | gsq fly said (rate; event) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        o, f, b, e = r["own_pos_yaw"], r["own_feedforward"], r["bridge_rate"], r["bridge_event"]
        readme = " / ".join(r["readme"]) if r["readme"] else "-"
        print(f"| {r['stack']} | {r['trajectory']} | {_f(o['rmse_pos_m'])} ({o['outcome']}) | "
              f"{_f(f['rmse_pos_m'])} ({f['outcome']}) | {readme} | {_f(b['rmse_pos_m'])} ({b['outcome']}) | "
              f"{_f(e['rmse_pos_m'])} ({e['outcome']}) | {b.get('gsq_fly_said') or '-'}, exit "
              f"{b.get('exit_code')}; {e.get('gsq_fly_said') or '-'}, exit {e.get('exit_code')} |")
    return rows
