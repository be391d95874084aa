"""Closed-loop tests: gs_core.Controller flying gs_core.reference scenarios against sim.Plant.

The thesis' qualitative results (chapter 5) are the assertions: a fixed gain tracks the
constant-yaw circle but loses the tangent-yaw one, the sector schedule tracks the helix and the
Lissajous curve, PI removes the steady errors P leaves, the observer converges, continuous
schedules remove the switching jumps, feedforward removes the lag.
"""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from gs_core.controller import Controller
from gs_core.model import C_OUT
from gs_core.reference import make_scenario
from sim import Plant, metrics, simulate
from sim.closed_loop import MAX_POS_ERR, initial_state

X_HAT_ERR = np.array([0.5, 0.5, 0.5, 0.0, 0.0, 0.2] + [0.0] * 6)  # 0.5 m, 0.2 rad
TIMING_KEYS = ("wall_s", "realtime_factor")


@pytest.fixture(scope="module")
def table_switch_p():
    """A fine table for the thesis' switching rule (5 deg grid: fast to design)."""
    from gs_core.config import Config
    from gs_core.design import build_table

    cfg = Config().replace(design={"control": "p"})
    return build_table(cfg, sector_width=math.pi / 36)[0]


def run(table, scenario, *, feedback="state", scheduler="sector", duration=None, plant=None,
        scenario_kw=None, limits=None, **kw):
    c = Controller(table, feedback=feedback, scheduler=scheduler, limits=limits)
    tr = make_scenario(scenario, **(scenario_kw or {}))
    res = simulate(c, tr, duration=duration, plant=plant or Plant(table.params), **kw)
    return res, metrics(res)


def assert_json_clean(m):
    text = json.dumps(m, allow_nan=False)  # raises on NaN / inf
    assert json.loads(text) == m


# -- the result record ------------------------------------------------------------

def test_result_arrays_and_initial_state(table_pi):
    res, m = run(table_pi, "circle-tangent", feedback="output", duration=2.0,
                 x_hat0_error=X_HAT_ERR)
    n = 200
    assert res.n == n and not res.diverged and res.reason == ""
    assert res.t.shape == (n,) and res.x.shape == (n, 12) and res.x_hat.shape == (n, 12)
    assert res.r.shape == (n, 4) and res.u.shape == (n, 4) and res.sector.shape == (n,)
    np.testing.assert_allclose(res.t, np.arange(n) * 0.01)
    # default start without feedforward: hovering at C^T r(0), at rest
    tr = make_scenario("circle-tangent")
    np.testing.assert_allclose(res.x[0], C_OUT.T @ tr.output(0.0))
    np.testing.assert_allclose(res.x_hat[0], res.x[0] + X_HAT_ERR)
    np.testing.assert_allclose(res.r[0], tr.output(0.0))
    for k in (0, 57, 199):
        np.testing.assert_allclose(res.r[k], tr.output(res.t[k]))
    assert m["steps"] == n and m["t_end_s"] == pytest.approx(2.0)
    assert m["start"] == "hover"
    assert_json_clean(m)


def test_feedforward_starts_on_the_full_reference(table_p):
    res, m = run(table_p, "circle-tangent", duration=1.0, feedforward=True)
    tr = make_scenario("circle-tangent")
    x_ref0 = initial_state(tr, table_p.params)
    np.testing.assert_allclose(res.x[0], x_ref0)
    assert x_ref0[6] == pytest.approx(2 * math.pi * 5.0 / 20.0)  # the reference's speed
    assert m["start"] == "reference"
    assert m["max_pos_err_m"] < 1e-6  # on an exact solution of (4.4) nothing happens


def test_control_period_not_a_multiple_of_the_plant_step_is_refused(table_p):
    c = Controller(table_p, feedback="state", scheduler="sector")
    with pytest.raises(ValueError, match="plant step"):
        simulate(c, make_scenario("hover"), duration=1.0, plant=Plant(table_p.params, rate=250.0))
    res = simulate(c, make_scenario("hover"), duration=1.0, plant=Plant(table_p.params, rate=200.0))
    assert res.plant_rate == 200.0 and not res.diverged


