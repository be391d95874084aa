"""The profile-aware design against a delayed, lagging plant (sim.inner_loop), and the thesis
design behind the same plant (issue 10: the regression the real stacks showed).

The plant: ArduCopter-like attitude response (wn 8 rad/s, zeta 0.9; yaw 5 rad/s, zeta 1),
angle boost, hover thrust 0.39, and a transport delay of 0.2 s or 0.3 s on every attitude axis.
"Sustained oscillation" is measured as the rms deviation of the true pitch and roll from the
attitude the flatness reference needs, over the second half of the run.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from gs_core.config import Config
from gs_core.controller import Controller
from gs_core.design import build_table
from gs_core.reference import make_scenario
from gs_core.vehicle_profile import AxisResponse, VehicleProfile
from sim.closed_loop import simulate
from sim.inner_loop import InnerLoopPlant, thesis_bridge_setpoint

DURATION = 20.0


def arducopter_like(delay: float) -> VehicleProfile:
    return VehicleProfile(name=f"ac-{delay}", hover_thrust=0.39, angle_boost=True,
                          roll=AxisResponse(8.0, 0.9, delay), pitch=AxisResponse(8.0, 0.9, delay),
                          yaw=AxisResponse(5.0, 1.0, delay))


@pytest.fixture(scope="module")
def profile_tables():
    return {d: build_table(Config(), profile=arducopter_like(d))[0] for d in (0.2, 0.3)}


@pytest.fixture(scope="module")
def thesis_table():
    return build_table(Config())[0]


def _attitude_error_deg(res, traj, params) -> float:
    h = res.n // 2
    ref = np.array([traj.full(t, params)[3:5] for t in res.t[h:]])
    return float(np.degrees(np.sqrt(np.mean((res.x[h:, 3:5] - ref) ** 2))))


def _rmse(res) -> float:
    return float(np.sqrt(np.mean(np.sum((res.x[:, :3] - res.r[:, :3]) ** 2, axis=1))))


@pytest.mark.parametrize("delay", [0.2, 0.3])
@pytest.mark.parametrize("scenario", ["circle-tangent", "helix", "lissajous"])
@pytest.mark.parametrize("feedforward", [False, True])
def test_profile_design_flies_the_delayed_plant_without_oscillation(profile_tables, delay,
                                                                    scenario, feedforward):
    table = profile_tables[delay]
    prof = arducopter_like(delay)
    c = Controller(table)
    traj = make_scenario(scenario)
    res = simulate(c, traj, duration=DURATION, plant=InnerLoopPlant(table.params, prof),
                   feedforward=feedforward)
    assert not res.diverged, res.reason
    assert res.t_end == pytest.approx(DURATION)
    # never more tilt than the limit (the setpoint is clipped; the response overshoots a little)
    assert np.max(np.hypot(res.u[:, 1], res.u[:, 2])) <= table.limits.max_tilt + 1e-12
    assert np.max(np.abs(res.x[:, 3:5])) < table.limits.max_tilt + math.radians(3)
    att = _attitude_error_deg(res, traj, c.params)
    rmse = _rmse(res)
    # (most of the feed-forward RMSE is the start: the estimate starts at rest on the moving
    # reference; measured 0.38-0.40 m circle and helix, 1.8-2.2 m Lissajous)
    if scenario == "lissajous":  # 5 m/s with steps in z: transients, but bounded
        assert att < 8.0 and rmse < (2.5 if feedforward else 4.0)
    else:
        assert att < 1.0 and rmse < (0.5 if feedforward else 1.5)
        assert _pitch_peak(res)[1] < 3.0  # bounded by the reference's own attitude (a few deg)
        if feedforward:  # settled: the last quarter tracks to centimetres
            q = 3 * res.n // 4
            e = np.linalg.norm(res.x[q:, :3] - res.r[q:, :3], axis=1)
            assert np.sqrt(np.mean(e ** 2)) < 0.05


@pytest.mark.parametrize("delay", [0.2, 0.3])
@pytest.mark.parametrize("scenario", ["circle-tangent", "helix"])
def test_thesis_design_behind_the_same_plant_oscillates(thesis_table, delay, scenario):
    prof = arducopter_like(delay)
    c = Controller(thesis_table)
    traj = make_scenario(scenario)
    plant = InnerLoopPlant(thesis_table.params, prof, measure_attitude=False,
                           setpoint_of=thesis_bridge_setpoint(c))
    res = simulate(c, traj, duration=DURATION, plant=plant, feedforward=True)
    # the attitude swings at a fraction of a hertz (ArduCopter SITL: 0.33 Hz) instead of
    # following the few degrees the reference needs, and the vehicle is metres off the path
    assert res.diverged or _attitude_error_deg(res, traj, c.params) > 10.0
    assert res.diverged or _rmse(res) > 1.5
    if not res.diverged:
        f, amp = _pitch_peak(res)
        assert 0.1 <= f <= 0.6 and amp > 10.0


def _pitch_peak(res) -> tuple[float, float]:
    """(frequency Hz, amplitude deg) of the largest spectral line of the pitch over the second
    half of the run (mean removed)."""
    h = res.n // 2
    x = res.x[h:, 3] - np.mean(res.x[h:, 3])
    spec = np.abs(np.fft.rfft(x))
    k = int(np.argmax(spec))
    return float(np.fft.rfftfreq(len(x), res.dt)[k]), float(np.degrees(2 * spec[k] / len(x)))


@pytest.mark.parametrize("noise, factor, jump", [
    # an autopilot's EKF output (the stacks' telemetry: 0.1-4 mm about a smooth track) with the
    # default observer (factor_profile 2)
    (0.002, None, 0.03),
    # a noisy position source, 2 cm and 0.01 rad white: the default chatters (0.19 rad per step
    # median), a slower observer does not (docs/design.md, "The observer of the profile model")
    (0.02, 0.4, 0.02),
])
def test_measurement_noise_does_not_make_the_tilt_setpoint_chatter(profile_tables, noise, factor, jump):
    # with the default R of the profile model (wu_profile, attitude setpoints at 1) the setpoint
    # moves by milliradians per step; with the thesis' R = 0.001 I it jumped by 0.2 rad per
    # step (median, docs/design.md)
    prof = arducopter_like(0.2)
    table = profile_tables[0.2] if factor is None else \
        build_table(Config().replace(observer={"factor_profile": factor}), profile=prof)[0]
    ang = noise / 2.0
    plant = InnerLoopPlant(table.params, prof, output_noise=[noise, noise, noise, ang],
                           attitude_noise=[ang, ang], seed=0)
    res = simulate(Controller(table), make_scenario("circle-tangent"), duration=DURATION,
                   plant=plant, feedforward=True)
    assert not res.diverged
    assert np.median(np.abs(np.diff(res.u[:, 1]))) < jump
    assert np.median(np.abs(np.diff(res.u[:, 2]))) < jump
    assert _rmse(res) < 0.5


@pytest.mark.parametrize("designed_drag, lags", [(0.582, True), (0.998, False)])
def test_a_profile_with_half_the_vehicles_drag_lags_on_the_circle(designed_drag, lags):
    """What PX4 SIH showed (docs/autopilots.md, "Why SIH was harder"): px4-sih's manoeuvre
    identified 0.58 1/s of drag where SIH has SIH_KDV / SIH_MASS = 1.0 1/s; the feed-forward
    then lacks 0.4 1/s x 1.57 m/s along the track, the feedback supplies it from a position
    error that turns with the circle (the integrator cannot hold it), and the vehicle lags.
    Measured here: 0.20 m over the last quarter with 0.582 (0.73 m with the observer at the
    thesis' factor 0.4 instead of factor_profile 2), 7 mm with 0.998."""
    import dataclasses

    from gs_core.vehicle_profile import resolve_profile

    true = resolve_profile("px4-sih")
    assert true.drag == pytest.approx(1.0, abs=0.05)  # SIH_KDV / SIH_MASS - the params' 0.005
    table = build_table(Config(), profile=dataclasses.replace(true, drag=designed_drag))[0]
    res = simulate(Controller(table), make_scenario("circle-tangent"), duration=DURATION,
                   plant=InnerLoopPlant(Config().params, true), feedforward=True)
    assert not res.diverged, res.reason
    q = 3 * res.n // 4
    last = float(np.sqrt(np.mean(np.sum((res.x[q:, :3] - res.r[q:, :3]) ** 2, axis=1))))
    assert (last > 0.15) if lags else (last < 0.05), last


def _golden_hash(res) -> str:
    import hashlib

    m = hashlib.sha256()
    for a in (res.x, res.u, res.x_hat):
        m.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return m.hexdigest()[:16]


def test_without_quadratic_drag_the_thesis_and_profile_runs_are_bit_for_bit_as_before():
    """The numbers of the commit before drag_quadratic existed (4a976ed; numpy 2.x on x86-64,
    as CI runs): table content hashes and a sha256 of the 2 s runs' x, u and x_hat on the 10 s
    circle with the feedforward. A platform whose libm rounds sin/cos differently may differ in
    the last bits: re-record these there (tests/sim/test_profile_closed_loop.py)."""
    tr = make_scenario("circle-tangent", period=10.0)
    t = build_table(Config())[0]
    res = simulate(Controller(t), tr, duration=2.0, feedforward=True)
    assert (t.content_hash[:16], _golden_hash(res)) == ("a8a820c2ec8fc883", "e4108aaac8e0813c")
    prof = VehicleProfile(name="golden", hover_thrust=0.39, angle_boost=True, drag=0.27,
                          roll=AxisResponse(6.3, 0.93, 0.06), pitch=AxisResponse(6.5, 0.96, 0.06),
                          yaw=AxisResponse(5.0, 0.49, 0.22))
    tp = build_table(Config(), profile=prof)[0]
    res = simulate(Controller(tp), tr, duration=2.0, feedforward=True,
                   plant=InnerLoopPlant(Config().params, prof))
    assert (tp.content_hash[:16], _golden_hash(res)) == ("2980f4d1a5891f82", "9d55d32e43b91b68")


def _along_track_lag(res) -> float:
    """Mean along-track lag over the second half, m (positive: behind the reference)."""
    h = res.n // 2
    e = res.r[h:, :3] - res.x[h:, :3]
    v = np.gradient(res.r[h:, :3], res.dt, axis=0)
    return float(np.mean(np.sum(e * v, axis=1) / np.linalg.norm(v, axis=1)))


@pytest.mark.parametrize("designed, lags", [("linear", True), ("quadratic", False)])
def test_a_quadratic_drag_in_the_profile_removes_the_lag_of_the_fast_circle(designed, lags):
    """An offline vehicle with ArduCopter SITL's drag (0.242 v + 0.033 v|v| per unit mass, the
    params' 0.005 included): designed with one linear coefficient identified at low speed
    (0.27 1/s) the 10 s circle (3.1 m/s) lags, as on SITL (docs/autopilots.md); with the
    quadratic term in the profile the feedforward supplies the drag and the lag is gone.
    Measured: 0.094 m with the linear design, 0.00004 m with the quadratic one."""
    import dataclasses

    base = arducopter_like(0.06)
    true = dataclasses.replace(base, drag=0.237, drag_quadratic=0.033)
    design = dataclasses.replace(base, drag=0.265) if designed == "linear" else true
    table = build_table(Config(), profile=design)[0]
    res = simulate(Controller(table), make_scenario("circle-tangent", period=10.0),
                   duration=DURATION, plant=InnerLoopPlant(Config().params, true),
                   feedforward=True)
    assert not res.diverged, res.reason
    lag = _along_track_lag(res)
    assert (lag > 0.06) if lags else (abs(lag) < 0.01), lag
