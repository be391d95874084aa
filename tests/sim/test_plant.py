"""Tests of sim.plant.Plant: the nonlinear model at its own RK4 rate, ZOH, limits, noise, wind."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gs_core.config import Limits
from gs_core.model import rk4_step
from gs_core.params import Params
from sim.plant import Plant, wrap_angle

G = Params().g
U_SS = np.array([G, 0.0, 0.0, 0.0])


def hover_state(z=2.0, psi=0.0):
    x = np.zeros(12)
    x[2] = z
    x[5] = psi
    return x


def test_hover_at_u_ss_stays_put():
    x0 = hover_state(z=2.0, psi=0.7)
    x0[0], x0[1] = 1.0, -3.0
    p = Plant(x0=x0)
    for _ in range(100):  # 1 s at 100 Hz
        p.advance(U_SS, 0.01)
    assert p.steps == 1000
    assert p.t == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(p.x, x0, atol=1e-12)


def test_free_fall_matches_minus_g_t2_over_2():
    # without vertical drag z(t) = z0 - g t^2 / 2 exactly (RK4 integrates a quadratic exactly)
    params = Params(k3=0.0)
    p = Plant(params, x0=hover_state(z=10.0))
    p.advance(np.zeros(4), 1.5)
    x = p.x
    assert x[2] == pytest.approx(10.0 - 0.5 * params.g * 1.5 ** 2, abs=1e-9)
    assert x[8] == pytest.approx(-params.g * 1.5, abs=1e-9)
    np.testing.assert_allclose(x[[0, 1, 3, 4, 5, 6, 7]], 0.0, atol=1e-12)


def test_free_fall_with_drag_matches_analytic():
    params = Params()
    d = params.drag[2]
    p = Plant(params, x0=hover_state(z=0.0))
    t = 2.0
    p.advance(np.zeros(4), t)
    # zdd = -g - d zd: zd = -(g/d)(1 - e^{-dt}), z = -(g/d) t + (g/d^2)(1 - e^{-dt})
    z = -(G / d) * t + (G / d ** 2) * (1.0 - math.exp(-d * t))
    assert p.x[2] == pytest.approx(z, abs=1e-8)
    assert p.x[2] != pytest.approx(-0.5 * G * t * t, abs=1e-4)  # the drag is really there


def test_advance_is_zoh_of_rk4_steps_at_the_plant_rate():
    u = np.array([10.5, 0.3, -0.2, 0.1])
    x0 = hover_state(z=1.0, psi=0.3)
    p = Plant(x0=x0, rate=500.0)
    p.advance(u, 0.01)
    x = x0.copy()
    for _ in range(5):
        x = rk4_step(x, u, p.params, 1.0 / 500.0)
    assert np.array_equal(p.x, x)
    assert p.steps == 5


@pytest.mark.parametrize("rate, period, ok", [
    (1000.0, 0.01, True), (1000.0, 0.02, True), (300.0, 0.01, True), (100.0, 0.01, True),
    (1000.0, 0.0105, False), (250.0, 0.01, False), (1000.0, 0.0005, False), (1000.0, 0.0, False),
    (1000.0, -0.01, False),
])
def test_control_period_must_be_a_whole_number_of_plant_steps(rate, period, ok):
    p = Plant(rate=rate)
    if ok:
        p.advance(U_SS, period)
        assert p.steps == round(period * rate)
    else:
        with pytest.raises(ValueError):
            p.advance(U_SS, period)
        assert p.steps == 0


def test_actuator_limits_clip_the_input():
    lim = Limits(u1_min=2.0, u1_max=15.0, u_ang_max=(1.0, 2.0, 0.5))
    p = Plant(limits=lim, x0=hover_state())
    p.advance([30.0, -5.0, 5.0, 0.2], 0.01)
    np.testing.assert_array_equal(p.u, [15.0, -1.0, 2.0, 0.2])
    p.advance([0.0, 0.0, 0.0, -3.0], 0.01)
    np.testing.assert_array_equal(p.u, [2.0, 0.0, 0.0, -0.5])
    free = Plant(x0=hover_state())
    free.advance([30.0, -5.0, 5.0, 0.2], 0.01)
    np.testing.assert_array_equal(free.u, [30.0, -5.0, 5.0, 0.2])  # default: no limits


def test_wind_accelerates_the_hovering_vehicle():
    w = np.array([0.4, -0.2, -0.3])
    p = Plant(wind=w, x0=hover_state(z=5.0), params=Params(k1=0.0, k2=0.0, k3=0.0))
    p.advance(U_SS, 1.0)
    np.testing.assert_allclose(p.x[:3] - [0.0, 0.0, 5.0], 0.5 * w, atol=1e-9)
    # holding u_ss is no longer an equilibrium; compensating the wind is
    q = Plant(wind=[0.0, 0.0, -0.3], x0=hover_state(z=5.0))
    q.advance([G + 0.3, 0.0, 0.0, 0.0], 2.0)
    np.testing.assert_allclose(q.x, hover_state(z=5.0), atol=1e-12)


def test_noise_is_seeded_and_reproducible():
    def draws(seed):
        p = Plant(x0=hover_state(), output_noise=(0.02, 0.02, 0.02, 0.01), state_noise=0.05,
                  seed=seed)
        return np.array([p.measure_output() for _ in range(50)]), \
            np.array([p.measure_state() for _ in range(50)])

    a_out, a_state = draws(1)
    b_out, b_state = draws(1)
    c_out, _ = draws(2)
    assert np.array_equal(a_out, b_out) and np.array_equal(a_state, b_state)
    assert not np.array_equal(a_out, c_out)
    # reset re-seeds: the same sequence again
    p = Plant(x0=hover_state(), output_noise=0.02, seed=7)
    first = [p.measure_output() for _ in range(5)]
    p.reset(hover_state())
    np.testing.assert_array_equal(first, [p.measure_output() for _ in range(5)])


def test_noise_statistics_and_noiseless_default():
    p = Plant(x0=hover_state(z=2.0), output_noise=(0.1, 0.2, 0.3, 0.05), seed=3)
    y = np.array([p.measure_output() for _ in range(4000)])
    np.testing.assert_allclose(y.mean(axis=0), [0.0, 0.0, 2.0, 0.0], atol=0.02)
    np.testing.assert_allclose(y.std(axis=0), [0.1, 0.2, 0.3, 0.05], rtol=0.08)
    q = Plant(x0=hover_state(z=2.0))
    np.testing.assert_array_equal(q.measure_output(), [0.0, 0.0, 2.0, 0.0])
    np.testing.assert_array_equal(q.measure_state(), hover_state(z=2.0))


def test_measured_yaw_is_wrapped_true_yaw_is_not():
    x0 = hover_state(psi=5 * math.pi / 2)  # 2.5 pi
    p = Plant(x0=x0)
    assert p.x[5] == pytest.approx(2.5 * math.pi)
    assert p.measure_output()[3] == pytest.approx(math.pi / 2)
    assert p.measure_state()[5] == pytest.approx(math.pi / 2)
    assert p.measure("output")[3] == pytest.approx(math.pi / 2)
    raw = Plant(x0=x0, wrap_yaw=False)
    assert raw.measure_output()[3] == pytest.approx(2.5 * math.pi)
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)


def test_blow_up_gives_nan_state_not_an_exception():
    x0 = hover_state()
    x0[3], x0[6] = 1.0, 1.79e308  # pitched, at the edge of the float range
    p = Plant(x0=x0)
    p.advance([1e308, 0.0, 0.0, 0.0], 1.0)  # overflows within the 1000 steps
    assert not p.finite
    assert np.all(np.isnan(p.x))
    p.advance(U_SS, 0.01)  # stays NaN, no exception
    assert not p.finite
    assert p.steps == 1010


@pytest.mark.parametrize("kw", [
    {"rate": 0.0}, {"rate": -5.0}, {"rate": float("nan")}, {"x0": np.zeros(11)},
    {"x0": [0.0] * 11 + [float("inf")]}, {"wind": (1.0, 2.0)}, {"output_noise": -0.1},
    {"state_noise": (0.1, 0.2)}, {"limits": "none"},
])
def test_bad_construction_is_a_value_error(kw):
    with pytest.raises(ValueError):
        Plant(**kw)


def test_bad_input_is_a_value_error_and_leaves_the_state():
    p = Plant(x0=hover_state())
    for u in ([1.0, 2.0, 3.0], [float("nan"), 0.0, 0.0, 0.0], "abcd"):
        with pytest.raises(ValueError):
            p.advance(u, 0.01)
    assert p.steps == 0
    with pytest.raises(ValueError):
        p.measure("nope")
