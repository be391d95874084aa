"""Replay engine (mavbridge.replay): the timing rule, setpoints, outputs, the shared real logs."""
from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from gs_core.controller import Controller
from mavbridge.logs import Targets, read_log
from mavbridge.replay import (CSV_COLUMNS, OutputWriter, ReplayEngine, Steps, attitude_setpoints,
                              compare_targets, format_csv_rows, replay, write_csv,
                              write_setpoint_tlog)
from mavbridge.setpoint import SetpointMapping, attitude_setpoint
from tools.synthlog import Faults, write_synthetic_tlog

DT = 10_000  # us, the default table's dt
REAL = ("arducopter-stabilize.tlog", "arducopter-stabilize.bin", "arduplane-quadplane.tlog",
        "px4-quad-sample.ulg")


class _Stream:
    def __init__(self, t_us, values, name):
        self.t_us = np.asarray(t_us, dtype=np.int64)
        setattr(self, name, np.asarray(values, dtype=float))


def _streams(seed: int = 0, n: int = 400):
    """Irregular position and yaw samples near hover, with bunching and two gaps."""
    rng = np.random.default_rng(seed)
    dtp = rng.exponential(15_000, n).astype(np.int64) + 1
    dtp[n // 4] = 700_000       # a gap longer than the stale timeout
    dtp[n // 2] = 3_000_000     # a long one
    dtp[n // 8:n // 8 + 10] = 2_000  # several samples per control period
    tp = 5_000_000 + np.cumsum(dtp)
    pos = np.column_stack([0.05 * np.sin(np.arange(n) / 20), 0.03 * np.cos(np.arange(n) / 17),
                           2.0 + 0.02 * np.sin(np.arange(n) / 9)])
    ty = 4_990_000 + np.cumsum(rng.integers(5_000, 25_000, 3 * n))
    psi = 0.1 * np.sin(np.arange(3 * n) / 30)
    return _Stream(tp, pos, "pos"), _Stream(ty, psi, "psi")


def _oracle(ctl, position, yaw, r, stale_us: int = 500_000):
    """The timing rule of mavbridge.replay, written out naively instant by instant."""
    ctl.reset()
    tp, ty = position.t_us, yaw.t_us
    a = int(tp[0])
    # up to the instant that uses the last position, and every instant before the last yaw
    g_end = max(a + -(-(int(tp[-1]) - a) // DT) * DT, a + (int(ty[-1]) - 1 - a) // DT * DT)
    live = False
    out = []
    for g in range(a, g_end + 1, DT):
        new = np.nonzero((tp > g - DT) & (tp <= g))[0] if g > a else np.array([0])
        older = np.nonzero(tp <= g)[0]
        t_last = int(tp[older[-1]])
        if new.size:
            j = np.searchsorted(ty, g, side="right") - 1
            if j < 0:
                continue
            i = int(new[-1])
            y = [*position.pos[i], yaw.psi[j]]
            out.append((g, i, ctl.step(y, r)))
            live = True
        elif live and g - t_last <= stale_us:
            out.append((g, -1, ctl.step(None, r)))
        elif live:
            ctl.reset()
            live = False
    return out


# --------------------------------------------------------------------------- the rule
def test_engine_follows_the_timing_rule(table_pi):
    position, yaw = _streams()
    r = np.array([0.0, 0.0, 2.0, 0.0])
    ref = _oracle(Controller(table_pi), position, yaw, r)
    steps, stats = replay(Controller(table_pi), position, yaw, r)
    assert len(steps) == len(ref)
    np.testing.assert_array_equal(steps.t_us, [g for g, _, _ in ref])
    np.testing.assert_array_equal(steps.sample, [i for _, i, _ in ref])
    np.testing.assert_array_equal(steps.u, np.array([u for _, _, u in ref]))  # bit for bit
    # two gaps, and the yaw stream outlasts the positions: stale at the end
    assert stats["gaps"] == 2 and stats["stale_at_end"] and stats["resets"] == 3
    assert stats["samples_superseded"] > 0
    assert stats["samples_used"] + stats["samples_superseded"] == len(position.t_us)
    assert stats["samples_used"] == int(steps.new_meas.sum())
    assert np.all((steps.t_us - steps.t_us[0]) % DT == 0)


def test_push_feed_and_chunks_agree(table_pi):
    position, yaw = _streams(1)
    r = np.array([0.0, 0.0, 2.0, 0.0])
    whole, st = replay(Controller(table_pi), position, yaw, r)
    chunked, st2 = replay(Controller(table_pi), position, yaw, r, chunk=7)
    eng = ReplayEngine(Controller(table_pi), r)
    events = sorted([(t, 0, k) for k, t in enumerate(yaw.t_us.tolist())]
                    + [(t, 1, k) for k, t in enumerate(position.t_us.tolist())])
    for t, kind, k in events:
        if kind == 0:
            eng.add_yaw(t, float(yaw.psi[k]))
        else:
            eng.add_position(t, position.pos[k].tolist())
    pushed = Steps.concat([eng.take(), eng.finish()])
    for other in (chunked, pushed):
        for name in ("t_us", "sample", "u", "x_hat", "q", "thrust", "meas", "sigma"):
            np.testing.assert_array_equal(getattr(whole, name), getattr(other, name))
    st.pop("anchor_us"), st2.pop("anchor_us")
    assert st == st2 == eng.stats()


def test_sample_consumed_at_the_next_grid_instant(table_pi):
    eng = ReplayEngine(Controller(table_pi), [0, 0, 2, 0])
    eng.add_yaw(0, 0.0)
    eng.add_position(1_000, [0.0, 0.0, 2.0])        # anchor: grid 1000, 11000, 21000...
    eng.add_yaw(5_000, 0.3)                          # before the step at 11000: used there
    eng.add_position(7_000, [0.1, 0.0, 2.0])         # superseded by the next (same period)
    eng.add_position(9_000, [0.2, 0.0, 2.0])
    eng.add_yaw(11_500, 0.6)                         # after 11000: not used by that step
    eng.add_position(30_000, [0.3, 0.0, 2.0])        # steps 21000 (predict) then 31000
    s = Steps.concat([eng.take(), eng.finish()])
    np.testing.assert_array_equal(s.t_us, [1_000, 11_000, 21_000, 31_000])
    np.testing.assert_array_equal(s.new_meas, [True, True, False, True])
    np.testing.assert_array_equal(s.sample, [0, 2, -1, 3])
    np.testing.assert_allclose(s.meas[1], [0.2, 0.0, 2.0, 0.3])
    np.testing.assert_allclose(s.meas[3], [0.3, 0.0, 2.0, 0.6])
    assert eng.superseded == 1


def test_stale_gap_resets_and_restarts(table_pi):
    ctl = Controller(table_pi)
    eng = ReplayEngine(ctl, [0, 0, 2, 0], stale_timeout=0.5)
    eng.add_yaw(0, 0.0)
    for k in range(10):
        eng.add_position(k * 20_000, [0.0, 0.0, 2.0])
    eng.add_position(10_000_000, [3.0, 4.0, 5.0])   # 9.8 s later
    s = Steps.concat([eng.take(), eng.finish()])
    last = 9 * 20_000
    before = s.t_us[s.t_us < 10_000_000]
    assert before[-1] == last + 500_000              # predicted up to the stale timeout
    assert s.t_us[-1] == 10_000_000                  # restarts at the next grid instant
    # re-initialised from the measurement, not predicted from the old estimate
    np.testing.assert_allclose(s.meas[-1][:3], [3, 4, 5])
    assert abs(s.x_hat[-1][0] - 3.0) < 0.05 and abs(s.x_hat[-1][2] - 5.0) < 0.05
    st = eng.stats()
    assert st["gaps"] == 1 and math.isclose(st["gap_longest_s"], 10.0 - 0.18)


def test_huge_gap_costs_nothing(table_pi):
    eng = ReplayEngine(Controller(table_pi), [0, 0, 2, 0])
    eng.add_yaw(0, 0.0)
    eng.add_position(0, [0.0, 0.0, 2.0])
    eng.add_position(10**13, [0.0, 0.0, 2.0])      # four months later
    s = Steps.concat([eng.take(), eng.finish()])
    assert len(s) == 52 and eng.stats()["gaps"] == 1


def test_no_yaw_yet_and_bad_samples(table_pi):
    eng = ReplayEngine(Controller(table_pi))
    eng.add_position(0, [0.0, 0.0, 2.0])            # used at 0: no yaw yet, dropped
    eng.add_position(10_000, [float("nan"), 0.0, 2.0])
    eng.add_position(5_000, [0.0, 0.0, 2.0])        # used at 10000: still no yaw
    eng.add_position(3_000, [0.0, 0.0, 2.0])        # before the previous one
    eng.add_yaw(15_000, 0.0)
    eng.add_yaw(15_000, 0.1)
    eng.add_yaw(16_000, float("inf"))
    eng.add_position(25_000, [0.0, 0.0, 2.0])       # the first step: at 30000
    s = Steps.concat([eng.take(), eng.finish()])
    d = eng.stats()["samples_dropped"]
    assert d == {"position: no yaw yet": 2, "position: non-finite": 1,
                 "position: not after the previous one": 1, "yaw: non-finite": 1,
                 "yaw: not after the previous one": 1}
    assert s.new_meas.tolist() == [True] and s.t_us.tolist() == [30_000]


def test_refused_step_resets(table_pi):
    class Flaky(Controller):
        calls = 0

        def step(self, y, r):
            Flaky.calls += 1
            if Flaky.calls == 5:
                raise ValueError("observer prediction is non-finite (diverged); state unchanged")
            return super().step(y, r)

    eng = ReplayEngine(Flaky(table_pi), [0, 0, 2, 0])
    eng.add_yaw(0, 0.0)
    for k in range(20):
        eng.add_position(k * 30_000, [0.0, 0.0, 2.0])
    s = Steps.concat([eng.take(), eng.finish()])
    st = eng.stats()
    assert st["refused_steps"] == {"observer prediction is non-finite (diverged)": 1}
    assert st["resets"] == 1 and np.isfinite(s.u).all()
    # after the refusal the controller waits for the next sample (no prediction steps)
    assert s.new_meas[np.searchsorted(s.t_us, 120_000)]


def test_hold_and_callable_reference(table_pi):
    position, yaw = _streams(2, 50)
    steps, _ = replay(Controller(table_pi), position, yaw)  # hold the first used sample
    i = steps.sample[0]
    j = np.searchsorted(yaw.t_us, steps.t_us[0], side="right") - 1
    np.testing.assert_array_equal(steps.ref, np.tile([*position.pos[i], yaw.psi[j]], (len(steps), 1)))
    seen = []

    def ref(t):
        seen.append(t)
        return np.array([t, 0.0, 2.0, 0.0])

    steps, st = replay(Controller(table_pi), position, yaw, ref)
    anchor = st["anchor_us"]
    assert anchor == position.t_us[0]  # t = 0 at the first position sample (the grid anchor)
    assert seen[0] == (steps.t_us[0] - anchor) * 1e-6 and np.allclose(np.diff(seen[:5]), 0.01)
    np.testing.assert_allclose(steps.ref[:, 0], (steps.t_us - anchor) * 1e-6)


def test_engine_rejects_bad_setup(table_pi):
    with pytest.raises(ValueError, match="output-feedback"):
        ReplayEngine(Controller(table_pi, feedback="state"))
    with pytest.raises(ValueError, match="stale timeout"):
        ReplayEngine(Controller(table_pi), stale_timeout=0)
    with pytest.raises(ValueError, match="reference"):
        ReplayEngine(Controller(table_pi), [0, 0, float("nan"), 0])


# --------------------------------------------------------------------------- setpoints
@pytest.mark.parametrize("mapping", [SetpointMapping(),
                                     SetpointMapping(hover_thrust=0.39, max_tilt=0.3, send_rates=False)])
def test_batch_setpoints_equal_the_bridge_mapping(mapping):
    rng = np.random.default_rng(3)
    n = 500
    u = rng.normal(size=(n, 4)) * [5, 10, 10, 5] + [9.8, 0, 0, 0]
    x = rng.normal(size=(n, 12)) * 0.5
    x[:, 5] = rng.uniform(-20, 20, n)
    q, rates, thrust, mask = attitude_setpoints(u, x, mapping)
    for k in range(n):
        sp = attitude_setpoint(u[k], x[k], mapping)
        np.testing.assert_allclose(q[k], sp.q, rtol=0, atol=2e-15)
        np.testing.assert_allclose(rates[k], sp.body_rates, rtol=0, atol=2e-15)
        assert thrust[k] == pytest.approx(sp.thrust, abs=1e-15) and mask == sp.type_mask


def test_compare_targets():
    position, yaw = _streams(4, 60)
    from gs_core.config import Config
    from gs_core.design import build_table

    steps, _ = replay(Controller(build_table(Config())[0]), position, yaw)

    T = Targets(steps.t_us - 3_000, *steps.euler.T.copy(), steps.thrust.copy(), "test")
    theirs, st = compare_targets(steps, T, 500_000)
    assert np.isfinite(theirs).all()
    for ax in ("roll", "pitch", "yaw", "thrust"):
        assert st[ax]["n"] == len(steps) and st[ax]["max_abs"] == 0.0
    theirs, st = compare_targets(steps, None, 500_000)
    assert np.isnan(theirs).all() and st == {}


# --------------------------------------------------------------------------- outputs
def _small_replay(table, tmp_path, **faults):
    info = write_synthetic_tlog(tmp_path / "s.tlog", 3.0, 50.0, targets=True,
                                faults=Faults(**faults))
    log = read_log(info.path)
    steps, stats = replay(Controller(table), log.position, log.yaw)
    theirs, _ = compare_targets(steps, log.targets, 500_000)
    return log, steps, stats, theirs


def test_csv_round_trip(table_pi, tmp_path):
    log, steps, stats, theirs = _small_replay(table_pi, tmp_path)
    theirs[::3] = np.nan  # some unknown
    path = tmp_path / "out.csv"
    write_csv(path, steps, log.t0_us, theirs, anchor_us=stats["anchor_us"])
    with path.open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == tuple(CSV_COLUMNS) and len(rows) == len(steps) + 1
    col = {c: i for i, c in enumerate(rows[0])}
    body = rows[1:]

    def get(name):
        return np.array([float(r[col[name]]) if r[col[name]] else np.nan for r in body])

    np.testing.assert_array_equal(get("u1"), steps.u[:, 0])       # repr: exact round trip
    np.testing.assert_array_equal(get("xhat_11"), steps.x_hat[:, 11])
    np.testing.assert_array_equal(get("q_z"), steps.q[:, 3])
    np.testing.assert_array_equal(get("thrust"), steps.thrust)
    np.testing.assert_array_equal(get("sector"), steps.sector)
    np.testing.assert_array_equal(get("new_meas"), steps.new_meas)
    np.testing.assert_array_equal(get("their_yaw"), theirs[:, 2])
    np.testing.assert_allclose(get("t"), (steps.t_us - stats["anchor_us"]) * 1e-6)


def test_outputs_identical_serial_and_parallel(table_pi, tmp_path):
    log, steps, stats, theirs = _small_replay(table_pi, tmp_path, garbage_every=11)
    kw = {"epoch_offset_us": 0, "boot_origin_us": log.t0_us, "target_system": 1}
    files = []
    for parallel in (False, True, True):
        n = len(files)
        c, t = tmp_path / f"o{n}.csv", tmp_path / f"o{n}.tlog"
        with OutputWriter(c, t, t0_us=log.t0_us, tlog=kw, parallel=parallel) as w:
            for i0 in range(0, len(steps), 37):
                sl = slice(i0, i0 + 37)
                w.add(steps.select(sl), stats["anchor_us"], theirs[sl])
        files.append((c.read_bytes(), t.read_bytes()))
    assert files[0] == files[1] == files[2]
    # and the one-shot helpers write the same bytes
    write_csv(tmp_path / "x.csv", steps, log.t0_us, theirs, anchor_us=stats["anchor_us"])
    write_setpoint_tlog(tmp_path / "x.tlog", steps, **kw)
    assert (tmp_path / "x.csv").read_bytes() == files[0][0]
    assert (tmp_path / "x.tlog").read_bytes() == files[0][1]
    assert format_csv_rows(Steps.empty(), 0, 0) == ""


def test_setpoint_tlog_readable_by_pymavlink(table_pi, tmp_path):
    from pymavlink import mavutil

    log, steps, stats, _ = _small_replay(table_pi, tmp_path)
    path = tmp_path / "sp.tlog"
    n = write_setpoint_tlog(path, steps, boot_origin_us=log.t0_us, target_system=7)
    assert n == len(steps)
    m = mavutil.mavlink_connection(str(path), dialect="common")
    got = []
    while True:
        msg = m.recv_match(type="SET_ATTITUDE_TARGET")
        if msg is None:
            break
        got.append(msg)
    assert len(got) == len(steps)
    for k in (0, len(got) // 2, len(got) - 1):
        msg = got[k]
        assert msg.target_system == 7 and msg.type_mask == steps.type_mask
        np.testing.assert_allclose(msg.q, steps.q[k], atol=1e-7)
        assert msg.thrust == pytest.approx(steps.thrust[k], abs=1e-7)
        assert msg._timestamp == pytest.approx(steps.t_us[k] * 1e-6, abs=1e-6)
        assert msg.time_boot_ms == (steps.t_us[k] - log.t0_us) // 1000


def test_replay_deterministic(table_pi, tmp_path):
    a = _small_replay(table_pi, tmp_path, nan_every=5, duplicate_every=7)[1]
    b = _small_replay(table_pi, tmp_path, nan_every=5, duplicate_every=7)[1]
    for name in ("t_us", "u", "x_hat", "q", "rates", "thrust", "sigma"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


# --------------------------------------------------------------------------- real logs
@pytest.mark.parametrize("name", REAL)
def test_real_logs_replay_finite(shared_logs, table_pi, name):
    log = read_log(shared_logs / name)
    steps, st = replay(Controller(table_pi), log.position, log.yaw)
    n = len(log.position)
    dropped = sum(st["samples_dropped"].values())
    # every usable sample is used once, or superseded by a newer one in the same period
    assert st["samples_used"] + st["samples_superseded"] + dropped == n
    assert st["samples_used"] == int(steps.new_meas.sum()) > 0
    assert set(st["samples_dropped"]) <= {"position: no yaw yet"}
    for a in (steps.q, steps.rates, steps.thrust, steps.u, steps.x_hat, steps.euler):
        assert np.isfinite(a).all()
    np.testing.assert_allclose(np.linalg.norm(steps.q, axis=1), 1.0, atol=1e-12)
    assert np.all((steps.thrust >= 0) & (steps.thrust <= 1))
    assert st["refused_steps"] == {}
    if log.targets is not None:
        theirs, cmp_ = compare_targets(steps, log.targets, 500_000)
        assert cmp_["roll"]["n"] > 0 and math.isfinite(cmp_["yaw"]["rms"])


def test_explicit_anchor(table_pi):
    """anchor_us: the controller starts at that instant with the newest sample before it (as the
    bridge starts from its latest sample); samples older than the stale timeout are dropped."""
    eng = ReplayEngine(Controller(table_pi), [0, 0, 2, 0], anchor_us=700_000)
    eng.add_yaw(0, 0.0)
    eng.add_position(150_000, [9.0, 0.0, 2.0])   # dropped: more than 0.5 s before the anchor
    eng.add_position(650_000, [8.0, 0.0, 2.0])   # superseded by the next one
    eng.add_position(695_000, [0.5, 0.0, 2.0])   # the newest before the anchor: used at it
    eng.add_position(718_000, [0.6, 0.0, 2.0])
    s = Steps.concat([eng.take(), eng.finish()])
    np.testing.assert_array_equal(s.t_us, [700_000, 710_000, 720_000])
    np.testing.assert_array_equal(s.sample, [2, -1, 3])
    assert eng.stats()["samples_dropped"] == {"position: before the anchor": 1}
    assert eng.superseded == 1


def test_sent_setpoints_are_compared(table_pi, tmp_path):
    """A tlog holding the vehicle's telemetry and the SET_ATTITUDE_TARGET sent to it (as the
    bridge records it): replaying it with the same table gives ours - sent at float32 precision."""
    import struct

    from mavbridge.replay import encode_setpoints

    info = write_synthetic_tlog(tmp_path / "v.tlog", 4.0, 50.0, noise=0.01)
    log = read_log(info.path)
    steps, _ = replay(Controller(table_pi), log.position, log.yaw)
    sent = encode_setpoints(steps, boot_origin_us=log.t0_us, target_system=1, source_system=1,
                            source_component=191)

    def records(b):
        out, o = [], 0
        while o < len(b):
            n = 8 + b[o + 9] + 12
            out.append((struct.unpack(">Q", b[o:o + 8])[0], b[o:o + n]))
            o += n
        return out

    merged = sorted(records(info.path.read_bytes()) + records(sent), key=lambda r: r[0])
    path = tmp_path / "flight.tlog"
    path.write_bytes(b"".join(r for _, r in merged))
    log2 = read_log(path)
    assert log2.targets.source.startswith("SET_ATTITUDE_TARGET sent to the vehicle")
    steps2, _ = replay(Controller(table_pi), log2.position, log2.yaw)
    np.testing.assert_array_equal(steps2.u, steps.u)
    _, cmp_ = compare_targets(steps2, log2.targets, 500_000)
    for ax in ("roll", "pitch", "yaw", "thrust"):
        assert cmp_[ax]["n"] >= len(steps) - 1 and cmp_[ax]["max_abs"] < 1e-6
