"""The plant's RK4 in C (gs_cstep.plant.rk4_steps) against gs_core.model.rk4_step: the same
bits, with and without wind; sim.plant.Plant integrates with it where built. Its batch
(rk4_steps_batch) against rk4_steps run by run and against sim.batch's numpy RK4."""
from __future__ import annotations

import math

import numpy as np
import pytest

import gs_cstep
from gs_core.model import rk4_step
from gs_core.params import Params
from gs_cstep.plant import batch_integrator, integrator, rk4_steps, rk4_steps_batch
from sim.plant import Plant

#: why the C step cannot run here (no compiler or cffi, GSQ_CSTEP_DISABLE): the tests skip; a
#: stale build is no reason to skip (the tests then fail on it)
WHY = "" if gs_cstep.available().startswith("the compiled C step is stale") else gs_cstep.available()
pytestmark = pytest.mark.skipif(bool(WHY), reason=f"C step: {WHY}")


@pytest.mark.parametrize("wind", [None, np.array([0.3, -0.2, 0.05])])
def test_bit_identical_to_the_python_rk4(wind):
    p = Params()
    rng = np.random.default_rng(4)
    for _ in range(50):
        x = rng.normal(0.0, 1.0, 12) * [5, 5, 5, 0.5, 0.5, 4, 2, 2, 2, 1, 1, 1]
        u = np.array([9.81, 0, 0, 0]) + rng.normal(0.0, 3.0, 4)
        ref = x
        for _ in range(10):
            ref = rk4_step(ref, u, p, 0.001, wind)
        out = rk4_steps(x, u, p, 0.001, 10, wind)
        assert np.array_equal(out, ref) and out is not x


def test_errors_and_nan():
    p = Params()
    with pytest.raises(ValueError, match=r"x must have shape \(12,\)"):
        rk4_steps(np.zeros(11), np.zeros(4), p, 0.001, 1)
    with pytest.raises(ValueError, match="n must be a whole number"):
        rk4_steps(np.zeros(12), np.zeros(4), p, 0.001, -1)
    with pytest.raises(ValueError, match=r"w must have shape \(3,\)"):
        rk4_steps(np.zeros(12), np.zeros(4), p, 0.001, 1, np.zeros(2))
    x = np.zeros(12)
    x[3] = math.inf
    assert np.isnan(rk4_steps(x, np.zeros(4), p, 0.001, 3)[:3]).all()  # no exception


def test_plant_uses_it_and_gives_the_same_state(monkeypatch):
    assert integrator() is rk4_steps
    runs = []
    for disable in ("0", "1"):
        monkeypatch.setenv(gs_cstep.DISABLE_ENV, disable)
        plant = Plant(wind=(0.2, 0.1, 0.0), x0=np.r_[0, 0, 1, 0.1, -0.1, 3.0, 0, 0, 0, 0, 0, 0])
        for k in range(100):
            plant.advance([9.9, 0.5 * math.sin(k), -0.3, 0.1], 0.01)
        runs.append(plant.x)
    assert integrator() is None
    assert np.array_equal(runs[0], runs[1])


def _runs(n_runs, seed=5):
    """States, inputs, per-run Params and winds of ``n_runs`` random runs."""
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 1.0, (n_runs, 12)) * [5, 5, 5, 0.5, 0.5, 4, 2, 2, 2, 1, 1, 1]
    u = np.array([9.81, 0, 0, 0]) + rng.normal(0.0, 3.0, (n_runs, 4))
    ps = [Params(g=9.8 + 0.1 * r, m=2.0 * (1 + 0.2 * r), I1=1.25 * (1 - 0.1 * r))
          for r in range(n_runs)]
    w = rng.normal(0.0, 0.5, (n_runs, 3))
    return x, u, ps, w