def test_progress_wraps_the_step_iterable(table_p):
    seen = []

    def progress(it):
        seen.append(len(it))
        return iter(it)

    c = Controller(table_p, feedback="state", scheduler="sector")
    simulate(c, make_scenario("hover"), duration=0.5, progress=progress)
    assert seen == [50]


# -- thesis §5.1: fixed gain ------------------------------------------------------

def test_fixed_gain_tracks_the_constant_yaw_circle(table_p):
    _, m = run(table_p, "circle", scheduler="fixed")
    assert not m["diverged"]
    assert m["rmse_pos_m"] < 1.3 and m["max_pos_err_m"] < 1.3  # the x_ss = C^T r lag, 1.2 m
    assert m["rmse_yaw_rad"] < 1e-6
    assert m["switches"] == 0


def test_fixed_gain_loses_the_tangent_yaw_circle(table_p):
    # the thesis' model as printed: no tilt limit (with it the tilt stays bounded and the run
    # ends by the position error instead, tested below)
    no_tilt = dataclasses.replace(table_p.limits, max_tilt=math.inf)
    res, m = run(table_p, "circle-tangent", scheduler="fixed", limits=no_tilt)
    assert m["diverged"] is True
    assert "tilt" in m["diverged_reason"]
    # the thesis: unstable after about 30 % of the lap (20 s), yaw far beyond delta_crit
    assert 3.0 < m["t_end_s"] < 10.0
    assert res.x[-1, 5] > table_p.delta_crit["state"]
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.u))
    assert_json_clean(m)


def test_with_the_tilt_limit_the_fixed_gain_still_loses_the_circle_but_never_flips(table_p):
    res, m = run(table_p, "circle-tangent", scheduler="fixed")
    assert m["diverged"] is True
    assert "position error" in m["diverged_reason"]
    assert np.max(np.abs(res.x[:, 3:5])) < table_p.limits.max_tilt + 0.05


def test_sector_schedule_tracks_the_tangent_yaw_circle(table_p):
    _, m = run(table_p, "circle-tangent", scheduler="sector")
    assert not m["diverged"]
    assert m["max_pos_err_m"] < 1.3  # the lead's ~1.2 m lag
    assert m["switches"] == 11  # one lap through 12 sectors


# -- thesis §5.2-5.5: sector schedule on the helix and the Lissajous curve ----------

@pytest.mark.parametrize("feedback", ["state", "output"])
@pytest.mark.parametrize("control", ["p", "pi"])
def test_sector_tracks_helix(request, control, feedback):
    table = request.getfixturevalue(f"table_{control}")
    kw = {"x_hat0_error": X_HAT_ERR} if feedback == "output" else {}
    _, m = run(table, "helix", feedback=feedback, duration=20.0, **kw)
    assert not m["diverged"], m["diverged_reason"]
    assert m["psi_tol"] == pytest.approx(math.pi / 6)
    assert m["max_pos_err_m"] < 1.6 and m["lag_m"] < 1.3
    assert m["rmse_yaw_rad"] < 0.25
    assert m["switches"] >= 20  # 2 yaw turns in 20 s through 12 sectors
    if feedback == "output":
        assert m["observer_err_at_3s"] < 0.05  # from 0.5 m / 0.2 rad
    else:
        assert m["observer_err_at_3s"] is None


@pytest.mark.parametrize("feedback", ["state", "output"])
@pytest.mark.parametrize("control", ["p", "pi"])
def test_sector_tracks_lissajous(request, control, feedback):
    table = request.getfixturevalue(f"table_{control}")
    kw = {"x_hat0_error": X_HAT_ERR} if feedback == "output" else {}
    res, m = run(table, "lissajous", feedback=feedback, duration=30.0, **kw)
    assert not m["diverged"], m["diverged_reason"]
    # ~5 m/s along the curve: a lag of ~2.5 m without feedforward, plus the 4 m z steps
    assert m["rmse_pos_m"] < 3.0 and m["max_pos_err_m"] < 6.0
    assert m["rmse_yaw_rad"] < 0.3
    assert m["switches"] >= 20
    z_err = np.abs(res.x[:, 2] - res.r[:, 2])
    assert z_err[(res.t > 18) & (res.t < 20)].max() < 0.3  # settled after the 10 s step
    if feedback == "output":
        assert m["observer_err_at_3s"] < 0.05


