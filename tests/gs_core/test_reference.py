"""Tests of gs_core.reference: scenario trajectories, CSV references, flatness feedforward."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gs_core.model import C_OUT, f, hover_equilibrium, rk4_step
from gs_core.params import Params
from gs_core.reference import (
    SCENARIOS, CsvTrajectory, FlatSample, Trajectory, full_reference, make_scenario,
    scenario_defaults,
)

P = Params()
PI = math.pi
H = 1e-4  # step of the fourth-order central difference _fd, s

#: Smooth trajectories (no steps) whose derivatives are checked; lissajous z steps are
#: avoided by the time grid of _smooth_times.
SMOOTH = [("circle", {}), ("circle-tangent", {}), ("helix", {}), ("lissajous", {}),
          ("lissajous", {"time_scale": 1.0})]
SMOOTH_IDS = [n + ("-literal" if kw else "") for n, kw in SMOOTH]


def _smooth_times(tr: Trajectory, n: int = 97) -> np.ndarray:
    t = np.linspace(0.01, tr.duration - 0.01, n)
    steps = tr.params_dict().get("z_times", [])
    return np.array([x for x in t if all(abs(x - s) > 10 * H for s in steps)])


def _wrap(a):
    return (np.asarray(a) + PI) % (2 * PI) - PI


def _fd(fun, t):
    """Fourth-order central difference of fun at t (truncation ~ H^4)."""
    g = [np.asarray(fun(t + k * H)) for k in (-2, -1, 1, 2)]
    return (g[0] - 8 * g[1] + 8 * g[2] - g[3]) / (12 * H)


# -- basic shape / finiteness ---------------------------------------------------------

@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_finite_with_right_shapes(name):
    tr = make_scenario(name)
    assert isinstance(tr, Trajectory) and tr.name == name
    assert tr.duration == scenario_defaults(name)["duration"]
    for t in np.linspace(0.0, tr.duration, 301):
        s = tr.flat(t)
        for vec in (s.p, s.v, s.a, s.jerk, s.snap):
            assert vec.shape == (3,)
        r, full = tr.output(t), tr.full(t, P)
        assert r.shape == (4,) and full.shape == (16,)
        assert np.all(np.isfinite(r)) and np.all(np.isfinite(full))
        np.testing.assert_array_equal(C_OUT @ full[:12], r)  # x_ref agrees with r(t)
        assert full[12] > 0.0


def test_literal_lissajous_is_computed_without_nan_despite_huge_tilt():
    tr = make_scenario("lissajous", time_scale=1.0)
    fulls = np.array([tr.full(t, P) for t in np.linspace(0.0, tr.duration, 3001)])
    assert np.all(np.isfinite(fulls))
    assert np.degrees(np.abs(fulls[:, 3:5]).max()) > 75.0  # the thesis' curve is not flyable
    assert fulls[:, 12].max() > 4 * P.g


@pytest.mark.parametrize("name", SCENARIOS)
def test_time_is_clamped_to_the_first_and_last_sample(name):
    tr = make_scenario(name)
    np.testing.assert_array_equal(tr.full(-3.0, P), tr.full(0.0, P))
    np.testing.assert_array_equal(tr.full(tr.duration + 7.0, P), tr.full(tr.duration, P))
    with pytest.raises(ValueError, match="finite"):
        tr.output(float("nan"))


# -- derivative consistency -------------------------------------------------------------

@pytest.mark.parametrize("name, kw", SMOOTH, ids=SMOOTH_IDS)
def test_flat_derivatives_match_finite_differences(name, kw):
    tr = make_scenario(name, **kw)
    pairs = [("p", "v"), ("v", "a"), ("a", "jerk"), ("jerk", "snap"),
             ("psi", "psi_dot"), ("psi_dot", "psi_ddot")]
    for t in _smooth_times(tr):
        s = tr.flat(t)
        for q, dq in pairs:
            fd = _fd(lambda tt: getattr(tr.flat(tt), q), t)
            exact = np.asarray(getattr(s, dq))
            scale = 1.0 + np.abs(exact).max()
            np.testing.assert_allclose(fd, exact, atol=1e-7 * scale, rtol=0,
                                       err_msg=f"{name} d{q}/dt at t={t}")


@pytest.mark.parametrize("name, kw", SMOOTH, ids=SMOOTH_IDS)
def test_feedforward_rates_are_derivatives_of_the_feedforward(name, kw):
    """x_ref rates = d/dt of x_ref angles, and (x_ref, u_ref) solves the model (4.4)."""
    tr = make_scenario(name, **kw)
    d4, d5, d6 = P.drag[3:]
    for t in _smooth_times(tr, 41):
        full = tr.full(t, P)
        x, u = full[:12], full[12:]
        dx = _fd(lambda tt: tr.full(tt, P)[:12], t)
        xdot = f(x, u, P)
        scale = 1.0 + np.abs(xdot).max()
        # every row of (4.4): positions/angles -> rates, velocities -> accelerations, rates
        np.testing.assert_allclose(xdot, dx, atol=1e-7 * scale, rtol=0, err_msg=f"{name} t={t}")
        # the translational rows hold exactly (not just to finite-difference accuracy)
        np.testing.assert_allclose(xdot[6:9], tr.flat(t).a, atol=1e-9 * scale, rtol=0)
        assert u[1:] == pytest.approx(
            [dx[9] + d4 * x[9], dx[10] + d5 * x[10], dx[11] + d6 * x[11]], abs=1e-7 * scale)


@pytest.mark.parametrize("name, kw", [("circle-tangent", {}), ("circle", {}), ("helix", {}),
                                      ("lissajous", {})])
def test_open_loop_feedforward_flies_the_reference(name, kw):
    """Integrate (4.4) open loop from x_ref(0) with u_ref (1 ms RK4 steps, u_ref sampled at
    each step's midpoint) for 2 s: the flatness map must match the model."""
    tr = make_scenario(name, **kw)
    h = 1e-3
    x = tr.full(0.0, P)[:12]
    worst = 0.0
    for k in range(2000):
        x = rk4_step(x, tr.full((k + 0.5) * h, P)[12:], P, h)
        worst = max(worst, float(np.linalg.norm(x[:3] - tr.output((k + 1) * h)[:3])))
    assert worst < 1e-3, f"{name}: open-loop position error {worst:.3g} m"
    np.testing.assert_allclose(x, tr.full(2.0, P)[:12], atol=1e-4)


# -- scenario geometry ------------------------------------------------------------------

def test_circle_starts_at_minus_R_heading_east_counter_clockwise():
    tr = make_scenario("circle")
    s0 = tr.flat(0.0)
    w = 2 * PI / 20.0
    np.testing.assert_allclose(s0.p, [0.0, -5.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(s0.v, [5.0 * w, 0.0, 0.0], atol=1e-12)
    for t in np.linspace(0.0, 20.0, 81):
        s = tr.flat(t)
        assert math.hypot(*s.p[:2]) == pytest.approx(5.0, abs=1e-12)
        assert s.p[0] * s.v[1] - s.p[1] * s.v[0] > 0  # counter-clockwise
        assert s.psi == 0.0 and s.p[2] == 2.0
    np.testing.assert_allclose(tr.flat(20.0).p, s0.p, atol=1e-12)  # one lap


def test_circle_tangent_yaw_is_the_velocity_heading():
    tr = make_scenario("circle-tangent")
    ts = np.linspace(0.0, tr.duration, 401)
    psi = np.array([tr.flat(t).psi for t in ts])
    heading = np.array([math.atan2(tr.flat(t).v[1], tr.flat(t).v[0]) for t in ts])
    np.testing.assert_allclose(_wrap(psi - heading), 0.0, atol=1e-12)
    np.testing.assert_allclose(psi, 2 * PI / 20.0 * ts, atol=1e-12)  # unwrapped, 0 -> 2 pi
    assert tr.flat(5.0).psi_dot == pytest.approx(2 * PI / 20.0)


def test_helix_yaw_turns_six_times_while_climbing_linearly():
    tr = make_scenario("helix")
    assert tr.duration == 60.0
    ts = np.linspace(0.0, 60.0, 601)
    psi = np.array([tr.flat(t).psi for t in ts])
    z = np.array([tr.flat(t).p[2] for t in ts])
    assert psi[0] == 0.0 and psi[-1] == pytest.approx(12 * PI, abs=1e-12)
    np.testing.assert_allclose(psi, 12 * PI * ts / 60.0, atol=1e-12)
    np.testing.assert_allclose(z, 1.0 + 9.0 * ts / 60.0, atol=1e-12)
    np.testing.assert_allclose([tr.flat(t).v[2] for t in ts], 9.0 / 60.0, atol=1e-15)
    # 3 counter-clockwise turns of radius 5 from (0, -5)
    xy = np.array([tr.flat(t).p[:2] for t in ts])
    np.testing.assert_allclose(np.hypot(xy[:, 0], xy[:, 1]), 5.0, atol=1e-12)
    ang = np.unwrap(np.arctan2(xy[:, 1], xy[:, 0]))
    assert ang[-1] - ang[0] == pytest.approx(6 * PI, abs=1e-9)


def test_lissajous_literal_and_scaled_speeds():
    def max_speed(tr):
        return max(np.linalg.norm(tr.flat(t).v) for t in np.linspace(0.0, tr.duration, 6001))

    literal = make_scenario("lissajous", time_scale=1.0)
    scaled = make_scenario("lissajous")
    assert max_speed(literal) == pytest.approx(25.0, rel=1e-3)  # sqrt((10*2)^2 + (5*3)^2)
    assert max_speed(literal) / max_speed(scaled) == pytest.approx(5.0, rel=1e-3)


def test_lissajous_curve_yaw_and_z_steps():
    tr = make_scenario("lissajous")
    c = 0.2
    for t in np.linspace(0.0, 30.0, 301):
        s = tr.flat(t)
        assert s.p[0] == pytest.approx(10 * math.sin(2 * c * t), abs=1e-12)
        assert s.p[1] == pytest.approx(5 * math.sin(3 * c * t), abs=1e-12)
        assert _wrap(s.psi - math.atan2(s.v[1], s.v[0])) == pytest.approx(0.0, abs=1e-12)
        assert s.p[2] == (0.0 if t < 10 else 4.0 if t < 20 else 8.0)
    # yaw is continuous (unwrapped) also on the literal curve with its fast corners
    lit = make_scenario("lissajous", time_scale=1.0)
    psi = np.array([lit.flat(t).psi for t in np.linspace(0.0, 30.0, 30001)])
    assert np.abs(np.diff(psi)).max() < 0.1
    assert np.abs(np.diff(_wrap(psi))).max() > 6.0  # the heading crosses +-pi: a wrapped yaw
    #                                                  would fail the continuity check above


def test_step_scenario_timing_and_hover_feedforward():
    tr = make_scenario("step")
    np.testing.assert_array_equal(tr.output(0.99), [0, 0, 2, 0])
    np.testing.assert_array_equal(tr.output(1.0), [1, 1, 3, 0])
    np.testing.assert_array_equal(tr.output(4.99), [1, 1, 3, 0])
    np.testing.assert_array_equal(tr.output(5.0), [1, 1, 3, PI / 2])
    for t in (0.5, 3.0, 7.0, 10.0):
        r = tr.output(t)
        np.testing.assert_allclose(tr.full(t, P), np.concatenate(hover_equilibrium(r, P)), atol=1e-9)


@pytest.mark.parametrize("over", [{}, {"x0": -3.0, "y0": 7.5, "z0": 12.0, "psi0": 2.5},
                                  {"psi0": -40.0}])
@pytest.mark.parametrize("params", [P, Params(k1=0.3, k2=0.05, k3=0.2, k6=1.0, g=9.81)])
def test_hover_feedforward_is_the_hover_equilibrium(over, params):
    tr = make_scenario("hover", **over)
    r = tr.output(3.0)
    expected = np.concatenate(hover_equilibrium(r, params))  # (C^T r, (g, 0, 0, 0))
    np.testing.assert_allclose(tr.full(3.0, params), expected, atol=1e-9, rtol=0)
    assert expected[12] == params.g


def test_free_fall_reference_raises():
    s = FlatSample(p=[0, 0, 5], v=[0, 0, 0], a=[0, 0, -P.g], psi=0.0, psi_dot=0.0, psi_ddot=0.0)
    with pytest.raises(ValueError, match="free fall"):
        full_reference(s, P)


def test_flat_sample_validates_and_is_read_only():
    with pytest.raises(ValueError, match="shape"):
        FlatSample(p=[0, 0], v=[0, 0, 0], a=[0, 0, 0], psi=0.0, psi_dot=0.0, psi_ddot=0.0)
    with pytest.raises(ValueError, match="non-finite"):
        FlatSample(p=[0, 0, 0], v=[0, np.nan, 0], a=[0, 0, 0], psi=0.0, psi_dot=0.0, psi_ddot=0.0)
    s = FlatSample(p=[0, 0, 0], v=[0, 0, 0], a=[0, 0, 0], psi=0.0, psi_dot=0.0, psi_ddot=0.0)
    np.testing.assert_array_equal(s.snap, 0.0)
    with pytest.raises(ValueError):
        s.p[0] = 1.0


# -- scenario factory -------------------------------------------------------------------

def test_scenario_defaults_are_the_thesis_scenarios():
    assert SCENARIOS == ("hover", "step", "circle", "circle-tangent", "helix", "lissajous")
    assert scenario_defaults("circle") == {"cx": 0.0, "cy": 0.0, "radius": 5.0, "period": 20.0,
                                           "z0": 2.0, "psi0": 0.0, "duration": 20.0}
    h = scenario_defaults("helix")
    assert (h["turns"], h["z0"], h["z1"], h["yaw_turns"], h["duration"]) == (3, 1, 10, 6, 60)
    li = scenario_defaults("lissajous")
    assert (li["A"], li["B"], li["a"], li["b"], li["delta"], li["time_scale"]) == (10, 5, 2, 3, 0, 0.2)
    assert li["z_levels"] == (0, 4, 8) and li["z_times"] == (10, 20)
    d = scenario_defaults("step")
    d["x1"] = 99.0  # a copy: the defaults are not changed
    assert scenario_defaults("step")["x1"] == 1.0


def test_overrides_are_applied_and_reported():
    tr = make_scenario("circle-tangent", radius=3.0, period=10, cx=1.0)
    s = tr.flat(2.0)
    assert math.hypot(s.p[0] - 1.0, s.p[1]) == pytest.approx(3.0)
    assert s.psi == pytest.approx(2 * PI / 10 * 2.0)
    d = tr.params_dict()
    assert d["radius"] == 3.0 and d["period"] == 10.0 and d["duration"] == 20.0
    li = make_scenario("lissajous", z_levels=[1, 2], z_times=[3])
    assert li.output(2.9)[2] == 1.0 and li.output(3.0)[2] == 2.0
    json.dumps(li.params_dict())  # serialisable for the metrics JSON
    assert li.params_dict()["z_levels"] == [1.0, 2.0]


@pytest.mark.parametrize("name, kw, match", [
    ("spiral", {}, "unknown scenario 'spiral'"),
    ("circle", {"radious": 3.0}, "radious"),
    ("circle-tangent", {"psi0": 1.0}, "psi0"),  # tangent yaw is not free
    ("circle", {"radius": -1.0}, "radius must be > 0"),
    ("circle", {"radius": "5"}, "radius must be a number"),
    ("circle", {"period": True}, "period must be a number"),
    ("helix", {"z1": float("nan")}, "z1 must be finite"),
    ("hover", {"duration": 0.0}, "duration must be > 0"),
    ("lissajous", {"time_scale": 0.0}, "time_scale must be > 0"),
    ("lissajous", {"z_levels": (0.0, 1.0)}, "z_levels needs one more entry"),
    ("lissajous", {"z_times": (20.0, 10.0)}, "z_times must be strictly increasing"),
    ("lissajous", {"z_times": 10.0}, "z_times must be a sequence"),
    ("lissajous", {"delta": PI / 2}, "velocity vanishes"),  # tangent yaw undefined at a cusp
])
def test_make_scenario_rejects_bad_names_and_overrides(name, kw, match):
    with pytest.raises(ValueError, match=match):
        make_scenario(name, **kw)


def test_scenario_defaults_unknown_name():
    with pytest.raises(ValueError, match="unknown scenario 'nope'"):
        scenario_defaults("nope")


# -- CSV references ---------------------------------------------------------------------

def _write(path, lines):
    path.write_text("\n".join(lines) + "\n")
    return path


def test_csv_round_trip_of_the_circle(tmp_path):
    ref = make_scenario("circle-tangent")
    ts = np.arange(0.0, 20.0 + 1e-9, 0.01)
    lines = ["t,x,y,z,psi"] + [",".join(repr(float(v)) for v in (t, *ref.output(t))) for t in ts]
    tr = CsvTrajectory(_write(tmp_path / "circle.csv", lines))
    assert tr.name == "csv" and tr.duration == pytest.approx(20.0)
    assert tr.params_dict()["rows"] == len(ts)
    for t in np.linspace(0.2, 19.8, 57) + 0.003:  # between samples
        a, b = tr.flat(t), ref.flat(t)
        np.testing.assert_allclose(tr.output(t), ref.output(t), atol=1e-5)
        np.testing.assert_allclose(a.v, b.v, atol=1e-4)
        np.testing.assert_allclose(a.a, b.a, atol=1e-3)
        assert a.psi_dot == pytest.approx(b.psi_dot, abs=1e-6)
        np.testing.assert_allclose(tr.full(t, P)[:12], ref.full(t, P)[:12], atol=1e-3)
    # held before the first and after the last sample
    np.testing.assert_array_equal(tr.full(-1.0, P), tr.full(0.0, P))
    np.testing.assert_array_equal(tr.output(25.0), tr.output(20.0))
    np.testing.assert_allclose(tr.output(25.0), ref.output(20.0), atol=1e-12)


def test_csv_header_is_optional_and_blank_lines_ignored(tmp_path):
    rows = ["0,0,0,1,0", "1,1,0,1,0.5", "", "2,2,0,1,1.0"]
    a = CsvTrajectory(_write(tmp_path / "a.csv", rows))
    b = CsvTrajectory(_write(tmp_path / "b.csv", ["time, x, y, z, yaw"] + rows))
    for t in (0.0, 0.4, 1.5, 2.0):
        np.testing.assert_array_equal(a.full(t, P), b.full(t, P))
    np.testing.assert_allclose(a.output(1.5), [1.5, 0, 1, 0.75])
    np.testing.assert_allclose(a.flat(1.5).v, [1, 0, 0])
    assert a.flat(1.5).psi_dot == pytest.approx(0.5)


@pytest.mark.parametrize("lines, match", [
    (["t,x,y,z,psi", "0,0,0,1,0", "1,0,0,1,0", "0.5,0,0,1,0"], r":4: t = 0.5 is not greater"),
    (["0,0,0,1,0", "0,0,0,1,0"], r":2: .*strictly increasing"),
    (["0,0,0,1,0", "1,nan,0,1,0"], r":2: non-finite"),
    (["0,0,0,1,0", "1,0,0,1"], r":2: expected 5 columns"),
    (["0,0,0,1,0,7", "1,0,0,1,0,7"], r":1: expected 5 columns"),
    (["0,0,0,1,0", "1,0,zero,1,0"], r":2: not a number"),
    (["t,x,y,z,psi", "0,0,0,1,0"], "at least 2 data rows, got 1"),
    ([""], "at least 2 data rows, got 0"),
    (["-2,0,0,1,0", "0,0,0,1,0"], "last t must be > 0"),
])
def test_csv_errors(tmp_path, lines, match):
    path = _write(tmp_path / "bad.csv", lines)
    with pytest.raises(ValueError, match=match):
        CsvTrajectory(path)


def test_csv_missing_file(tmp_path):
    with pytest.raises(ValueError, match="cannot read CSV reference .*missing.csv"):
        CsvTrajectory(tmp_path / "missing.csv")


def test_csv_yaw_is_unwrapped(tmp_path):
    import math

    from gs_core.reference import CsvTrajectory

    f = tmp_path / "wrapped.csv"
    ts = np.linspace(0.0, 10.0, 101)
    psi_true = 0.8 * ts  # 8 rad: more than a turn
    wrapped = (psi_true + math.pi) % (2 * math.pi) - math.pi
    f.write_text("t,x,y,z,psi\n" + "".join(f"{t},0,0,1,{p}\n" for t, p in zip(ts, wrapped)))
    tr = CsvTrajectory(f)
    assert tr.output(10.0)[3] == pytest.approx(8.0)
    assert tr.flat(5.0).psi_dot == pytest.approx(0.8)


def test_csv_limits_are_clear_errors_before_parsing(tmp_path, monkeypatch):
    import gs_core.reference as ref_mod

    rows = [f"{0.01 * k:.2f},0,0,1,0" for k in range(1, 31)]
    path = _write(tmp_path / "ref.csv", ["t,x,y,z,psi"] + rows)
    assert CsvTrajectory(path).params_dict()["rows"] == 30
    monkeypatch.setattr(ref_mod, "MAX_CSV_ROWS", 29)
    with pytest.raises(ValueError, match="30 data rows, more than the 29 .*MAX_CSV_ROWS"):
        CsvTrajectory(path)
    monkeypatch.setattr(ref_mod, "MAX_CSV_ROWS", 30)
    CsvTrajectory(path)  # the header does not count
    monkeypatch.setattr(ref_mod, "MAX_CSV_BYTES", path.stat().st_size - 1)
    with pytest.raises(ValueError, match="larger than the .*MAX_CSV_BYTES"):
        CsvTrajectory(path)
    assert ref_mod.MAX_CSV_BYTES < path.stat().st_size  # the limit, not the parser, refused


def test_csv_fast_path_reads_what_pythons_csv_and_float_read(tmp_path):
    plain = _write(tmp_path / "plain.csv", ["0,0,0,1,0", "1,1000,0,1,0.5", "2,2,-3,1,1e0"])
    odd = _write(tmp_path / "odd.csv", ['"0", 0 ,0,1,0', "1,1_000,0,1,0.5", ",,,,", " ",
                                        "2,+2,-3,1,1E0"])  # quotes, spaces, underscore, blanks
    a, b = CsvTrajectory(plain), CsvTrajectory(odd)
    np.testing.assert_array_equal(a._table, b._table)
    np.testing.assert_array_equal(a._tk, [0.0, 1.0, 2.0])


def test_csv_errors_name_the_first_bad_line_in_file_order(tmp_path):
    lines = ["t,x,y,z,psi"] + [f"{k},0,0,1,0" for k in range(1, 200)]
    lines[50] = "48.5,0,0,1,0"   # line 51: t goes backwards
    lines[120] = "120,inf,0,1,0"  # line 121: later, non-finite
    with pytest.raises(ValueError, match=r":51: t = 48.5 is not greater than the previous t = 49.0"):
        CsvTrajectory(_write(tmp_path / "a.csv", lines))
    lines[30] = "30,0,nan,1,0"    # now the non-finite one comes first
    with pytest.raises(ValueError, match=r":31: non-finite value in \['30', '0', 'nan', '1', '0'\]"):
        CsvTrajectory(_write(tmp_path / "b.csv", lines))
    lines[10] = "10,0,0,1"        # and a short line before both
    with pytest.raises(ValueError, match=r":11: expected 5 columns"):
        CsvTrajectory(_write(tmp_path / "c.csv", lines))
