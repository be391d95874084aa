"""gs_core.identify: the fit recovers known parameters from synthetic responses."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gs_core.identify import (IdentifyData, fit_axis, fit_drag, fit_hover, identify,
                              simulate_axis, step_time)
from gs_core.params import Params
from gs_core.vehicle_profile import VehicleProfile

G = 9.8


def doublets(t, amp=math.radians(10.0), period=4.0, start=1.0):
    sp = np.where((t % period) < period / 2, amp, -amp)
    return np.where(t < start, 0.0, sp)


def test_simulate_axis_matches_the_closed_form_step():
    wn, zeta, delay = 8.0, 0.7, 0.1
    t = np.arange(0.0, 3.0, 0.01)
    y = simulate_axis(t, np.array([-1.0, 0.0]), np.array([0.0, 1.0]), wn, zeta, delay)
    tau = np.clip(t - delay, 0.0, None)
    wd = wn * math.sqrt(1 - zeta ** 2)
    exact = 1 - np.exp(-zeta * wn * tau) * (np.cos(wd * tau) + zeta / math.sqrt(1 - zeta ** 2)
                                            * np.sin(wd * tau))
    assert np.max(np.abs(y - exact)) < 0.01      # the 2 ms grid's ZOH of the delayed step


@pytest.mark.parametrize("wn,zeta,delay", [(6.3, 0.92, 0.045), (25.0, 0.8, 0.0),
                                           (10.0, 0.45, 0.2)])
def test_fit_axis_recovers_known_parameters(wn, zeta, delay):
    rng = np.random.default_rng(3)
    sp_t = np.arange(0.0, 12.0, 0.02)           # 50 Hz setpoints
    sp = doublets(sp_t)
    t = np.arange(0.007, 12.0, 0.02)            # 50 Hz attitude, another phase
    y = simulate_axis(t, sp_t, sp, wn, zeta, delay, a0=0.0)
    y = y + rng.normal(0.0, math.radians(0.1), t.shape)
    f = fit_axis(t, y, sp_t, sp)
    # stated tolerances: 3 % on wn and zeta, 5 ms on the delay
    assert f.wn == pytest.approx(wn, rel=0.03)
    assert f.zeta == pytest.approx(zeta, rel=0.03)
    assert f.delay == pytest.approx(delay, abs=0.005)
    assert f.r2 > 0.99
    assert f.lag63 == pytest.approx(step_time(wn, zeta, delay), abs=0.01)


def test_fit_axis_refuses_a_setpoint_that_does_not_move():
    t = np.arange(0.0, 5.0, 0.02)
    with pytest.raises(ValueError, match="hardly moves"):
        fit_axis(t, np.zeros_like(t), t, np.full_like(t, 0.01))
    with pytest.raises(ValueError, match="strictly increasing"):
        fit_axis(t[::-1], np.zeros_like(t), t, doublets(t))
    with pytest.raises(ValueError, match="too few"):
        fit_axis(t[:10], np.zeros(10), t, doublets(t))


def test_step_time_of_a_first_order_like_response():
    # zeta 1, wn = 2 / tau approximates a first-order lag: 63 % near tau (+ delay)
    assert step_time(2 / 0.15, 1.0, 0.05) == pytest.approx(0.05 + 0.15 * 1.0, abs=0.03)
    assert step_time(6.3, 0.92, 0.045, 0.5) == pytest.approx(0.30, abs=0.01)


def _flight(hover=0.42, drag=0.6, boost=False, n=3000, dt=0.01, seed=1, lag=None):
    """A synthetic flight: attitude doublets (through the response ``lag`` = (wn, zeta,
    delay) if given), thrust following a height loop, positions integrated with (4.4)'s
    translational part and a linear drag. Returns t, measured attitude, thrust, positions,
    setpoints."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    sp = np.column_stack([doublets(t, math.radians(8.0), 4.0, 1.0),
                          doublets(t, math.radians(6.0), 3.0, 2.0), np.zeros(n)])
    if lag is not None:
        th, ph = (simulate_axis(t, t, sp[:, i], *lag, a0=0.0) for i in (0, 1))
    else:
        th, ph = sp[:, 0], sp[:, 1]
    ps = np.zeros(n)
    x = np.zeros((n, 3))
    v = np.zeros((n, 3))
    x[0, 2] = 5.0
    thrust = np.zeros(n)
    for k in range(n - 1):
        c = math.cos(th[k]) * math.cos(ph[k])
        thr = hover * (1 + 0.5 * (5.0 - x[k, 2]) - 0.8 * v[k, 2]) + 0.02 * math.sin(1.3 * t[k])
        thrust[k] = thr
        u1 = G * thr / hover / (c if boost else 1.0)
        cth, sth, cph, sph = math.cos(th[k]), math.sin(th[k]), math.cos(ph[k]), math.sin(ph[k])
        a = np.array([u1 * sth * cph, -u1 * sph, u1 * cth * cph - G]) - drag * v[k]
        v[k + 1] = v[k] + a * dt
        x[k + 1] = x[k] + v[k] * dt
    thrust[-1] = thrust[-2]
    att = np.column_stack([th, ph, ps]) + rng.normal(0, 1e-4, (n, 3))
    return t, att, thrust, x + rng.normal(0, 0.002, x.shape), sp