def test_pi_removes_the_steady_z_and_yaw_error_p_leaves_on_the_helix(table_p, table_pi):
    res_p, m_p = run(table_p, "helix", duration=30.0)
    res_pi, m_pi = run(table_pi, "helix", duration=30.0)
    late_p, late_pi = res_p.t > 20, res_pi.t > 20
    ez_p = np.mean(res_p.x[late_p, 2] - res_p.r[late_p, 2])
    ez_pi = np.mean(res_pi.x[late_pi, 2] - res_pi.r[late_pi, 2])
    assert abs(ez_p) > 0.04  # a ramp in z: P lags behind
    assert abs(ez_pi) < 0.01
    assert m_p["final_yaw_err_rad"] > 0.15  # a ramp in yaw, 6 turns in 60 s
    assert m_pi["final_yaw_err_rad"] < 0.01


def test_observer_converges_from_the_initial_estimate_error(table_pi):
    res, m = run(table_pi, "helix", feedback="output", duration=4.0, x_hat0_error=X_HAT_ERR)
    e0 = np.linalg.norm((res.x_hat[0] - res.x[0])[[0, 1, 2, 5]])
    assert e0 == pytest.approx(math.sqrt(3 * 0.25 + 0.04))
    assert m["observer_err_at_3s"] < 0.02 * e0
    assert np.max(np.abs(res.x_hat[-1] - res.x[-1])) < 0.1  # the unmeasured states too


def test_output_feedback_with_noise_and_a_large_estimate_error(table_pi):
    plant = Plant(table_pi.params, output_noise=(0.02, 0.02, 0.02, 0.01), seed=3)
    _, m = run(table_pi, "circle-tangent", feedback="output", duration=10.0, plant=plant,
               x_hat0_error=X_HAT_ERR)
    assert not m["diverged"]
    assert m["observer_err_at_3s"] < 0.1
    assert m["lag_m"] < 1.3


# -- thesis §5.6: discontinuity of the switched schedules ---------------------------

def test_continuous_schedules_remove_the_switching_jumps(table_p, table_switch_p):
    jumps = {}
    for sched in ("sector", "switch", "interp", "exact"):
        table = table_switch_p if sched == "switch" else table_p
        _, m = run(table, "helix", scheduler=sched, duration=20.0)
        assert not m["diverged"]
        jumps[sched] = np.array(m["u_jump_max"])
    for cont in ("interp", "exact"):
        for disc in ("sector", "switch"):
            # pitch u2 keeps the start kick (~1.3); roll u3 jumps only at switches
            assert jumps[cont][1] < 0.5 * jumps[disc][1], (cont, disc, jumps)
            assert jumps[cont][2] < 0.05 * jumps[disc][2], (cont, disc, jumps)


# -- feedforward ------------------------------------------------------------------

@pytest.mark.parametrize("scenario", ["circle", "helix"])
@pytest.mark.parametrize("control, feedback", [("p", "state"), ("pi", "output")])
def test_feedforward_shrinks_the_lag_at_least_5x(request, scenario, control, feedback):
    table = request.getfixturevalue(f"table_{control}")
    _, m0 = run(table, scenario, feedback=feedback, duration=20.0)
    _, m1 = run(table, scenario, feedback=feedback, duration=20.0, feedforward=True)
    assert m0["lag_m"] > 0.8
    assert m1["lag_m"] < m0["lag_m"] / 5.0
    assert m1["feedforward"] is True and m0["feedforward"] is False


# -- wind: the thesis' perturbation w of (5.3) ------------------------------------

def test_wind_leaves_an_offset_under_p_and_pi_removes_it(table_p, table_pi):
    wind = (0.5, -0.3, -0.5)
    _, m_p = run(table_p, "hover", plant=Plant(table_p.params, wind=wind))
    _, m_pi = run(table_pi, "hover", plant=Plant(table_pi.params, wind=wind))
    _, m_calm = run(table_p, "hover")
    assert m_calm["final_pos_err_m"] < 1e-9
    assert m_p["final_pos_err_m"] > 0.1
    assert m_pi["final_pos_err_m"] < 0.02
    assert m_p["wind"] == list(wind)


