"""The mixer: (4.3) inverted, per-motor limits, saturation priority, force model."""
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from gs_core.mixer import QUAD_X_ORDER, ROTOR_POSITIONS, SPIN, Mixer
from gs_core.params import Params

P = Params()


def _u_43(F, p=P, ysign=1.0):
    """(4.3) written out as printed in the thesis."""
    F1, F2, F3, F4 = F
    return np.array([(F1 + F2 + F3 + F4) / p.m,
                     p.l * (-F1 - F2 + F3 + F4) / p.I1,
                     p.l * (-F1 + F2 + F3 - F4) / p.I2,
                     ysign * p.c_moment * (F1 - F2 + F3 - F4) / p.I3])


def test_forward_map_is_4_3():
    mx = Mixer(P)
    rng = np.random.default_rng(0)
    for _ in range(20):
        F = rng.uniform(0, 10, 4)
        assert np.allclose(mx.u_of(F), _u_43(F), rtol=1e-14, atol=1e-14)


def test_hover_gives_equal_forces_m_g_over_4():
    mx = Mixer(P)
    F = mx.forces([P.g, 0.0, 0.0, 0.0])
    assert np.allclose(F, P.m * P.g / 4, rtol=0, atol=1e-12)
    assert np.array_equal(mx.hover_forces, np.full(4, P.m * P.g / 4))
    assert not mx.mix([P.g, 0, 0, 0]).saturated


@given(st.lists(st.floats(-1e3, 1e3), min_size=4, max_size=4))
@settings(max_examples=200, deadline=None)
def test_round_trip_without_limits(u):
    mx = Mixer(P)
    u = np.array(u)
    assert np.allclose(mx.u_of(mx.forces_unlimited(u)), u, rtol=1e-12, atol=1e-9)
    assert np.allclose(mx.M @ mx.M_inv, np.eye(4), atol=1e-14)


def test_round_trip_inside_the_limits_is_exact_and_unsaturated():
    mx = Mixer(P, 0.5, 9.0)
    rng = np.random.default_rng(1)
    for _ in range(200):
        F = rng.uniform(0.6, 8.9, 4)
        res = mx.mix(mx.u_of(F))
        assert not res.saturated
        assert np.allclose(res.forces, F, atol=1e-12)
        assert res.rp_scale == res.yaw_scale == 1.0 and res.thrust_shift == 0.0


@given(st.lists(st.floats(-500, 500), min_size=4, max_size=4),
       st.floats(0.0, 3.0), st.floats(0.5, 20.0))
@settings(max_examples=300, deadline=None)
def test_forces_always_within_limits(u, f_min, span):
    mx = Mixer(P, f_min, f_min + span)
    F = mx.forces(u)
    assert F.shape == (4,)
    assert np.all(F >= f_min) and np.all(F <= f_min + span)
    res = mx.mix(u)
    assert np.allclose(res.u, mx.u_of(res.forces))
    assert 0.0 <= res.rp_scale <= 1.0 and 0.0 <= res.yaw_scale <= 1.0


def test_yaw_is_given_up_first():
    mx = Mixer(P)                       # f_max = m g / 2 = 9.8 N, hover 4.9 N
    u = np.array([P.g, 2.0, -1.0, 3.0])  # roll/pitch fit, yaw 3 rad/s^2 does not (0.39 max)
    res = mx.mix(u)
    assert res.saturated and 0.0 <= res.yaw_scale < 1.0
    assert res.rp_scale == 1.0 and res.thrust_shift == 0.0
    assert np.allclose(res.u[:3], u[:3], atol=1e-12)  # thrust, pitch and roll delivered exactly
    assert 0 < res.u[3] < u[3]
    # the yaw delivered is the most that fits: one motor sits on a limit
    assert np.isclose(res.forces.max(), mx.f_max) or np.isclose(res.forces.min(), mx.f_min)


