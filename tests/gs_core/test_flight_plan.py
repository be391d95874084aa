"""gs_core.flight_plan: the legs around a mission (descent, run-in and run-out) and the plan that
joins them."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gs_core.flight_plan import DescentTrajectory, RunTrajectory, flight_plan, run_duration
from gs_core.reference import make_scenario


def test_the_descent_ramps_smoothly_to_its_rate_and_its_derivatives_are_consistent():
    d = DescentTrajectory([1.0, 2.0, 0.5], 0.3, rate=0.3, ramp=1.0, duration=4.0)
    s0, s1, s4 = d.flat(0.0), d.flat(1.0), d.flat(4.0)
    assert np.allclose(s0.v, 0) and np.allclose(s0.a, 0) and np.allclose(s0.p, [1.0, 2.0, 0.5])
    assert s1.v[2] == pytest.approx(-0.3) and abs(s1.a[2]) < 1e-12 and abs(s1.jerk[2]) < 1e-12
    assert abs(s1.snap[2]) < 1e-9 and s1.p[2] == pytest.approx(0.5 - 0.15)
    assert s4.p[2] == pytest.approx(0.5 - 0.15 - 0.9) and s4.psi == 0.3
    h = 1e-5  # each derivative is the numerical derivative of the one before
    for t in (0.2, 0.5, 0.9, 2.0):
        a, b = d.flat(t - h), d.flat(t + h)
        for lo, hi, mid in (("p", "p", "v"), ("v", "v", "a"), ("a", "a", "jerk"), ("jerk", "jerk", "snap")):
            num = (getattr(b, hi)[2] - getattr(a, lo)[2]) / (2 * h)
            assert num == pytest.approx(getattr(d.flat(t), mid)[2], abs=1e-4), (t, mid)
    with pytest.raises(ValueError, match="ramp"):
        DescentTrajectory([0, 0, 1], 0.0, rate=0.3, ramp=5.0, duration=4.0)
    with pytest.raises(ValueError, match="rate must be > 0"):
        DescentTrajectory([0, 0, 1], 0.0, rate=0.0, ramp=1.0, duration=4.0)


# ------------------------------------------------------------------ run-in and run-out legs
def _state(s):
    return np.concatenate([s.p, s.v, s.a, s.jerk, [s.psi, s.psi_dot, s.psi_ddot]])


def test_the_run_in_leg_starts_at_rest_and_ends_in_the_missions_first_state():
    first = make_scenario("lissajous", z_levels=(2.0, 6.0, 10.0)).flat(0.0)  # 5 m/s at t = 0
    r = RunTrajectory(first, 5.0, "in", name="runin")
    s0, s1 = r.flat(0.0), r.flat(5.0)
    assert np.allclose(_state(s1)[:-4], _state(first)[:-4], atol=1e-9)       # p, v, a, jerk
    assert [s1.psi, s1.psi_dot, s1.psi_ddot] == pytest.approx([first.psi, first.psi_dot, first.psi_ddot], abs=1e-9)
    assert np.allclose(np.concatenate([s0.v, s0.a, s0.jerk, [s0.psi_dot, s0.psi_ddot]]), 0.0, atol=1e-12)
    assert np.allclose(s0.p, r.rest_p) and s0.psi == pytest.approx(r.rest_psi)
    # the least-acceleration rest point of a state at (nearly) constant velocity: about v T / 2 behind
    assert np.allclose(r.rest_p[:2], first.p[:2] - first.v[:2] * 2.5, atol=0.3)
    # mean acceleration 5 m/s / 5 s = 1 m/s^2; the polynomial's peak is about 1.7 times that
    assert max(np.linalg.norm(r.flat(t).a) for t in np.linspace(0, 5, 101)) < 1.8
    h = 1e-5  # each derivative is the numerical derivative of the one before
    for t in (0.3, 2.0, 4.7):
        a, b, m = r.flat(t - h), r.flat(t + h), r.flat(t)
        for lo, mid in (("p", "v"), ("v", "a"), ("a", "jerk"), ("jerk", "snap")):
            num = (getattr(b, lo) - getattr(a, lo)) / (2 * h)
            assert np.allclose(num, getattr(m, mid), atol=1e-4), (t, mid)
        assert (b.psi - a.psi) / (2 * h) == pytest.approx(m.psi_dot, abs=1e-6)


def test_the_run_out_leg_leaves_the_missions_last_state_and_ends_at_rest_above_a_floor():
    m = make_scenario("helix", z0=1.0, z1=0.2, duration=20.0)  # ends descending, 0.2 m up
    last = m.flat(m.duration)
    r = RunTrajectory(last, 3.0, "out", floor_z=0.2, name="settle")
    assert np.allclose(_state(r.flat(0.0))[:-4], _state(last)[:-4], atol=1e-9)
    end = r.flat(3.0)
    assert np.allclose(np.concatenate([end.v, end.a, end.jerk]), 0.0, atol=1e-9)
    assert end.p[2] == pytest.approx(0.2)   # the unconstrained rest point lies below: raised to the floor
    free = RunTrajectory(last, 3.0, "out")
    assert free.rest_p[2] < 0.2 and np.allclose(free.rest_p[:2], end.p[:2])
    with pytest.raises(ValueError, match="end must be"):
        RunTrajectory(last, 3.0, "sideways")


def test_the_flight_plan_runs_into_and_out_of_a_moving_mission_without_a_jump():
    mission = make_scenario("lissajous", z_levels=(2.0, 6.0, 10.0))
    plan = flight_plan(mission, np.zeros(3), 0.0)
    names = [n for n, _ in plan.legs]
    assert names == ["spool", "takeoff", "approach", "hold", "runin", "mission", "settle", "land",
                     "touchdown"][names[0] != "spool":]
    assert plan.legs[names.index("runin")][1].duration == pytest.approx(5.0)  # 5 m/s at 1 m/s^2
    for t0 in plan.starts[1:]:  # every leg boundary: position, velocity and acceleration continuous
        a, b = plan.flat(t0 - 1e-9), plan.flat(t0 + 1e-9)
        assert np.allclose(np.concatenate([a.p, a.v, a.a]), np.concatenate([b.p, b.v, b.a]), atol=1e-6), t0
        assert a.psi == pytest.approx(b.psi, abs=1e-6) and a.psi_dot == pytest.approx(b.psi_dot, abs=1e-6)
    # the mission itself is unchanged: the plan's mission leg is the scenario
    t_m = plan.leg_start("mission")
    assert np.allclose(plan.flat(t_m + 3.0).p, mission.flat(3.0).p)
    # run_accel 0: the old plan, whose velocity jumps from rest to 5 m/s at the mission's start
    old = flight_plan(mission, np.zeros(3), 0.0, run_accel=0.0)
    assert "runin" not in [n for n, _ in old.legs]
    t0 = old.leg_start("mission")
    assert np.linalg.norm(old.flat(t0 + 1e-9).v - old.flat(t0 - 1e-9).v) == pytest.approx(5.0)
    # a mission at rest at both ends gets no run legs; a bad acceleration is refused
    assert "runin" not in [n for n, _ in flight_plan(make_scenario("hover"), np.zeros(3), 0.0).legs]
    assert run_duration(mission.flat(0.0), 0.0) == 0.0 and run_duration(mission.flat(0.0), 2.0) == pytest.approx(2.5)
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="run_accel"):
            flight_plan(mission, np.zeros(3), 0.0, run_accel=bad)
