import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gs_core.config import Limits
from gs_core.controller import Controller
from gs_core.model import rk4_step

R0 = np.array([0.0, 0.0, 2.0, 0.0])


def _hover_state(z=2.0, psi=0.0):
    x = np.zeros(12)
    x[2], x[5] = z, psi
    return x


def _fly(c, steps, r_of_k, x0, *, feedback="output", noise=None, seed=0):
    """Close the loop around the nonlinear model (1 kHz RK4, ZOH) and return the states."""
    rng = np.random.default_rng(seed)
    x = x0.copy()
    p = c.params
    xs = []
    for k in range(steps):
        y = x[[0, 1, 2, 5]] if feedback == "output" else x.copy()
        if noise is not None:
            y = y + rng.normal(0.0, 1.0, y.shape) * noise
        u = c.step(y, r_of_k(k))
        for _ in range(10):
            x = rk4_step(x, u, p, c.dt / 10)
        xs.append(x)
    return np.array(xs)


@pytest.mark.parametrize("feedback", ["state", "output"])
def test_step_is_bit_for_bit_deterministic(table_pi, feedback):
    def run():
        c = Controller(table_pi, feedback=feedback, scheduler="interp")
        rng = np.random.default_rng(7)
        out = []
        for k in range(300):
            y = rng.normal(size=4 if feedback == "output" else 12)
            y[3 if feedback == "output" else 5] += 0.05 * k
            out.append(c.step(y, np.array([1.0, 2.0, 3.0, 0.03 * k])))
        return np.array(out), c.x_hat.copy(), c.sigma.copy()

    a, b = run(), run()
    for u, v in zip(a, b):
        assert u.tobytes() == v.tobytes()


def test_reset_returns_to_the_initial_state(table_pi):
    c = Controller(table_pi)
    first = [c.step(np.array([0.1, 0.0, 2.0, 0.2 * k]), R0) for k in range(50)]
    c.reset()
    assert not c.initialised and c.switches == 0 and not c.sigma.any()
    again = [c.step(np.array([0.1, 0.0, 2.0, 0.2 * k]), R0) for k in range(50)]
    assert all(np.array_equal(a, b) for a, b in zip(first, again))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_input_is_rejected_and_state_is_untouched(table_pi, bad):
    c = Controller(table_pi)
    for k in range(20):
        c.step(np.array([0.0, 0.0, 2.0, 0.01 * k]), R0)
    snapshot = (c.x_hat.copy(), c.sigma.copy(), c.u.copy(), c.steps, c.switches, c.sector)
    for y, r in [(np.array([0.0, bad, 2.0, 0.0]), R0), (np.array([0.0, 0.0, 2.0, 0.0]), np.array([bad, 0, 0, 0]))]:
        with pytest.raises(ValueError, match="non-finite"):
            c.step(y, r)
    after = (c.x_hat, c.sigma, c.u, c.steps, c.switches, c.sector)
    for a, b in zip(snapshot, after):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("y, r, match", [
    (np.zeros(3), R0, "y must have shape"),
    (np.zeros(4), np.zeros(5), "r must have shape"),
    ("abc", R0, "array of numbers"),
    (None, R0, "first step needs a measurement"),
])
def test_bad_shapes_are_rejected_clearly(table_pi, y, r, match):
    with pytest.raises(ValueError, match=match):
        Controller(table_pi).step(y, r)


def test_state_feedback_needs_the_full_state(table_pi):
    with pytest.raises(ValueError, match=r"\(12,\)"):
        Controller(table_pi, feedback="state").step(np.zeros(4), R0)


def test_hover_holds_and_a_step_settles(table_pi):
    c = Controller(table_pi, feedback="output")
    r1 = np.array([1.0, -1.0, 3.0, 0.5])
    xs = _fly(c, 1500, lambda k: R0 if k < 100 else r1, _hover_state())
    assert np.allclose(xs[99, [0, 1, 2, 5]], R0, atol=1e-6)
    assert np.allclose(xs[-1, [0, 1, 2, 5]], r1, atol=0.02)