def test_roll_pitch_kept_by_shifting_thrust():
    mx = Mixer(P, 0.0, 9.8)
    u = np.array([2.0, 0.0, 2.5, 0.0])   # low collective (1 N per motor), roll needs +-3.9 N
    res = mx.mix(u)
    assert res.rp_scale == 1.0 and res.thrust_shift > 0.0
    assert np.isclose(res.u[2], 2.5) and res.u[0] > 2.0
    assert np.isclose(res.forces.min(), 0.0)
    # near full thrust the collective goes down instead
    res = mx.mix([19.6, 2.5, 0.0, 0.0])
    assert res.thrust_shift < 0.0 and np.isclose(res.u[1], 2.5) and res.u[0] < 19.6


def test_roll_pitch_scaled_keeping_direction_when_wider_than_the_range():
    mx = Mixer(P, 0.0, 9.8)
    u = np.array([P.g, 6.0, 3.0, 1.0])
    res = mx.mix(u)
    assert 0.0 < res.rp_scale < 1.0
    assert np.isclose(res.u[1] / res.u[2], 2.0)     # pitch : roll ratio kept
    assert res.yaw_scale == 0.0                     # no headroom left for yaw
    assert np.isclose(res.forces.max() - res.forces.min(), 9.8)


def test_collective_clipped():
    mx = Mixer(P, 1.0, 9.8)
    assert np.allclose(mx.forces([100.0, 0, 0, 0]), 9.8)
    assert np.allclose(mx.forces([-5.0, 0, 0, 0]), 1.0)


def test_motor_geometry_and_spin():
    """Positions reproduce the moment signs of (4.3); CW rotors give +yaw (reaction torque)."""
    l = P.l
    for i, ((x, y), spin) in enumerate(zip(ROTOR_POSITIONS, SPIN)):
        F = np.zeros(4)
        F[i] = 1.0
        u = _u_43(F)
        assert np.isclose(u[2] * P.I2, y * l)      # roll moment M_x = y F
        assert np.isclose(u[1] * P.I1, -x * l)     # pitch moment M_y = -x F
        assert (u[3] > 0) == (spin == "CW")
    # front right is rotor 1, and PX4 / ArduPilot motor numbering maps positions correctly
    px4_positions = ((1, -1), (-1, 1), (1, 1), (-1, -1))  # motors 1..4: FR, RL, FL, RR
    assert tuple(ROTOR_POSITIONS[i] for i in QUAD_X_ORDER) == px4_positions
    # reverse_spin negates only the yaw row
    mr = Mixer(P, reverse_spin=True)
    F = np.array([1.0, 2.0, 3.0, 4.5])
    assert np.allclose(mr.u_of(F), _u_43(F, ysign=-1.0))


def test_authority_matches_saturation_onset():
    mx = Mixer(P)
    a = mx.authority()
    assert np.allclose(a, (3.136, 3.136, 0.392))
    for j, amax in zip((1, 2, 3), a):
        u = np.array([P.g, 0.0, 0.0, 0.0])
        u[j] = 0.999 * amax
        assert not mx.mix(u).saturated
        u[j] = 1.01 * amax
        assert mx.mix(u).saturated


@pytest.mark.parametrize("k", [0.0, 0.3, 1.0])
def test_throttle_force_model_round_trip(k):
    mx = Mixer(P, 0.0, 9.8, thrust_model=k)
    c = np.array([0.0, 0.25, 0.7, 1.0])
    F = mx.force_of_throttle(c)
    assert np.allclose(mx.throttle(F), c, atol=1e-12)
    assert np.isclose(F[3], 9.8) and F[0] == 0.0
    assert np.all(np.diff(mx.throttle(np.linspace(0, 9.8, 4))) > 0)


def test_throttle_default_is_linear_in_rotor_speed():
    mx = Mixer(P)  # k = 1: F = f_max c^2
    assert np.allclose(mx.throttle(mx.hover_forces), math.sqrt(0.5))
    assert np.allclose(mx.throttle([-1.0, 0.0, 100.0, 9.8]), [0.0, 0.0, 1.0, 1.0])  # clipped
    m2 = Mixer(P, 0.0, 9.8, f_full=19.6)
    assert np.allclose(m2.throttle([19.6 / 4] * 4), 0.5)


@pytest.mark.parametrize("bad", [[1, 2, 3], [[1, 2, 3, 4]], [1, 2, 3, float("nan")],
                                 [float("inf"), 0, 0, 0], "abcd", None])
