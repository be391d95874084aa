"""gs_core.loop: the one control loop's decisions, each one that could go wrong."""
import math

import numpy as np
import pytest

from gs_core.controller import Controller
from gs_core.loop import ControlLoop, LoopBounds

R = np.array([0.0, 0.0, 2.0, 0.0])
Y = np.array([0.0, 0.0, 2.0, 0.0])


def _loop(table, **kw):
    return ControlLoop(Controller(table), LoopBounds(stale_timeout=0.05, **kw))


def test_waiting_step_predict_stale_in_order(table_pi):
    lp = _loop(table_pi)
    assert lp.tick(0.0, R).kind == "waiting"
    assert lp.offer(Y, 0.0)
    t = lp.tick(0.0, R)
    assert t.kind == "step" and t.ok and np.array_equal(t.y, Y) and t.u.shape == (4,)
    kinds = [lp.tick(0.01 * k, R).kind for k in range(1, 8)]
    assert kinds[:5] == ["predict"] * 5 and kinds[5] == "stale"  # age 0.06 s > 0.05 s
    assert not lp.ctl.initialised  # stale resets: the next sample initialises a fresh estimate
    assert lp.counts["stale"] == 1 and lp.counts["step"] == 1


def test_refused_step_resets_and_changes_nothing_before(table_pi):
    lp = _loop(table_pi)
    lp.offer(Y, 0.0)
    lp.tick(0.0, R)
    lp.offer(np.array([1.7e308, -1.7e308, 2.0, 2.5]), 0.01)
    with np.errstate(all="ignore"):
        t = lp.tick(0.01, R)
    assert t.kind == "refused" and not t.ok and "state unchanged" in t.reason
    assert not lp.ctl.initialised and lp.counts["refused"] == 1


def test_diverged_on_tracking_error_and_tilt(table_pi):
    lp = _loop(table_pi, max_track_error=1.0)
    lp.offer(np.array([5.0, 0.0, 2.0, 0.0]), 0.0)
    t = lp.tick(0.0, R)
    assert t.kind == "diverged" and "tracking error 5.00 m" in t.reason and t.u is not None
    lp = _loop(table_pi, max_tilt=math.radians(10))
    x0 = np.zeros(12)
    x0[2], x0[3] = 2.0, math.radians(30)
    lp.reset(x0)
    lp.offer(Y, 0.0)  # corrects position and yaw; the estimated pitch stays
    t = lp.tick(0.0, R)
    assert t.kind == "diverged" and "tilt" in t.reason


def test_old_and_non_finite_times_are_dropped(table_pi):
    lp = _loop(table_pi)
    assert lp.offer(Y, 1.0) and not lp.offer(Y, 1.0) and not lp.offer(Y, 0.5)
    assert not lp.offer(Y, math.nan)
    assert lp.counts["dropped: not newer than the last sample"] == 2
    assert lp.counts["dropped: non-finite time"] == 1


def test_due_steps_on_arrival_and_predicts_after_the_grace(table_pi):
    dt = table_pi.dt
    lp = ControlLoop(Controller(table_pi), grace=0.5)
    assert not lp.due(0.0)
    lp.offer(Y, 0.0)
    assert lp.due(0.0) and lp.slot(0.0) == 0.0
    lp.tick(0.0, R)
    assert lp.next_t == pytest.approx(dt)
    assert not lp.due(0.3 * dt)            # no sample, before the slot
    assert not lp.due(1.4 * dt)            # no sample, within the grace
    assert lp.due(1.5 * dt)                # predict half a period late
    lp.offer(Y, 0.6 * dt)                  # a sample half a period before the slot: due at once
    assert lp.due(0.6 * dt) and lp.slot(0.6 * dt) == pytest.approx(dt)
    lp.tick(0.6 * dt, R)
    assert lp.next_t == pytest.approx(2 * dt)  # the grid keeps its phase
    # on the vehicle's clock (grace 0) the slot's time having come is enough
    ev = ControlLoop(Controller(table_pi), grace=0.0)
    ev.offer(Y, 0.0)
    ev.tick(0.0, R)
    assert not ev.due(dt - 1e-6) and ev.due(dt)


def test_a_caller_far_behind_is_resynchronised(table_pi):
    dt = table_pi.dt
    lp = ControlLoop(Controller(table_pi), LoopBounds(stale_timeout=1.0))
    lp.offer(Y, 0.0)
    lp.tick(0.0, R)
    assert lp.slot(0.3) == 0.3  # 30 periods late: the grid restarts at now
    assert lp.tick(0.3, R).kind == "predict" and lp.counts["resync"] == 1
    assert lp.next_t == pytest.approx(0.3 + dt)


@pytest.mark.parametrize("kw", [{"stale_timeout": 0}, {"max_tilt": -1.0}, {"max_track_error": math.nan}])
def test_bad_bounds_are_refused(kw):
    with pytest.raises(ValueError, match="loop bound"):
        LoopBounds(**kw)
