"""Controller.step for a profile table (attitude setpoints out, y with roll and pitch in, the
delay equalised and predicted over) and the tilt limit of both models."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gs_core.config import Config
from gs_core.controller import Controller
from gs_core.design import build_table
from gs_core.reference import make_scenario
from gs_core.vehicle_profile import AxisResponse, VehicleProfile
from sim.closed_loop import simulate

PROFILE = VehicleProfile(name="t", hover_thrust=0.4, roll=AxisResponse(8.0, 0.9, 0.2),
                         pitch=AxisResponse(8.0, 0.9, 0.2), yaw=AxisResponse(5.0, 1.0, 0.2))


@pytest.fixture(scope="module")
def table():
    return build_table(Config(), profile=PROFILE)[0]


def _y(pos, att=(0.0, 0.0), psi=0.0):
    return np.array([*pos, *att, psi])


@pytest.mark.parametrize("psi", [0.0, 2.0, 2.0 + 4 * math.pi, -3.0])
def test_hover_on_the_reference_commands_the_hover_setpoint(table, psi):
    c = Controller(table, scheduler="interp")
    r = np.array([1.0, 2.0, 3.0, psi])
    for _ in range(50):
        u = c.step(_y((1.0, 2.0, 3.0), psi=math.remainder(psi, 2 * math.pi)), r)
    assert np.allclose(u, [table.params.g, 0.0, 0.0, psi], atol=1e-9)
    assert c.x_hat.shape == (12,) and c.sigma.shape == (4,)
    assert c.initialised and c.sector >= 0


def test_output_feedback_needs_roll_and_pitch(table):
    c = Controller(table)
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        c.step(np.zeros(4), np.zeros(4))
    assert not c.initialised  # refused before any change


def test_measured_roll_and_pitch_correct_the_estimate(table):
    c = Controller(table)
    r = np.zeros(4)
    c.step(_y((0, 0, 0)), r)
    c2 = Controller(table)
    c2.step(_y((0, 0, 0)), r)
    c.step(_y((0, 0, 0), att=(0.1, 0.0)), r)
    c2.step(_y((0, 0, 0)), r)
    assert c.x_hat[3] - c2.x_hat[3] > 1e-3  # the pitch measurement moved the pitch estimate


def test_setpoint_never_exceeds_the_tilt_limit(table):
    c = Controller(table)
    lim = table.limits
    r = np.array([80.0, -60.0, 3.0, 1.0])  # far away: the raw law asks for a large tilt
    tilts = []
    for _ in range(200):
        u = c.step(_y((0, 0, 0)), r)
        tilts.append(math.hypot(u[1], u[2]))
        assert abs(u[3] - 1.0) <= lim.max_yaw_offset + 1e-12
    assert max(tilts) == pytest.approx(lim.max_tilt, abs=1e-9)
    assert c.saturated[1] or c.saturated[2]


def test_thrust_is_held_back_to_the_attitude_delay(table):
    # thrust_delay 0, attitude delay 0.2 s: the core sends a thrust change 20 steps late
    c = Controller(table)
    assert c.n_delay == 20
    r = np.array([0.0, 0.0, 1.0, 0.0])  # climb 1 m from hover at z = 0
    u1 = [c.step(_y((0, 0, 0)), r)[0] for _ in range(25)]
    assert u1[:20] == [table.params.g] * 20
    assert u1[20] > table.params.g + 0.1


def test_reset_restores_the_initial_state(table):
    c = Controller(table)
    r = np.array([1.0, 0.0, 0.0, 0.0])
    first = [c.step(_y((0, 0, 0)), r) for _ in range(30)]
    c.reset()
    again = [c.step(_y((0, 0, 0)), r) for _ in range(30)]
    assert np.array_equal(np.array(first), np.array(again))


def test_thesis_model_tilt_limit_keeps_the_lissajous_upright():
    # issue 10: output feedback + feedforward, the estimate starts at rest while the reference
    # moves at 5 m/s; without a tilt bound the saturated accelerations flipped it at 0.84 s
    table = build_table(Config())[0]
    traj = make_scenario("lissajous")
    res = simulate(Controller(table), traj, duration=10.0, feedforward=True)
    assert not res.diverged, res.reason
    # the braking acts on the commanded attitude, pulled toward the estimate: once the observer
    # has converged (2 s) the true attitude stays within the limit; before, the attitude error
    # of the estimate (it starts level and at rest) adds to it (measured: 58 deg peak at 1.3 s)
    late = res.t >= 2.0
    assert np.max(np.abs(res.x[late, 3:5])) < table.limits.max_tilt + math.radians(1)
    assert np.max(np.abs(res.x[:, 3:5])) < math.radians(65)
    no_tilt = dataclasses.replace(table.limits, max_tilt=math.inf)
    res0 = simulate(Controller(table, limits=no_tilt), traj, duration=10.0, feedforward=True)
    assert res0.diverged and "tilt" in res0.reason  # the regression this limit fixes


def test_limits_refuse_a_bad_tilt():
    from gs_core.config import Limits

    for bad in (0.0, -0.1, math.pi / 2, float("nan"), True):
        with pytest.raises(ValueError, match="max_tilt"):
            Limits(max_tilt=bad)
    assert Limits(max_tilt=math.inf).max_tilt == math.inf


def test_a_profile_without_delay_and_the_kalman_observer():
    # n_delay = 0: no predictor, the observer predicts with this step's input
    from gs_core.vehicle_profile import IDEAL
    from sim.inner_loop import InnerLoopPlant

    table = build_table(Config().replace(observer={"method": "kalman"}), profile=IDEAL)[0]
    assert table.meta["margins"]["rho_observer_max"] < 1.0
    c = Controller(table)
    assert c.n_delay == 0
    res = simulate(c, make_scenario("circle-tangent"), feedforward=True,
                   plant=InnerLoopPlant(table.params, IDEAL))
    assert not res.diverged
    # the estimate starts at rest on the moving reference; the Kalman gain converges slowly
    # (measured rms over 2 s windows: 0.66 m at the start, 0.047 m at the end)
    e = np.linalg.norm(res.x[:, :3] - res.r[:, :3], axis=1)
    assert np.sqrt(np.mean(e[-200:] ** 2)) < 0.06
    assert np.sqrt(np.mean(e[-200:] ** 2)) < 0.2 * np.sqrt(np.mean(e[:200] ** 2))


class _Ahead:
    """A trajectory evaluated ``d`` seconds ahead (what a caller with preview passes)."""

    def __init__(self, tr, d):
        self.tr, self.d, self.duration, self.name = tr, d, tr.duration, tr.name

    def output(self, t):
        return self.tr.output(t + self.d)

    def full(self, t, p):
        return self.tr.full(t + self.d, p)


def test_preview_takes_the_reference_for_t_plus_the_delay():
    from sim.inner_loop import InnerLoopPlant

    table = build_table(Config(), profile=PROFILE)[0]
    tr = make_scenario("helix")
    errs = {}
    for name, preview, shift in (("preview", True, True), ("unshifted", True, False),
                                 ("extrapolated", False, False)):
        c = Controller(table, preview=preview)
        traj = _Ahead(tr, c.preview_s if shift else 0.0)
        res = simulate(c, traj, duration=20.0, feedforward=True, x0=tr.full(0.0, c.params)[:12],
                       plant=InnerLoopPlant(table.params, PROFILE))
        ref = np.array([tr.output(t)[:3] for t in res.t])
        e = np.linalg.norm(res.x[:, :3] - ref, axis=1)[res.n // 2:]
        errs[name] = float(np.sqrt(np.mean(e ** 2)))
    assert Controller(table, preview=True).preview_s == pytest.approx(0.2)
    # measured over the second half of 20 s: 0.0154 m (preview), 0.0150 m (extrapolated),
    # 0.31 m (unshifted)
    assert errs["preview"] < 0.03 and errs["extrapolated"] < 0.03
    assert errs["unshifted"] > 0.1  # a reference for now, taken as one for t + 0.2 s: it lags
    with pytest.raises(ValueError, match="preview"):
        Controller(table, preview=1)