def test_bad_inputs_raise_value_error(bad):
    mx = Mixer(P)
    for fn in (mx.forces, mx.mix, mx.u_of, mx.throttle, mx.force_of_throttle, mx.forces_unlimited):
        with pytest.raises(ValueError):
            fn(bad)


@pytest.mark.parametrize("kw", [dict(f_min=-1.0), dict(f_min=5.0, f_max=5.0), dict(f_max=float("nan")),
                                dict(thrust_model=1.5), dict(f_full=1.0), dict(f_min=True)])
def test_bad_construction_raises_value_error(kw):
    with pytest.raises(ValueError):
        Mixer(P, **kw)


def _lexicographic_lp(mx, u):
    """Reference solution with scipy's LP: max rp scale, then min |thrust shift|, then max yaw."""
    from scipy.optimize import linprog

    lo, hi = mx.f_min, mx.f_max
    Mi = mx.M_inv
    t = min(max(Mi[0, 0] * u[0], lo), hi)
    D = Mi[:, 1] * u[1] + Mi[:, 2] * u[2]
    Y = Mi[:, 3] * u[3]
    # x = (alpha, s, beta, a) with a >= |s|; rows: t + s + alpha D + beta Y in [lo, hi]
    A, b = [], []
    for i in range(4):
        A.append([D[i], 1.0, Y[i], 0.0]); b.append(hi - t)
        A.append([-D[i], -1.0, -Y[i], 0.0]); b.append(t - lo)
    A += [[0, 1, 0, -1], [0, -1, 0, -1]]
    b += [0, 0]
    bounds = [(0, 1), (None, None), (0, 1), (0, None)]
    def solve(c):
        r = linprog(c, A_ub=A, b_ub=b, bounds=bounds)
        assert r.status == 0, r.message
        return r.x

    alpha = solve([-1, 0, 0, 0])[0]
    # fix each optimum before the next objective, within the LP solver's own tolerance (a window
    # of 1e-9 made HiGHS report the next stage infeasible, e.g. at u = (0, 0, 10, 0.0125))
    bounds[0] = (alpha - 1e-7, alpha + 1e-7)
    a = solve([0, 0, 0, 1])[3]
    bounds[3] = (0, a + 1e-7)
    return alpha, a, solve([0, 0, -1, 0])[2]


@given(st.lists(st.floats(-30, 30), min_size=4, max_size=4), st.floats(0.0, 25.0))
@example(u=[0.0, 0.0, 10.0, 0.125], u1=0.0)  # once made the reference LP fail (CI)
@settings(max_examples=150, deadline=None)
def test_priority_is_lexicographically_optimal(u, u1):
    """rp_scale is the largest possible, then |thrust_shift| the smallest, then yaw the most."""
    pytest.importorskip("scipy")
    mx = Mixer(P, 0.3, 9.8)
    u = np.array([u1, u[1], u[2], u[3] / 10.0])
    res = mx.mix(u)
    alpha, a, beta = _lexicographic_lp(mx, u)
    assert res.rp_scale == pytest.approx(alpha, abs=1e-6)
    # the LP's windows of 1e-7 on the earlier optima move the later ones by up to ~1e-7 times
    # the force per unit of roll/pitch scale (here up to ~20 N)
    assert abs(res.thrust_shift) == pytest.approx(a, abs=1e-5)
    w = abs(mx.M_inv[0, 3] * u[3])  # yaw force per motor at full scale, N
    assert abs(res.yaw_scale - beta) * w < 1e-5


def test_forces_are_continuous_in_u():
    mx = Mixer(P)
    rng = np.random.default_rng(3)
    for _ in range(300):
        u = rng.uniform([0, -8, -8, -2], [20, 8, 8, 2])
        du = rng.normal(size=4) * 1e-7
        assert np.max(np.abs(mx.forces(u + du) - mx.forces(u))) < 1e-4


def test_yaw_that_fits_does_not_move_thrust():
    """Thrust shifts only if roll/pitch cannot fit at the commanded collective."""
    mx = Mixer(P)
    for u4 in (0.1, 0.3, 1.0, 5.0, -5.0):
        res = mx.mix([P.g, 1.5, 1.0, u4])
        assert res.thrust_shift == 0.0 and res.rp_scale == 1.0
        assert np.isclose(res.u[0], P.g)