@pytest.mark.parametrize("wind", [False, True])
def test_batch_is_rk4_steps_run_by_run(wind):
    x, u, ps, w = _runs(7)
    x[2, 3] = math.inf   # a diverged run stays its own: NaN there, the others untouched
    x[4, 6] = math.nan
    g = np.array([p.g for p in ps])
    drag = np.array([p.drag for p in ps])
    x_in = x.copy()
    out = rk4_steps_batch(x, u, g, drag, 0.001, 10, w if wind else None)
    assert out.shape == (7, 12) and out is not x and np.array_equal(x, x_in, equal_nan=True)
    for r, p in enumerate(ps):
        one = rk4_steps(x[r], u[r], p, 0.001, 10, w[r] if wind else None)
        assert np.array_equal(out[r], one, equal_nan=True), r
    assert np.isnan(out[2]).any() and np.isnan(out[4]).any()
    assert np.isfinite(np.delete(out, [2, 4], axis=0)).all()
    # one g and drag shared by all runs; n = 0; no runs
    shared = rk4_steps_batch(x, u, ps[0].g, ps[0].drag, 0.001, 3)
    for r in range(7):
        assert np.array_equal(shared[r], rk4_steps(x[r], u[r], ps[0], 0.001, 3), equal_nan=True)
    assert np.array_equal(rk4_steps_batch(x, u, g, drag, 0.001, 0), x, equal_nan=True)
    assert rk4_steps_batch(np.zeros((0, 12)), np.zeros((0, 4)), 9.8, ps[0].drag, 0.001,
                           2).shape == (0, 12)


def test_batch_is_the_numpy_batch_rk4_of_sim_batch():
    from sim.batch import _bind_numpy, _binder_c

    x, u, ps, w = _runs(9, seed=6)
    g = np.array([p.g for p in ps])
    d = np.array([p.drag for p in ps]).T.copy()
    bind_c = _binder_c(rk4_steps_batch)
    with np.errstate(all="ignore"):
        for data, h, k in (((d, g, w.T.copy()), 0.001, 10),
                           ((np.array(ps[0].drag)[:, None], 9.8, None), 0.01, 1)):
            a = _bind_numpy(*data, 9)(x.T.copy(), u.T.copy(), h, k)
            b = bind_c(*data, 9)(x.T.copy(), u.T.copy(), h, k)
            assert a.shape == b.shape == (12, 9) and np.array_equal(a, b)
            # bound once, stepped again from the result: the same as k more steps at once
            step = bind_c(*data, 9)
            assert np.array_equal(step(step(x.T.copy(), u.T.copy(), h, 1), u.T.copy(), h, 1),
                                  _bind_numpy(*data, 9)(x.T.copy(), u.T.copy(), h, 2))


def test_batch_errors():
    p = Params()
    x, u = np.zeros((3, 12)), np.zeros((3, 4))
    with pytest.raises(ValueError, match=r"x must have shape \(N, 12\)"):
        rk4_steps_batch(np.zeros(12), u, p.g, p.drag, 0.001, 1)
    with pytest.raises(ValueError, match=r"x must have shape \(N, 12\)"):
        rk4_steps_batch(np.zeros((3, 11)), u, p.g, p.drag, 0.001, 1)
    with pytest.raises(ValueError, match=r"u must have shape \(3, 4\)"):
        rk4_steps_batch(x, np.zeros((2, 4)), p.g, p.drag, 0.001, 1)
    with pytest.raises(ValueError, match=r"u must have shape \(3, 4\)"):
        rk4_steps_batch(x, np.zeros((4, 3)), p.g, p.drag, 0.001, 1)
    with pytest.raises(ValueError, match=r"g must broadcast to shape \(3,\)"):
        rk4_steps_batch(x, u, np.full(2, 9.8), p.drag, 0.001, 1)
    with pytest.raises(ValueError, match=r"drag must broadcast to shape \(3, 6\)"):
        rk4_steps_batch(x, u, p.g, np.zeros(5), 0.001, 1)
    with pytest.raises(ValueError, match=r"drag must broadcast to shape \(3, 6\)"):
        rk4_steps_batch(x, u, p.g, np.zeros((2, 6)), 0.001, 1)
    with pytest.raises(ValueError, match=r"w must have shape \(3, 3\)"):
        rk4_steps_batch(x, u, p.g, p.drag, 0.001, 1, np.zeros(3))
    with pytest.raises(ValueError, match="n must be a whole number"):
        rk4_steps_batch(x, u, p.g, p.drag, 0.001, -1)
    with pytest.raises(ValueError, match="n must be a whole number"):
        rk4_steps_batch(x, u, p.g, p.drag, 0.001, 1.5)


def test_batch_integrator_follows_the_switch(monkeypatch):
    assert batch_integrator() is rk4_steps_batch
    monkeypatch.setenv(gs_cstep.DISABLE_ENV, "1")
    assert batch_integrator() is None
