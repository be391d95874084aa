"""The C step backend (gs_cstep.CController, the compiled gs_cstep/c/gs_step.c) against the
numpy core (gs_core.Controller), step for step on recorded flights.

Recorded flights: (1) a closed loop of the numpy core against the nonlinear plant (RK4, 10
substeps), with measurement noise, every fifth sample lost, the yaw crossing +-pi, sector
switches, the tilt limit braking and saturated stretches, replayed as its measurement sequence;
(2) telemetry logs (a synthetic tlog written here; the shared SITL tlogs where present) replayed
through mavbridge.replay, which runs each controller through the one ControlLoop.

Stated tolerance: max |C - numpy| <= 1e-12 on every command and state component (u, x_hat,
sigma, psi_star) of every step, identical sectors, switch counts and saturation flags.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from gs_core.angles import wrap_pi
from gs_core.config import Limits
from gs_core.controller import Controller
from gs_core.model import rk4_step
from gs_core.reference import make_scenario

gs_cstep = pytest.importorskip("gs_cstep")
#: why the C step cannot run here (no compiler or cffi, GSQ_CSTEP_DISABLE): the tests skip; a
#: stale build is no reason to skip (the tests then fail on it)
WHY = "" if gs_cstep.available().startswith("the compiled C step is stale") else gs_cstep.available()
if WHY:
    pytest.skip(f"C step backend unavailable: {WHY}", allow_module_level=True)
from gs_cstep import CController  # noqa: E402

TOL = 1e-12
#: the limits of gsq hil (the mixer's authority at hover; tilt limit 35 deg)
HIL_LIMITS = Limits(u1_min=0.0, u1_max=15.0, u_ang_max=(8.0, 8.0, 2.0))


def _noisy(x, feedback: str, rng, out: list, std: list):
    """The measurement of state x: the outputs ``out`` with noise ``std`` (output feedback) or
    the whole state with 1e-3 noise; the yaw (the last output, state 5) wrapped."""
    if feedback == "output":
        y = x[out] + rng.normal(0.0, 1.0, len(out)) * std
        y[-1] = wrap_pi(float(y[-1]))
    else:
        y = x + rng.normal(0.0, 1e-3, 12)
        y[5] = wrap_pi(float(y[5]))
    return y


def record(table, n=1000, *, feedback="output", scheduler="sector", limits=None, full=False, seed=0):
    """(ys, rs, brake_active) of a closed loop of the numpy core against the plant (the fixed
    gain: at a constant yaw, its design's)."""
    yaw0, yaw_rate = (table.meta.get("psi_fixed", 0.0), 0.0) if scheduler == "fixed" else (2.2, 0.16)
    ctl = Controller(table, feedback=feedback, scheduler=scheduler, limits=limits, force=True)
    box = np.array((limits or table.limits).u_ang_max[:2])
    p, dt = table.params, table.dt
    rng = np.random.default_rng(seed)
    helix = make_scenario("helix")
    x = helix.full(0.0, p)[:12].copy() if full else np.zeros(12)
    if not full:
        x[2], x[5] = 1.0, yaw0
    ys, rs, braked = [], [], False
    for k in range(n):
        t = k * dt
        if full:
            r = helix.full(t, p)
        else:  # steps that saturate and tilt, yaw 2.2 -> 4.6 rad (crosses pi)
            pos = (0.0, 0.0, 1.0) if t < 1.0 else (3.0, -2.0, 1.8) if t < 5.0 else (0.0, 0.2, 1.5)
            r = np.array([*pos, yaw0 + yaw_rate * t])
        y = _noisy(x, feedback, rng, [0, 1, 2, 5], [0.005, 0.005, 0.005, 0.002])
        if k and k % 5 == 3:
            y = None
        u = ctl.step(y, r)
        # the tilt limit braked: u2 or u3 clipped, but to a bound inside the box of (6.4)
        braked |= bool(np.any(ctl.saturated[1:3] & (np.abs(u[1:3]) < box)))
        for _ in range(10):
            x = rk4_step(x, u, p, dt / 10)
        ys.append(y)
        rs.append(r)
    return ys, rs, braked


def run(ctl, ys, rs):
    rows = {k: [] for k in ("u", "x_hat", "sigma", "psi_star", "sector", "switches", "saturated")}
    for y, r in zip(ys, rs):
        rows["u"].append(ctl.step(y, r))
        for k in ("x_hat", "sigma", "psi_star", "sector", "switches", "saturated"):
            rows[k].append(getattr(ctl, k))
    return {k: np.array(v) for k, v in rows.items()}


def assert_equal(a, b) -> float:
    worst = 0.0
    for k in ("u", "x_hat", "sigma", "psi_star"):
        d = np.abs(a[k] - b[k])
        d = d.max(axis=1) if d.ndim > 1 else d
        i = int(np.argmax(d))
        assert d[i] <= TOL, f"{k} differs by {d[i]:.3g} at step {i}: C {b[k][i]} vs numpy {a[k][i]}"
        worst = max(worst, float(d[i]))
    for k in ("sector", "switches", "saturated"):
        assert np.array_equal(a[k], b[k]), k
    return worst


@pytest.mark.parametrize("case", [
    dict(limits=HIL_LIMITS),                          # gsq hil's core limits, PI, output, sector
    dict(full=True),                                  # helix with the flatness feedforward
    dict(feedback="state"),
    dict(scheduler="fixed", control="p", limits=HIL_LIMITS),
])
def test_recorded_closed_loop_replays_within_1e_12(case, table_pi, table_p):
    case = dict(case)
    table = table_p if case.pop("control", "pi") == "p" else table_pi
    ys, rs, braked = record(table, **case)
    kw = {k: case[k] for k in ("feedback", "scheduler", "limits") if k in case}
    a = run(Controller(table, force=True, **kw), ys, rs)
    b = run(CController(table, force=True, **kw), ys, rs)
    # the flight exercises what it must
    assert sum(y is None for y in ys) > 150
    if not case.get("full"):  # the position steps tilt to the limit; the helix does not
        assert braked, "the tilt limit never braked"
    assert a["saturated"].any(axis=1).sum() >= 10, "no saturated stretch"
    if case.get("scheduler") != "fixed":
        assert a["switches"][-1] >= 3
    assert np.isfinite(a["x_hat"]).all() and np.abs(a["x_hat"][-1, :3] - rs[-1][:3]).max() < 0.5
    print(f"{case}: worst |C - numpy| over {len(ys)} steps: {assert_equal(a, b):.3g}")


def test_refusal_leaves_the_state_and_schedule_unchanged(table_pi):
    c = CController(table_pi)
    r = np.array([0.0, 0.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="first step needs a measurement"):
        c.step(None, r)
    for k in range(20):
        c.step(np.array([0.0, 0.0, 1.0, 0.5 * k]), r)
    before = (c.x_hat, c.sigma, c.u, c.sector, c.switches, c.psi_star, c.steps, c.measurements)
    for bad_y, bad_r, msg in ((np.array([0.0, math.nan, 1.0, 0.0]), r, "y holds non-finite"),
                              (np.zeros(4), np.array([0.0, 0.0, math.inf, 0.0]), "r holds non-finite"),
                              (np.zeros(5), r, r"y must have shape \(4,\)"),
                              (np.zeros(4), np.zeros(5), "r must have shape"),
                              ("abc", r, "y must be an array of numbers"),
                              (np.array([1e308, 0.0, 0.0, 0.0]), r, "non-finite")):
        with pytest.raises(ValueError, match=msg):
            c.step(bad_y, bad_r)
    after = (c.x_hat, c.sigma, c.u, c.sector, c.switches, c.psi_star, c.steps, c.measurements)
    for x, z in zip(before, after):
        assert np.array_equal(x, z)
    # a diverged prediction from a wild estimate: refused, the schedule restored
    wild = np.r_[1.7e308, 0, 1, 0, 0, 3.0, 1e308, 0, 0, 0, 0, 0]
    py = Controller(table_pi)
    for ctl in (py, c):
        ctl.reset(wild)
        with pytest.raises(ValueError, match="observer prediction is non-finite"), \
                np.errstate(over="ignore", invalid="ignore"):
            ctl.step(None, r)
        assert ctl.sector == -1 and math.isnan(ctl.psi_star) and ctl.steps == 0
        assert np.array_equal(ctl.x_hat, wild)
    # the same start from x_hat0 on both backends
    x0 = np.r_[0.1, 0, 1, 0.05, -0.02, 3.0, 0, 0, 0, 0, 0, 0]
    for ctl in (py, c):
        ctl.reset(x0)
    y = np.array([0.1, 0.0, 1.0, 3.0])
    for _ in range(3):
        assert np.abs(py.step(y, r) - c.step(y, r)).max() <= TOL
        assert np.abs(py.step(None, r) - c.step(None, r)).max() <= TOL
    assert c.scheduler.name == "sector" and c.scheduler.sector == c.sector
    assert np.array_equal(c.scheduler.K, table_pi.K[c.sector])
    assert np.array_equal(c.scheduler.L, table_pi.L[c.sector])
    with pytest.raises(TypeError, match="inside CController.step"):
        c.scheduler.update(0.0)


@pytest.mark.parametrize("name", ["synthetic", "arducopter-sitl-guided-helix.tlog"])
def test_replayed_telemetry_logs_agree_within_1e_12(name, table_pi, tmp_path, request):
    from mavbridge import logs
    from mavbridge.replay import replay
    from tools.synthlog import write_synthetic_tlog

    if name == "synthetic":
        path = write_synthetic_tlog(tmp_path / "f.tlog", 30.0, 50.0, noise=0.02, seed=1).path
    else:
        path = request.getfixturevalue("shared_logs") / name
    log = logs.read_log(path)
    out = []
    for ctl in (Controller(table_pi), CController(table_pi)):
        steps, stats = replay(ctl, log.position, log.yaw, None)
        out.append(steps)
    a, b = out
    assert len(a.u) > 1000 and len(a.u) == len(b.u)
    worst = 0.0
    for k in ("u", "x_hat", "sigma"):
        d = np.abs(getattr(a, k) - getattr(b, k)).max()
        assert d <= TOL, (k, d)
        worst = max(worst, float(d))
    print(f"{name}: worst |C - numpy| over {len(a.u)} replayed steps: {worst:.3g}")
    assert np.array_equal(a.sector, b.sector) and np.array_equal(a.switches, b.switches)
    assert a.switches[-1] >= 1


# ------------------------------------------------------------------ the profile model
@pytest.fixture(scope="module")
def profile_tables():
    """Profile tables: a 0.2 s delay on every channel (20 steps), and PX4 SIH's profile (its
    channels' delays differ: the core holds the shorter ones back)."""
    from gs_core.config import Config
    from gs_core.design import build_table
    from gs_core.vehicle_profile import AxisResponse, VehicleProfile, resolve_profile

    even = VehicleProfile(name="t", hover_thrust=0.4, roll=AxisResponse(8.0, 0.9, 0.2),
                          pitch=AxisResponse(8.0, 0.9, 0.2), yaw=AxisResponse(5.0, 1.0, 0.2))
    ac = resolve_profile("arducopter-sitl")
    assert ac.drag_quadratic > 0   # its quadratic drag: the C step's predictor carries it too
    return {"even": build_table(Config(), profile=even)[0],
            "px4-sih": build_table(Config(), profile=resolve_profile("px4-sih"))[0],
            "arducopter-sitl": build_table(Config(), profile=ac)[0]}


def record_profile(table, n=1500, *, feedback="output", full=False, preview=False, seed=1):
    """(ys, rs) of the numpy core flying the profile model with its transport delays (channel i
    applies the command sent delay_steps[i] steps before), with noise, lost samples, steps or
    the helix's full reference, the yaw crossing +-pi."""
    ctl = Controller(table, feedback=feedback, scheduler="sector", force=True, preview=preview)
    model, p, dt = table.model, table.params, table.dt
    rng = np.random.default_rng(seed)
    helix = make_scenario("helix")
    x = helix.full(0.0, p)[:12].copy() if full else np.zeros(12)
    if not full:
        x[2], x[5] = 1.0, 2.2
    ys, rs = [], []
    delays = model.delay_steps
    sent = [ctl.u.copy()] * (max(delays) + 1)      # the commands sent, newest last
    for k in range(n):
        t = k * dt
        if full:
            r = helix.full(t + (ctl.preview_s if preview else 0.0), p)
        else:
            pos = (0.0, 0.0, 1.0) if t < 1.0 else (3.0, -2.0, 1.8) if t < 7.0 else (0.0, 0.2, 1.5)
            r = np.array([*pos, 2.2 + 0.16 * t])
        y = _noisy(x, feedback, rng, [0, 1, 2, 3, 4, 5], [0.005, 0.005, 0.005, 0.002, 0.002, 0.002])
        if k and k % 7 == 3:
            y = None
        sent = sent[1:] + [ctl.step(y, r)]
        u = np.array([sent[-1 - d][i] for i, d in enumerate(delays)])
        for _ in range(10):
            x = model.rk4_step(x, u, dt / 10)
        ys.append(y)
        rs.append(r)
    return ys, rs


@pytest.mark.parametrize("case", [
    dict(name="even"),                               # 20-step predictor, steps, PI, output
    dict(name="px4-sih"),                            # channels held back to a common delay
    dict(name="even", full=True),                    # the helix; the core propagates r itself
    dict(name="px4-sih", full=True, preview=True),   # the helix given ahead (gsq fly's way)
    dict(name="even", feedback="state"),
    dict(name="arducopter-sitl", full=True),         # the quadratic drag, in the predictors
    dict(name="arducopter-sitl", full=True, preview=True),
])
def test_a_profile_table_replays_within_1e_12(case, profile_tables):
    case = dict(case)
    table = profile_tables[case.pop("name")]
    assert gs_cstep.unsupported(table) == ""
    ys, rs = record_profile(table, **case)
    kw = {k: case[k] for k in ("feedback", "preview") if k in case}
    a = run(Controller(table, force=True, **kw), ys, rs)
    b = run(CController(table, force=True, **kw), ys, rs)
    assert sum(y is None for y in ys) > 150
    assert a["switches"][-1] >= 3                      # the yaw crosses sectors (and +-pi)
    assert np.isfinite(a["x_hat"]).all() and np.abs(a["x_hat"][-1, :3] - rs[-1][:3]).max() < 1.0
    if not case.get("full"):
        assert a["saturated"].any(axis=1).sum() >= 10, "no saturated stretch"
    print(f"{case}: worst |C - numpy| over {len(ys)} steps: {assert_equal(a, b):.3g}")


def test_a_profile_controller_started_at_an_estimate_sends_the_same(profile_tables):
    """reset(x_hat0) fills the input history with the setpoint that holds x_hat0's attitude:
    the first commands (held back per channel) are those, in C as in numpy."""
    table = profile_tables["px4-sih"]
    x0 = np.zeros(12)
    x0[[2, 3, 4, 5]] = (2.0, 0.05, -0.03, 1.0)
    a, b = Controller(table), CController(table)
    a.reset(x0)
    b.reset(x0)
    assert np.allclose(a.u, b.u, atol=0) and b.u[1] == pytest.approx(0.05)
    r = np.array([0.5, 0.0, 2.0, 1.0])
    for _ in range(30):
        assert np.max(np.abs(a.step(None, r) - b.step(None, r))) <= TOL


def test_step_takes_any_array_like_and_returns_its_own_array(table_pi):
    """The step copies y and r into the controller's own buffers (float64 arrays of the right
    shape directly, anything else converted first) and returns a new array every time."""
    ys = [np.array([0.1 * k, -0.05 * k, 1.0 + 0.01 * k, 0.02 * k]) for k in range(6)]
    r4, r16 = np.array([0.0, 0.0, 1.0, 0.0]), np.r_[0.0, 0.0, 1.0, np.zeros(9), 9.81, 0, 0, 0]
    ref, got = CController(table_pi), CController(table_pi)
    outs = []
    for k, y in enumerate(ys):
        r = r4 if k % 2 else r16
        want = ref.step(y, r)
        # a list, a big-endian copy, a strided view, a read-only copy or the array itself:
        # the same input
        strided = np.repeat(y, 2)[::2]
        frozen = y.copy()
        frozen.flags.writeable = False
        y_in = (y.tolist(), y.astype(">f8"), strided, frozen, y)[k % 5]
        r_in = r.tolist() if k % 3 == 0 else r
        u = got.step(y_in, r_in)
        assert np.array_equal(u, want)
        outs.append(u)
    outs[-1][:] = 1e9   # the caller's array: the controller's state is not in it
    assert np.array_equal(got.step(None, r4), ref.step(None, r4))
    assert np.all(outs[-1] == 1e9)   # and the next step did not write into it
    assert len({id(u) for u in outs}) == len(outs)


@pytest.mark.parametrize("bad_y, bad_r", [
    (np.array([0.1, 0.0, 1.0, 0.0], dtype=complex), np.array([0.0, 0.0, 1.0, 0.0])),
    (np.ma.masked_array([0.1, 0.0, 1.0, 0.0], mask=[0, 1, 0, 0]), np.array([0.0, 0.0, 1.0, 0.0])),
    (np.array([0.1, 0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0, 0.0], dtype=complex)),
    (np.zeros(5), np.array([0.0, math.nan, 1.0, 0.0])),   # both wrong: r's error first
    ([0.1, 0.0, 1.0], [0.0, 0.0, math.inf, 0.0]),
])
def test_bad_input_gets_the_core_s_error(table_pi, bad_y, bad_r):
    """Complex and masked arrays are refused (a float conversion would drop the imaginary
    part or the mask), and with two bad arguments both backends name the same one."""
    msgs = []
    for ctl in (Controller(table_pi), CController(table_pi)):
        ctl.step(np.array([0.0, 0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0, 0.0]))
        with pytest.raises(ValueError) as e:
            ctl.step(bad_y, bad_r)
        msgs.append(str(e.value))
    assert msgs[0] == msgs[1]
