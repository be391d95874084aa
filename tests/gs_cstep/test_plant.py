"""The plant's RK4 in C (gs_cstep.plant.rk4_steps) against gs_core.model.rk4_step: the same
bits, with and without wind; sim.plant.Plant integrates with it where built."""
from __future__ import annotations

import math

import numpy as np
import pytest

import gs_cstep
from gs_core.model import rk4_step
from gs_core.params import Params
from gs_cstep.plant import integrator, rk4_steps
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