# -- divergence: never an exception, never NaN -------------------------------------

def test_literal_lissajous_diverges_cleanly(table_p):
    # without the tilt limit (the thesis' model as printed; with it this run flies, 12.6 m rmse)
    no_tilt = dataclasses.replace(table_p.limits, max_tilt=math.inf)
    res, m = run(table_p, "lissajous", duration=10.0, scenario_kw={"time_scale": 1.0},
                 limits=no_tilt)
    assert m["diverged"] is True
    assert isinstance(m["diverged_reason"], str) and m["diverged_reason"]
    assert m["t_end_s"] < 10.0
    for a in (res.t, res.x, res.x_hat, res.r, res.u, res.psi_star):
        assert np.all(np.isfinite(a))
    assert_json_clean(m)
    assert all(v is None or math.isfinite(v) for v in m.values() if isinstance(v, float))


class _BadAfter:
    """A trajectory that turns NaN after t_bad: the controller refuses the step."""

    name = "bad"
    duration = 3.0

    def __init__(self, t_bad):
        self.t_bad = t_bad
        self.inner = make_scenario("hover")

    def output(self, t):
        return np.full(4, np.nan) if t > self.t_bad else self.inner.output(t)

    def full(self, t, params):
        return self.inner.full(t, params)


def test_controller_refusal_ends_the_run_as_diverged(table_p):
    c = Controller(table_p, feedback="state", scheduler="sector")
    res = simulate(c, _BadAfter(1.0))
    m = metrics(res)
    assert res.diverged and "controller refused" in res.reason
    assert res.n == 101  # t = 0 .. 1.0
    assert_json_clean(m)


def test_position_error_limit_stops_the_run(table_p):
    tr = make_scenario("hover")
    x0 = C_OUT.T @ tr.output(0.0)
    x0[0] += MAX_POS_ERR + 1.0
    c = Controller(table_p, feedback="state", scheduler="sector")
    res = simulate(c, tr, x0=x0)
    assert res.diverged and "position error" in res.reason and res.n == 0
    m = metrics(res)
    assert m["rmse_pos_m"] is None and m["u_peak"] == [None] * 4
    assert_json_clean(m)


# -- determinism --------------------------------------------------------------------

def _noisy(table, seed):
    plant = Plant(table.params, output_noise=(0.02, 0.02, 0.02, 0.01), wind=(0.2, 0.0, 0.0),
                  seed=seed)
    res, m = run(table, "circle-tangent", feedback="output", duration=5.0, plant=plant,
                 x_hat0_error=X_HAT_ERR)
    return res, metrics(res, seed=seed)


def test_same_seed_gives_identical_metrics(table_pi):
    res_a, a = _noisy(table_pi, 1)
    res_b, b = _noisy(table_pi, 1)
    _, c = _noisy(table_pi, 2)
    strip = lambda d: {k: v for k, v in d.items() if k not in TIMING_KEYS}  # noqa: E731
    assert strip(a) == strip(b)
    assert np.array_equal(res_a.x, res_b.x) and np.array_equal(res_a.u, res_b.u)
    assert strip(a) != strip(c)
    assert a["seed"] == 1


# -- the thesis' full-length runs -----------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["helix", "lissajous"])
def test_full_length_output_pi_with_noise(table_pi, scenario):
    plant = Plant(table_pi.params, output_noise=(0.02, 0.02, 0.02, 0.01), seed=11)
    res, m = run(table_pi, scenario, feedback="output", plant=plant, x_hat0_error=X_HAT_ERR)
    assert not m["diverged"], m["diverged_reason"]
    assert m["t_end_s"] == pytest.approx(m["duration_s"])
    assert m["observer_err_at_3s"] < 0.1
    assert m["rmse_pos_m"] < (1.2 if scenario == "helix" else 3.0)
    assert m["final_yaw_err_rad"] < 0.2
    assert m["realtime_factor"] > 1.0  # offline runs are faster than real time (~50x here)