def test_hover_and_drag_from_the_balances():
    from gs_core.identify import kinematics

    t, att, thrust, pos, _ = _flight()
    tk, v, a = kinematics(t, pos)
    th, ph, ps = (np.interp(tk, t, att[:, i]) for i in range(3))
    thr = np.interp(tk, t, thrust)
    h, _ = fit_hover(thr, th, ph, a[:, 2], G, angle_boost=False)
    assert h == pytest.approx(0.42, rel=0.02)
    d, _ = fit_drag(v, a, th, ph, ps, G)
    assert d == pytest.approx(0.6, rel=0.1)
    with pytest.raises(ValueError, match="hardly moved"):
        fit_drag(np.zeros((20, 3)), np.zeros((20, 3)), np.zeros(20), np.zeros(20), np.zeros(20), G)


def test_identify_builds_a_profile_and_detects_angle_boost():
    # the attitude responds to the setpoints through a known lag
    t, att, thrust, pos, sp = _flight(hover=0.39, drag=0.3, boost=True, lag=(7.0, 0.9, 0.05))
    sp[:, 2] = doublets(t, math.radians(15.0), 6.0, 1.0)
    att[:, 2] = simulate_axis(t, t, sp[:, 2], 4.0, 0.7, 0.1, a0=0.0)
    data = IdentifyData(t_att=t, att=att, t_sp=t, sp=sp, thrust=thrust, t_pos=t, pos=pos)
    res = identify(data, name="synthetic", source="test", g=G,
                   params_drag=Params().drag[0], angle_boost=None)
    p = res.profile
    assert isinstance(p, VehicleProfile)
    assert p.pitch.wn == pytest.approx(7.0, rel=0.05) and p.roll.delay == pytest.approx(0.05, abs=0.01)
    assert p.yaw.wn == pytest.approx(4.0, rel=0.05)
    assert p.hover_thrust == pytest.approx(0.39, rel=0.03)
    assert p.angle_boost is True
    assert p.drag == pytest.approx(0.3 - Params().drag[0], rel=0.2)
    assert VehicleProfile.from_dict(p.to_dict()) == p      # TOML-writable round trip


def test_identify_refuses_too_little_data():
    t = np.arange(0.0, 0.5, 0.01)
    z = np.zeros((t.shape[0], 3))
    with pytest.raises(ValueError, match="overlap"):
        identify(IdentifyData(t, z, t, z, np.full(t.shape, 0.5)), name="x", source="")
    t = np.arange(0.0, 5.0, 0.01)
    z = np.zeros((t.shape[0], 3))
    sp = np.column_stack([doublets(t)] * 3)
    with pytest.raises(ValueError, match="no hover thrust"):
        identify(IdentifyData(t, sp, t, sp, np.full(t.shape, math.nan)), name="x", source="")


