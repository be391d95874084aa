"""sim.batch: every batched run equals sim.closed_loop.simulate with the same inputs, array for
array (np.array_equal), over the scheduler, control, feedback and reference variants, noise,
wind, model error, an initial estimate error and divergence; each test twice, with the C RK4
(gs_cstep) and with numpy's (GSQ_CSTEP_DISABLE=1), for the batch and the scalar path alike.
The same for a batch of the C step backend (gs_cstep.CController) against simulate with it."""
from __future__ import annotations

import math

import numpy as np
import pytest

import gs_cstep
import sim.batch
from gs_core.config import Config
from gs_core.controller import Controller
from gs_core.design import build_table
from gs_core.reference import make_scenario
from sim.batch import batchable, simulate_batch
from sim.closed_loop import simulate
from sim.model_error import perturbed
from sim.plant import Plant

ARRAYS = ("t", "x", "x_hat", "r", "u", "sector", "psi_star", "saturated")
SCALARS = ("switches", "diverged", "reason", "t_end", "n_sectors", "psi_tol", "start")


@pytest.fixture(autouse=True, params=["c", "numpy"])
def rk4_backend(request, monkeypatch):
    """Every test with the C integrator (skipped where it is not built) and with numpy's."""
    if request.param == "numpy":
        monkeypatch.setenv(gs_cstep.DISABLE_ENV, "1")
        assert sim.batch.integrator() is sim.batch._bind_numpy
    else:
        monkeypatch.delenv(gs_cstep.DISABLE_ENV, raising=False)
        why = gs_cstep.available()
        if why:
            pytest.skip(f"C step: {why}")
        assert sim.batch.integrator() is not sim.batch._bind_numpy
    return request.param


@pytest.fixture(scope="module")
def tables():
    cfg = Config()
    return {"pi": build_table(cfg)[0],
            "p": build_table(cfg.replace(design={"control": "p"}))[0],
            "fine": build_table(cfg.replace(design={"psi_tol": math.radians(10)}),
                                sector_width=math.radians(5))[0]}


def _plants(table, runs):
    """One plant factory per run: (wind, model error, noise std or None, seed)."""
    out = []
    for wind, me, noise, seed in runs:
        def make(wind=wind, me=me, noise=noise, seed=seed):
            params, gain = perturbed(table.params, **me) if me else (table.params, None)
            on = None if noise is None else [noise] * 3 + [noise / 2]
            sn = None if noise is None else [noise] * 3 + [noise / 2] * 3 + [0.0] * 6
            return Plant(params, input_gain=gain, wind=wind, output_noise=on, state_noise=sn,
                         seed=seed)
        out.append(make)
    return out


RUNS = [(None, {}, None, 0), ([0.8, -0.5, 0.2], {}, 0.02, 1),
        (None, {"mass": 0.2, "drag": -0.5}, 0.03, 2), ([0.0, 0.4, 0.0], {"inertia": -0.3}, None, 3)]


def _c_controller(*a, **kw):
    """A gs_cstep.CController (the test is skipped where the C module is not built)."""
    why = gs_cstep._module_problem()
    if why:
        pytest.skip(f"C step: {why}")
    return gs_cstep.CController(*a, **kw)


def _same(table, sched, feedback, trajectory, duration, runs, *, feedforward=False,
          errors=None, force=False, make=Controller):
    """The batch of ``make``'s controller (Controller: the numpy core; _c_controller: the C
    step) equals simulate with ``make``'s controller, run by run."""
    ctl = make(table, feedback=feedback, scheduler=sched, force=force)
    makers = _plants(table, runs)
    batch = simulate_batch(ctl, trajectory, [m() for m in makers], duration=duration,
                           feedforward=feedforward, x_hat0_errors=errors)
    for i, m in enumerate(makers):
        one = simulate(make(table, feedback=feedback, scheduler=sched, force=force),
                       trajectory, duration=duration, plant=m(), feedforward=feedforward,
                       x_hat0_error=None if errors is None else errors[i])
        b = batch[i]
        assert b.extra["core"] == ("c" if make is _c_controller else "numpy")
        for f in ARRAYS:
            assert np.array_equal(getattr(one, f), getattr(b, f)), (i, f)
        for f in SCALARS:
            assert getattr(one, f) == getattr(b, f), (i, f)
    return batch


@pytest.mark.parametrize("control, sched, feedback, ff", [
    ("pi", "sector", "output", False), ("pi", "interp", "state", True),
    ("pi", "exact", "output", True), ("p", "fixed", "state", False),
    ("p", "sector", "output", True), ("p", "exact", "state", False),
])
def test_batch_equals_simulate_per_run(tables, control, sched, feedback, ff):
    _same(tables[control], sched, feedback, make_scenario("lissajous"), 0.8, RUNS,
          feedforward=ff)


