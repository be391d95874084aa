"""sim.metrics.metrics_runs (the batched sweep's metrics): the metrics of several runs computed
together equal one sim.metrics.metrics call per run, dict for dict and key for key, for runs of
different lengths and outcomes (diverged runs, whose records are shorter; runs too short for a
tilt verdict), with and without the reference's tilt, across stack chunks, from the batch's
compact records and from full ones."""
from __future__ import annotations

import sys

import numpy as np
import pytest

from gs_core.controller import Controller
from gs_core.metrics import tracking_metrics
from gs_core.reference import make_scenario
from gs_core.spectrum import reference_tilt
from sim.batch import simulate_batch
from sim.closed_loop import simulate
from sim.metrics import metrics, metrics_runs
from sim.model_error import perturbed
from sim.plant import Plant

# (wind, model error, noise): survive, diverge at different times (one before a verdict is
# possible, one after), survive with a large wind
RUNS = [(None, {}, 0.02), ([0.8, -0.5, 0.2], {"mass": 0.2}, 0.03), ([30.0, 0.0, 0.0], {}, None),
        ([0.0, 4.0, 0.0], {"inertia": 1.5}, 0.01), ([6.0, 6.0, 0.0], {}, None),
        ([3.0, -2.0, 0.0], {"mass": -0.3}, 0.05)]
DURATION = 12.0


def _plant(table, wind, me, noise, seed):
    params, gain = perturbed(table.params, **me) if me else (table.params, None)
    on = None if noise is None else [noise] * 3 + [noise / 2]
    sn = None if noise is None else [noise] * 3 + [noise / 2] * 3 + [0.0] * 6
    return Plant(params, input_gain=gain, wind=wind, output_noise=on, state_noise=sn, seed=seed)


@pytest.fixture(scope="module", params=["output", "state"])
def batch(request, table_pi):
    ctl = Controller(table_pi, feedback=request.param, scheduler="sector")
    tr = make_scenario("lissajous")
    res = simulate_batch(ctl, tr, [_plant(table_pi, *r, seed=i) for i, r in enumerate(RUNS)],
                         duration=DURATION, full=False)
    return res, reference_tilt(tr, table_pi.params, res[0].dt, DURATION)


def _same(stacked, single):
    assert stacked == single
    assert [list(d) for d in stacked] == [list(d) for d in single]  # the key order too


def test_the_runs_differ_in_length_and_outcome(batch):
    res, _ = batch
    assert len({r.n for r in res}) >= 2 and any(r.diverged for r in res)
    assert any(not r.diverged for r in res)


@pytest.mark.parametrize("stack", [64, 2])
def test_metrics_of_runs_together_equal_one_call_per_run(batch, stack, monkeypatch):
    monkeypatch.setattr(sys.modules["sim.metrics"], "STACK", stack)
    res, ref = batch
    seeds = list(range(len(res)))
    extras = [{"run": i, "table_hash": "h"} for i in seeds]
    single = [metrics(r, seed=s, scenario="lissajous", reference_tilt=ref, **e)
              for r, s, e in zip(res, seeds, extras)]
    _same(metrics_runs(res, seeds=seeds, scenario="lissajous", reference_tilt=ref,
                       extras=extras), single)
    _same(metrics_runs(res), [metrics(r) for r in res])
    verdicts = {m["tilt_oscillation"]["oscillation"] for m in single}
    assert None in verdicts and len(verdicts) >= 2  # with and without a verdict


def test_runs_of_equal_length_are_stacked_and_still_equal(batch):
    """The same runs repeated: the groups of equal length hold several runs."""
    res, ref = batch
    runs = res + res[::-1]
    _same(metrics_runs(runs, reference_tilt=ref), [metrics(r, reference_tilt=ref) for r in runs])


def test_full_records_and_a_mix_of_record_widths(table_pi):
    ctl = Controller(table_pi, feedback="output", scheduler="sector")
    tr = make_scenario("lissajous")
    one = simulate(Controller(table_pi, feedback="output", scheduler="sector"), tr,
                   duration=10.0, plant=_plant(table_pi, *RUNS[1], seed=1))
    full = simulate_batch(ctl, tr, [_plant(table_pi, *r, seed=i) for i, r in enumerate(RUNS[:3])],
                          duration=10.0)
    compact = simulate_batch(ctl, tr, [_plant(table_pi, *RUNS[1], seed=1)], duration=10.0,
                             full=False)
    runs = [one, *full, *compact]
    _same(metrics_runs(runs), [metrics(r) for r in runs])


def test_tracking_metrics_of_a_stack_equal_one_call_per_run():
    rng = np.random.default_rng(5)
    pos, psi = rng.normal(size=(4, 301, 3)), rng.uniform(-7.0, 7.0, (4, 301))
    r, u = rng.normal(size=(4, 301, 4)), rng.normal(size=(4, 301, 4))
    stacked = tracking_metrics(pos, psi, r, u)
    assert stacked == [tracking_metrics(*a) for a in zip(pos, psi, r, u)]
    assert tracking_metrics(pos, psi, r[0], u) == [tracking_metrics(p, s, r[0], v)
                                                   for p, s, v in zip(pos, psi, u)]
    empty = tracking_metrics(np.zeros((2, 0, 3)), np.zeros((2, 0)), np.zeros((0, 4)), u[:2, :0])
    assert empty == [tracking_metrics(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 4)),
                                      np.zeros((0, 4)))] * 2


def test_an_error_is_the_one_of_the_first_run_that_raises(batch):
    res, _ = batch
    short = np.zeros((100, 2))
    with pytest.raises(ValueError) as one:
        metrics(res[0], reference_tilt=short)
    with pytest.raises(ValueError) as together:
        metrics_runs(res, reference_tilt=short)
    assert str(together.value) == str(one.value)


@pytest.mark.parametrize("stack", [1, 16, 1000])
def test_many_runs_in_stacks_of_any_size_equal_one_call_per_run(batch, stack, monkeypatch):
    """66 runs (the batch's six, eleven times: groups of 11 runs of each length), in stacks of
    1, of 16 (several chunks and a short last one) and all at once."""
    monkeypatch.setattr(sys.modules["sim.metrics"], "STACK", stack)
    res, ref = batch
    runs = [res[(i * 5) % len(res)] for i in range(11 * len(res))]
    single = [metrics(r, reference_tilt=ref) for r in runs]
    _same(metrics_runs(runs, reference_tilt=ref), single)
    assert {m["tilt_oscillation"]["oscillation"] for m in single} >= {None, False}


def test_the_saturated_fraction_is_the_mean_of_the_flags_bit_for_bit():
    from sim.metrics import _saturated_frac

    rng = np.random.default_rng(8)
    sat = rng.random((5, 2999, 4)) < [0.0, 0.1, 0.5, 1.0]
    assert np.array_equal(_saturated_frac(sat), np.mean(sat, axis=1))
