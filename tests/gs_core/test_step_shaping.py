"""gs_core.step_shaping: a mission's height steps flown as centred smooth transitions."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gs_core.flight_plan import FlightPlan, flight_plan
from gs_core.params import Params
from gs_core.reference import make_scenario
from gs_core.step_shaping import S2_PEAK, STEP_ACCEL, ShapedSteps, shaped, transition_duration

LISS = dict(z_levels=(2.0, 6.0, 10.0))


def _fd(fn, t, h=1e-4):
    return (fn(t + h) - fn(t - h)) / (2 * h)


def test_the_peak_of_the_transitions_second_derivative():
    tau = np.linspace(0.0, 1.0, 200001)
    s2 = 420 * tau ** 2 * (1 - tau) ** 2 * (1 - 2 * tau)
    assert np.abs(s2).max() == pytest.approx(S2_PEAK, rel=1e-9)


def test_a_step_becomes_a_centred_transition_with_the_peak_acceleration_asked_for():
    mission = make_scenario("lissajous", **LISS)
    sh = shaped(mission, 4.9)
    assert isinstance(sh, ShapedSteps) and mission.z_steps() == ((10.0, 2.0, 6.0), (20.0, 6.0, 10.0))
    T = transition_duration(4.0, 4.9)
    assert [tr[:2] for tr in sh.transitions] == [pytest.approx((10.0 - T / 2, T)),
                                                 pytest.approx((20.0 - T / 2, T))]
    # centred: half way up at the step time; the mission's own height outside the transitions
    assert sh.flat(10.0).p[2] == pytest.approx(4.0)
    for t in (3.0, 10.0 - T / 2 - 0.01, 10.0 + T / 2 + 0.01, 29.0):
        assert np.array_equal(sh.flat(t).p, mission.flat(t).p)
    ts = np.linspace(10.0 - T / 2, 10.0 + T / 2, 4001)
    az = np.array([sh.flat(t).a[2] for t in ts])
    assert np.abs(az).max() == pytest.approx(4.9, rel=1e-3)
    # x, y and yaw are the mission's, inside the transition too
    s, m = sh.flat(9.5), mission.flat(9.5)
    assert np.array_equal(s.p[:2], m.p[:2]) and s.psi == m.psi and np.array_equal(s.v[:2], m.v[:2])


def test_the_transition_is_smooth_and_its_derivatives_are_consistent():
    sh = shaped(make_scenario("lissajous", **LISS))
    t0, T = sh.transitions[0][:2]
    for t in (t0 + 0.1 * T, t0 + 0.37 * T, t0 + 0.8 * T):   # analytic = numerical derivatives
        s = sh.flat(t)
        assert s.v[2] == pytest.approx(_fd(lambda u: sh.flat(u).p[2], t), abs=1e-6)
        assert s.a[2] == pytest.approx(_fd(lambda u: sh.flat(u).v[2], t), abs=1e-5)
        assert s.jerk[2] == pytest.approx(_fd(lambda u: sh.flat(u).a[2], t), abs=1e-4)
        assert s.snap[2] == pytest.approx(_fd(lambda u: sh.flat(u).jerk[2], t), abs=1e-3)
    for edge in (t0, t0 + T):  # z, velocity, acceleration and jerk continuous at both ends
        a, b = sh.flat(edge - 1e-9), sh.flat(edge + 1e-9)
        assert np.allclose([a.p[2], a.v[2], a.a[2], a.jerk[2]], [b.p[2], b.v[2], b.a[2], b.jerk[2]],
                           atol=1e-6)
    # the feedforward's thrust follows the climb: hover + the peak acceleration, about
    u1 = [sh.full(t, Params())[12] for t in np.linspace(t0, t0 + T, 401)]
    assert max(u1) == pytest.approx(Params().g + STEP_ACCEL, rel=0.1)


def test_transitions_that_would_overlap_or_leave_the_mission_are_shortened_to_fit():
    m = make_scenario("lissajous", z_levels=(0.0, 8.0, 0.0), z_times=(1.0, 3.0), duration=30.0)
    sh = shaped(m, 1.0)   # 8 m at 1 m/s^2 would take 7.8 s
    (s0, T0, *_), (s1, T1, *_) = sh.transitions
    assert T0 == pytest.approx(2.0) and s0 == pytest.approx(0.0)     # 1 s from the start
    assert T1 == pytest.approx(2.0) and s1 == pytest.approx(2.0)     # 2 s to its neighbour
    assert s0 + T0 <= s1 + 1e-12


def test_no_steps_or_no_shaping_leaves_the_mission_alone_and_bad_values_are_refused():
    m = make_scenario("lissajous", **LISS)
    assert shaped(m, 0.0) is m
    circle = make_scenario("circle")
    assert circle.z_steps() == () and shaped(circle) is circle
    assert make_scenario("lissajous", z_levels=(2.0, 2.0, 2.0)).z_steps() == ()
    for bad in (-1.0, math.nan, math.inf, True, "2"):
        with pytest.raises(ValueError, match="step_accel"):
            shaped(m, bad)


def test_the_flight_plan_flies_the_transitions_and_scores_against_the_steps():
    mission = make_scenario("lissajous", **LISS)
    plan = flight_plan(mission, np.zeros(3), 0.0)
    t_m = plan.leg_start("mission")
    assert plan.output(t_m + 9.5)[2] == pytest.approx(shaped(mission).flat(9.5).p[2])
    assert plan.output(t_m + 9.5)[2] > 2.1                  # flown: climbing before the step
    assert plan.scored_output(t_m + 9.5)[2] == 2.0          # scored: the step
    assert plan.scored_output(t_m + 10.5)[2] == 6.0
    assert np.array_equal(plan.scored_output(2.0), plan.output(2.0))   # other legs: the same
    old = flight_plan(mission, np.zeros(3), 0.0, step_accel=0.0)
    assert old.scored == {} and old.output(t_m + 9.5)[2] == 2.0
    with pytest.raises(ValueError, match="step_accel"):
        flight_plan(mission, np.zeros(3), 0.0, step_accel=-1.0)
    # the scored yaw follows the flown one across a whole-turn shift of the mission
    far = flight_plan(mission, np.zeros(3), 4 * math.pi)
    assert far.scored_output(t_m + 3.0)[3] == pytest.approx(far.output(t_m + 3.0)[3])


def test_a_scored_reference_needs_its_leg():
    m = make_scenario("hover")
    with pytest.raises(ValueError, match="scored reference"):
        FlightPlan([("mission", m)], scored={"landing": m})
    with pytest.raises(ValueError, match="scored reference"):
        FlightPlan([("mission", m)], scored={"mission": make_scenario("hover", duration=m.duration + 1)})