def test_output_feedback_tolerates_initial_estimate_error_and_noise(table_pi):
    # the default observer must tolerate 0.5 m / 0.2 rad initial error and 2 cm / 0.01 rad noise
    c = Controller(table_pi, feedback="output")
    x0 = _hover_state()
    c.reset(x_hat0=x0 + np.array([0.5, 0.5, 0.5, 0, 0, 0.2, 0, 0, 0, 0, 0, 0]))
    xs = _fly(c, 800, lambda k: R0, x0, noise=np.array([0.02, 0.02, 0.02, 0.01]))
    assert np.max(np.abs(xs[:, 3:5])) < 0.8  # never close to flipping
    assert np.linalg.norm(xs[-1, :3] - R0[:3]) < 0.1
    assert np.linalg.norm(c.x_hat[:3] - xs[-1, :3]) < 0.1


def test_prediction_between_measurements(table_pi):
    c = Controller(table_pi, feedback="output")
    x0 = _hover_state()
    c.step(x0[[0, 1, 2, 5]], R0)
    for _ in range(9):  # 10 Hz measurements: the observer predicts in between
        c.step(None, R0)
    assert c.measurements == 1 and c.steps == 10
    assert np.allclose(c.x_hat, x0, atol=1e-9)  # hovering: the prediction stays put


def test_yaw_across_pi_and_many_turns(table_pi):
    """Wrapped telemetry yaw (+-pi) is unwrapped; the reference may be unwrapped by turns."""
    c = Controller(table_pi, feedback="output", scheduler="sector")
    x = _hover_state(psi=math.pi - 0.05)
    p = c.params
    for k in range(1500):  # reference yaw turns 0.3 rad/s through +-pi and past 2 pi
        psi_ref = math.pi - 0.05 + 0.003 * k
        y = x[[0, 1, 2, 5]].copy()
        y[3] = math.atan2(math.sin(y[3]), math.cos(y[3]))  # telemetry is wrapped
        u = c.step(y, np.array([0.0, 0.0, 2.0, psi_ref]))
        for _ in range(10):
            x = rk4_step(x, u, p, 0.001)
    assert x[5] > 2 * math.pi + 0.5  # the vehicle really turned, continuously
    assert abs(math.remainder(x[5] - psi_ref, 2 * math.pi)) < 0.05
    assert np.linalg.norm(x[:3] - [0, 0, 2]) < 0.05
    # and a reference given 6 turns ahead is the same target as 0 turns (shortest way)
    c2 = Controller(table_pi, feedback="state")
    u_a = c2.step(_hover_state(psi=0.1), np.array([0, 0, 2.0, 0.0]))
    c2.reset()
    u_b = c2.step(_hover_state(psi=0.1), np.array([0, 0, 2.0, 12 * math.pi]))
    assert np.allclose(u_a, u_b, atol=1e-9)


def test_saturation_and_anti_windup(table_pi):
    lim = Limits(0.0, 12.0, (2.0, 2.0, 1.0))
    c = Controller(table_pi, feedback="state", limits=lim)
    x = _hover_state(z=0.0)
    far = np.array([5.0, -5.0, 10.0, 1.0])
    p = c.params
    sig_peak = 0.0
    for k in range(300):
        u = c.step(x, far)
        assert lim.lower[0] <= u[0] <= lim.upper[0]
        assert np.all(np.abs(u[1:]) <= np.array(lim.u_ang_max) + 1e-12)
        sig_peak = max(sig_peak, float(np.max(np.abs(c.sigma))))
        for _ in range(10):
            x = rk4_step(x, u, p, 0.001)
    assert c.saturated.any()
    # without anti-windup sigma would have integrated the ~7 m error for 3 s (~20 m s)
    assert sig_peak < 5.0


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.floats(-1e4, 1e4), min_size=4, max_size=4),
       st.lists(st.floats(-1e4, 1e4), min_size=4, max_size=4),
       st.sampled_from(["fixed", "sector", "interp", "exact"]))
