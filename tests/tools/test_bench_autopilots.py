"""tools.bench_autopilots without the stacks: the autopilot's own tilt command read from a tlog
(ATTITUDE_TARGET over the mission leg of the position-target CSV) and its verdict."""
from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from gs_core.reference import make_scenario
from tools.bench_autopilots import (TARGET_DT, _osc, _verdict_of, attitude_target_tilt, flights,
                                    trajectories)
from tools.synthlog import write_synthetic_tlog


def _csv(path, t0, t1):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "phase", "step_time"])
        for t in np.arange(0.0, 30.0, 0.02):
            w.writerow([t, "mission" if t0 <= t <= t1 else "hold", t])


def test_own_tilt_command_of_a_circling_vehicle_is_its_bank_and_no_oscillation(tmp_path):
    tlog, log_csv = tmp_path / "own.tlog", tmp_path / "own.csv"
    # the thesis' circle: 5 m, 20 s, nose along the path; ATTITUDE_TARGET = its attitude
    write_synthetic_tlog(tlog, duration=30.0, rate=50.0, radius=5.0, period=20.0, targets=True)
    _csv(log_csv, 5.0, 25.0)
    tilt = attitude_target_tilt(tlog, log_csv, make_scenario("circle-tangent"))
    assert tilt.shape[0] == pytest.approx(20.0 / TARGET_DT, abs=3)
    bank = np.degrees(np.hypot(tilt[:, 0], tilt[:, 1]))
    assert bank == pytest.approx(math.degrees(math.atan(5.0 * (2 * math.pi / 20) ** 2 / 9.81)), abs=0.2)
    v = _verdict_of(tilt, make_scenario("circle-tangent"), TARGET_DT)
    assert v["oscillation"] is False, v
    assert _osc(v).startswith("no; peak ")


def test_no_attitude_target_no_verdict(tmp_path):
    tlog, log_csv = tmp_path / "own.tlog", tmp_path / "own.csv"
    write_synthetic_tlog(tlog, duration=30.0, rate=50.0, targets=False)
    _csv(log_csv, 5.0, 25.0)
    assert attitude_target_tilt(tlog, log_csv, make_scenario("circle-tangent")) is None
    v = _verdict_of(None, make_scenario("circle-tangent"), TARGET_DT)
    assert v["oscillation"] is None and _osc(v).startswith("- (no ATTITUDE_TARGET")
    assert _osc({"oscillation": True, "axis": "x", "freq_hz": 0.34, "amp_deg": 21.0}) == "YES, x 0.34 Hz +-21.0 deg"


def test_every_stack_names_a_shipped_profile_and_known_flights():
    from gs_core.vehicle_profile import resolve_profile
    from tools.bench_autopilots import ALL_FLIGHTS, FLIGHTS, STACKS
    from tools.autopilots import KINDS

    from tools.cmd_bench import FLIGHT_KEYS

    assert ALL_FLIGHTS == tuple(k for k, _ in FLIGHTS) == FLIGHT_KEYS  # gsq bench --flight's choices
    labels = [s[0] for s in STACKS]
    assert len(set(labels)) == len(labels)
    for label, kind, start, profile, flown in STACKS:
        assert kind in KINDS and set(flown) <= set(ALL_FLIGHTS) and "bridge_profile" in flown
        assert resolve_profile(profile).name == profile
        assert set(start) <= {"sih_kdv"}
    assert ("px4 SIH drag off", "px4", {"sih_kdv": 0.0}) == STACKS[2][:3]


def test_the_bench_flies_the_trajectories_asked_for():
    from tools.cli import build_parser

    args = build_parser().parse_args(["bench", "--only", "autopilots", "--scenario", "lissajous"])
    assert [t[1] for t in trajectories(args)] == ["lissajous"]
    args = build_parser().parse_args(["bench", "--only", "autopilots"])
    assert [t[1] for t in trajectories(args)] == ["circle-tangent", "helix", "lissajous"]
    args = build_parser().parse_args(["bench", "--quick", "--scenario", "helix", "--scenario", "circle-tangent"])
    assert [t[1] for t in trajectories(args)] == ["circle-tangent"]
    with pytest.raises(SystemExit):
        build_parser().parse_args(["bench", "--scenario", "hover"])


def test_the_bench_flies_the_flights_asked_for():
    from tools.bench_autopilots import ALL_FLIGHTS, STACKS
    from tools.cli import build_parser

    args = build_parser().parse_args(["bench", "--only", "autopilots", "--flight", "bridge_profile",
                                      "--flight", "own_feedforward"])
    assert flights(args, ALL_FLIGHTS) == ("own_feedforward", "bridge_profile")  # table order
    assert flights(args, STACKS[2][4]) == ("own_feedforward", "bridge_profile")
    args = build_parser().parse_args(["bench", "--only", "autopilots", "--flight", "bridge_rate"])
    assert flights(args, STACKS[2][4]) == ()  # the drag-off stack flies no thesis design
    assert flights(build_parser().parse_args(["bench"]), ALL_FLIGHTS) == ALL_FLIGHTS
    with pytest.raises(SystemExit):
        build_parser().parse_args(["bench", "--flight", "bridge"])