def _sweep(d=0.24, q=0.035, n=4000, seed=3, speeds=(0.3, 4.0), yaw_offset=0.6):
    """In-air samples of a vehicle whose speed sweeps ``speeds`` in a direction ``yaw_offset``
    rad off its nose (the yaw frame's velocity has both components), holding the drag d w +
    q w|w| (yaw frame) with its tilt: v, a = 0, theta, phi, psi."""
    rng = np.random.default_rng(seed)
    psi = np.linspace(0.0, 6.0, n)
    sp = np.linspace(*speeds, n)
    wx, wy = sp * np.cos(yaw_offset), sp * np.sin(yaw_offset)
    fx, fy = d * wx + q * wx * np.abs(wx), d * wy + q * wy * np.abs(wy)   # yaw-frame thrust
    # (4.4) in the yaw frame: fx = u1 sin(theta) cos(phi), fy = -u1 sin(phi), fz = G
    theta = np.arctan2(fx, G)
    phi = np.arctan2(-fy, np.hypot(fx, G))
    c, s = np.cos(psi), np.sin(psi)
    v = np.column_stack([c * wx - s * wy, s * wx + c * wy, np.zeros(n)])
    a = rng.normal(0.0, 0.01, (n, 3))
    return v, a, theta, phi, psi


def test_the_quadratic_drag_fit_recovers_both_coefficients_in_the_yaw_frame():
    from gs_core.identify import drag_fit, fit_drag_quadratic, profile_drag

    v, a, th, ph, ps = _sweep()
    d, q, rms = fit_drag_quadratic(v, a, th, ph, ps, G)
    assert d == pytest.approx(0.24, rel=0.03) and q == pytest.approx(0.035, rel=0.03)
    fit = drag_fit(v, a, th, ph, ps, G, params_drag=0.005)
    assert fit["drag_quadratic"] == pytest.approx(0.035, rel=0.03) and "note" not in fit
    assert fit["drag_linear_total"] == pytest.approx(0.24, rel=0.03)
    assert fit["rms_accel_quadratic"] < 0.5 * fit["rms_accel"]  # the linear fit cannot follow
    drag, dq = profile_drag(fit)
    assert drag == pytest.approx(fit["drag_linear_total"] - 0.005) and dq == fit["drag_quadratic"]
    # a world-frame fit would be off here: the velocity is 0.6 rad off the nose and turns


@pytest.mark.parametrize("speeds, why", [((3.1, 3.2), "narrow a range"),   # one speed
                                         ((0.3, 1.5), "2 m/s or more")])   # slow
def test_without_a_speed_range_the_linear_fit_stands_with_a_note(speeds, why):
    from gs_core.identify import drag_fit, profile_drag, speed_range

    v, a, th, ph, ps = _sweep(speeds=speeds)
    ok, info = speed_range(v)
    assert not ok and info["speed_p95"] == pytest.approx(speeds[1], rel=0.05)
    fit = drag_fit(v, a, th, ph, ps, G, params_drag=0.005)
    assert fit["drag_quadratic"] == 0.0 and why in fit["note"] and "linear drag only" in fit["note"]
    assert "drag_linear_total" not in fit
    assert profile_drag(fit) == (pytest.approx(fit["drag_total"] - 0.005), 0.0)
    # with a lower threshold the slow sweep is fitted for both
    if speeds[1] < 2:
        assert speed_range(v, min_speed=1.0)[0]


def test_a_negative_quadratic_fit_keeps_the_linear_one():
    from gs_core.identify import drag_fit

    v, a, th, ph, ps = _sweep(d=0.4, q=-0.02)
    fit = drag_fit(v, a, th, ph, ps, G)
    assert fit["drag_quadratic"] == 0.0 and "came out negative" in fit["note"]


def test_the_doublet_flight_is_linear_only_with_the_reason_in_the_fit():
    t, att, thrust, pos, sp = _flight(hover=0.39, drag=0.3, lag=(7.0, 0.9, 0.05))
    sp[:, 2] = doublets(t, math.radians(15.0), 6.0, 1.0)
    att[:, 2] = simulate_axis(t, t, sp[:, 2], 4.0, 0.7, 0.1, a0=0.0)
    data = IdentifyData(t_att=t, att=att, t_sp=t, sp=sp, thrust=thrust, t_pos=t, pos=pos)
    res = identify(data, name="synthetic", source="test", g=G, params_drag=Params().drag[0])
    assert res.profile.drag_quadratic == 0.0
    assert "linear drag only" in res.profile.fit["drag"]["note"]
    assert res.profile.fit["drag"]["params_drag"] == Params().drag[0]