def test_property_finite_outputs_within_limits(table_pi, y, r, scheduler):
    c = Controller(table_pi, scheduler=scheduler)
    lo, hi = np.array(c.limits.lower), np.array(c.limits.upper)
    for k in range(3):
        try:
            u = c.step(np.array(y) + k, np.array(r))
        except ValueError as e:  # only a diverged prediction may refuse, never a crash
            assert "non-finite" in str(e)
            return
        assert np.all(np.isfinite(u)) and np.all(u >= lo) and np.all(u <= hi)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.integers(0, 3), st.sampled_from([np.nan, np.inf, -np.inf]))
def test_property_nan_anywhere_is_rejected_with_state_unchanged(table_pi, i, bad):
    c = Controller(table_pi)
    c.step(np.array([0.0, 0.0, 2.0, 0.0]), R0)
    before = c.x_hat.copy(), c.sigma.copy()
    y = np.array([0.0, 0.0, 2.0, 0.0])
    y[i] = bad
    with pytest.raises(ValueError):
        c.step(y, R0)
    assert np.array_equal(before[0], c.x_hat) and np.array_equal(before[1], c.sigma)


def test_full_reference_with_feedforward_input(table_pi):
    c = Controller(table_pi, feedback="state")
    x = _hover_state()
    r16 = np.concatenate([x, [c.params.g, 0, 0, 0]])
    assert np.allclose(c.step(x, r16), [c.params.g, 0, 0, 0], atol=1e-12)
    c.reset()
    r16[12 + 1] = 0.7  # a feedforward pitch acceleration passes straight through at zero error
    assert c.step(x, r16)[1] == pytest.approx(0.7)


def test_runtime_path_imports_neither_scipy_nor_control(table_pi, tmp_path):
    path = tmp_path / "t.npz"
    table_pi.save(path)
    code = (
        "import sys, numpy as np\n"
        "from gs_core import GainTable, Controller\n"
        f"t = GainTable.load({str(path)!r})\n"
        "c = Controller(t, feedback='output', scheduler='interp')\n"
        "u = c.step(np.array([0.0, 0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0, 0.0]))\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'control', 'threadpoolctl'))\n"
        "print('LOADED', bad, u.tolist())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "LOADED []" in out


@pytest.mark.parametrize("scheduler", ["sector", "switch", "interp", "exact"])
@pytest.mark.filterwarnings("ignore:overflow|invalid value:RuntimeWarning")
def test_a_late_refusal_leaves_the_schedule_untouched(table_pi, scheduler):
    """A huge but finite measurement passes the input checks, moves the yaw estimate into
    another sector, then makes the prediction overflow: the step is refused and the scheduler's
    sector, switch count and gains are as before (the message says 'state unchanged')."""
    c = Controller(table_pi, scheduler=scheduler, force=True)
    for k in range(20):
        c.step(np.array([0.0, 0.0, 2.0, 0.0]), R0)
    before = (c.sector, c.switches, c.psi_star, c.scheduler.K.copy(), c.scheduler.L.copy(),
              c.x_hat.copy(), c.sigma.copy())
    with pytest.raises(ValueError, match="state unchanged"):
        c.step(np.array([1.7e308, -1.7e308, 2.0, 2.5]), R0)
    after = (c.sector, c.switches, c.psi_star, c.scheduler.K, c.scheduler.L, c.x_hat, c.sigma)
    for a, b in zip(before, after):
        assert np.array_equal(a, b)
    # and the controller goes on exactly as one that never saw the refused sample
    twin = Controller(table_pi, scheduler=scheduler, force=True)
    for k in range(20):
        twin.step(np.array([0.0, 0.0, 2.0, 0.0]), R0)
    assert np.array_equal(c.step(np.array([0.0, 0.0, 2.0, 0.3]), R0),
                          twin.step(np.array([0.0, 0.0, 2.0, 0.3]), R0))
