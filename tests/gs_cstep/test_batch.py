"""gs_cstep.batch.StepBatch: n controllers stepped by one C call, each run bit for bit what
CController.step gives it alone (refusals included, with the controller's own message);
bad arguments are ValueErrors."""
from __future__ import annotations

import numpy as np
import pytest

gs_cstep = pytest.importorskip("gs_cstep")
WHY = gs_cstep._module_problem()
if WHY:
    pytest.skip(f"C step backend unavailable: {WHY}", allow_module_level=True)
from gs_cstep import CController  # noqa: E402
from gs_cstep.batch import StepBatch  # noqa: E402


def _measurements(rng, n_steps, n, ny):
    y = rng.normal(0.0, 0.3, size=(n_steps, n, ny))
    y[:, :, ny - 1 if ny == 4 else 5] += np.linspace(0.0, 9.0, n_steps)[:, None]  # yaw turns
    return y


@pytest.mark.parametrize("feedback, scheduler, r_len", [
    ("output", "sector", 4), ("state", "sector", 16), ("output", "fixed", 16)])
def test_each_run_equals_its_own_controller(table_pi, feedback, scheduler, r_len):
    n, n_steps = 5, 60
    proto = CController(table_pi, feedback=feedback, scheduler=scheduler)
    ny = 4 if feedback == "output" else 12
    rng = np.random.default_rng(3)
    Y = _measurements(rng, n_steps, n, ny)
    Rs = rng.normal(0.0, 0.5, size=(n_steps, r_len))
    if r_len == 16:
        Rs[:, 12] += table_pi.params.g
    x0 = rng.normal(0.0, 0.1, size=(n, 12))
    starts = (None, x0) if feedback == "output" else (None,)
    for x_hat0 in starts:
        batch = StepBatch(proto, n, x_hat0)
        ones = [CController(table_pi, feedback=feedback, scheduler=scheduler) for _ in range(n)]
        for k, c in enumerate(ones):
            c.reset(None if x_hat0 is None else x_hat0[k])
        active = np.ones(n, dtype=bool)
        for s in range(n_steps):
            active[s % n] = s % 7 != 0  # now and then a run skips a step
            u, rc = batch.step(Y[s], Rs[s], active)
            assert not rc.any()
            for k, c in enumerate(ones):
                if active[k]:
                    assert np.array_equal(c.step(Y[s, k], Rs[s]), u[k])
                assert np.array_equal(c.x_hat, batch.x_hat[k])
                assert np.array_equal(c.saturated, batch.saturated[k])
                assert c.sector == batch.sector[k]
                assert np.array_equal(c.psi_star, batch.psi_star[k], equal_nan=True)
            active[:] = True
        assert batch.switches().tolist() == [c.switches for c in ones]


def test_a_refused_step_leaves_the_run_as_it_was_with_the_controllers_message(table_pi):
    proto = CController(table_pi)
    batch = StepBatch(proto, 3)
    y = np.zeros((3, 4))
    r = np.zeros(4)
    batch.step(y, r, np.ones(3, dtype=bool))
    before = batch.x_hat.copy()
    bad = y.copy()
    bad[1, 0] = np.inf
    _, rc = batch.step(bad, r, np.ones(3, dtype=bool))
    assert rc[0] == 0 and rc[2] == 0 and rc[1] != 0
    assert np.array_equal(batch.x_hat[1], before[1])
    one = CController(table_pi)
    one.step(y[1], r)
    with pytest.raises(ValueError) as e:
        one.step(bad[1], r)
    assert batch.message(rc[1], bad[1], r) == str(e.value)


def test_bad_arguments_are_value_errors(table_pi):
    from gs_core.controller import Controller

    proto = CController(table_pi)
    with pytest.raises(ValueError, match="CController"):
        StepBatch(Controller(table_pi), 2)
    with pytest.raises(ValueError, match="n must be"):
        StepBatch(proto, 0)
    with pytest.raises(ValueError, match="x_hat0"):
        StepBatch(proto, 2, np.zeros((3, 12)))
    b = StepBatch(proto, 2)
    on = np.ones(2, dtype=bool)
    with pytest.raises(ValueError, match="r must"):
        b.step(np.zeros((2, 4)), np.zeros(5), on)
    with pytest.raises(ValueError, match="y must"):
        b.step(np.zeros((2, 12)), np.zeros(4), on)
    with pytest.raises(ValueError, match="active must"):
        b.step(np.zeros((2, 4)), np.zeros(4), np.ones(3, dtype=bool))