def test_batch_equals_simulate_with_an_initial_estimate_error_and_the_switch_rule(tables):
    errs = [np.array([0.5, 0.5, 0.5, 0, 0, 0.2] + [0.0] * 6) * (i + 1) for i in range(4)]
    b = _same(tables["fine"], "switch", "output", make_scenario("circle-tangent"), 2.0, RUNS,
              errors=errs)
    assert max(r.switches for r in b) > 0  # the rule switched


@pytest.mark.parametrize("feedback", ["output", "state"])
def test_the_noise_drawn_in_blocks_of_any_size_is_the_per_step_stream(tables, feedback,
                                                                      monkeypatch):
    """A block of 37 steps (the default is longer than these runs) crosses block boundaries at
    steps that do not divide the run."""
    monkeypatch.setattr(sim.batch, "_NOISE_BLOCK", 37)
    _same(tables["pi"], "sector", feedback, make_scenario("lissajous"), 1.5, RUNS)


def test_batch_equals_simulate_when_runs_diverge_at_different_times(tables):
    runs = [(None, {}, 0.02, 0), ([30.0, 0.0, 0.0], {}, None, 1),
            ([0.0, 8.0, -20.0], {"inertia": 3.0}, None, 2),
            (None, {"inertia": -0.9, "drag": 5.0}, None, 3)]
    b = _same(tables["pi"], "sector", "output", make_scenario("lissajous"), 5.0, runs)
    assert [r.diverged for r in b] == [False, True, True, True]
    assert len({r.n for r in b}) == 4
    assert "tilt" in b[1].reason and "position error" in b[2].reason


@pytest.mark.parametrize("control, sched, feedback, ff", [
    ("pi", "sector", "output", False), ("pi", "sector", "state", True),
    ("p", "fixed", "output", True), ("p", "sector", "state", False),
])
def test_the_c_step_batch_equals_simulate_with_the_c_step_per_run(tables, control, sched,
                                                                   feedback, ff):
    """A batch of a CController: every run bit for bit the one ``gsq simulate --step-backend c``
    flies (the same gs_step per run)."""
    _same(tables[control], sched, feedback, make_scenario("lissajous"), 0.8, RUNS,
          feedforward=ff, make=_c_controller)


def test_the_c_step_batch_with_an_initial_estimate_error_and_diverging_runs(tables):
    errs = [np.array([0.5, 0.5, 0.5, 0, 0, 0.2] + [0.0] * 6) * (i + 1) for i in range(4)]
    b = _same(tables["fine"], "sector", "output", make_scenario("circle-tangent"), 2.0, RUNS,
              errors=errs, make=_c_controller)
    assert max(r.switches for r in b) > 0
    runs = [(None, {}, 0.02, 0), ([30.0, 0.0, 0.0], {}, None, 1),
            ([0.0, 8.0, -20.0], {"inertia": 3.0}, None, 2),
            (None, {"inertia": -0.9, "drag": 5.0}, None, 3)]
    b = _same(tables["pi"], "sector", "output", make_scenario("lissajous"), 5.0, runs,
              make=_c_controller)
    assert [r.diverged for r in b] == [False, True, True, True]
    assert len({r.n for r in b}) == 4


def test_compact_records_keep_what_the_metrics_read(tables):
    from sim.metrics import metrics

    t = tables["pi"]
    ctl = Controller(t, feedback="output", scheduler="sector")
    makers = _plants(t, RUNS[:2])
    tr = make_scenario("lissajous")
    full = simulate_batch(ctl, tr, [m() for m in makers], duration=3.5)
    compact = simulate_batch(ctl, tr, [m() for m in makers], duration=3.5, full=False)
    for a, b in zip(full, compact):
        assert b.x.shape == (a.n, 6)
        ma, mb = metrics(a), metrics(b)
        for d in (ma, mb):
            d.pop("wall_s")
            d.pop("realtime_factor")
        assert ma == mb and ma["observer_err_at_3s"] is not None


def test_what_cannot_be_batched_is_refused_with_the_reason(tables):
    from gs_core.config import Limits
    from gs_core.vehicle_profile import resolve_profile
    from sim.inner_loop import InnerLoopPlant

    t = tables["pi"]
    ctl = Controller(t, feedback="output", scheduler="sector")
    inner = InnerLoopPlant(t.params, resolve_profile("arducopter-sitl"), measure_attitude=False)
    assert "inner loop" in batchable(ctl, inner)
    assert "actuator limits" in batchable(ctl, Plant(t.params, limits=Limits()))
    assert batchable(ctl, Plant(t.params)) == ""
    with pytest.raises(ValueError, match="cannot batch"):
        simulate_batch(ctl, make_scenario("hover"), [Plant(t.params), inner], duration=0.1)
    with pytest.raises(ValueError, match="different rates"):
        simulate_batch(ctl, make_scenario("hover"), [Plant(t.params), Plant(t.params, rate=500)],
                       duration=0.1)
    assert simulate_batch(ctl, make_scenario("hover"), [], duration=0.1) == []
