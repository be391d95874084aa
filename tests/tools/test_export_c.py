"""``gsq export`` and the hand-written C step, checked step for step against the Python core.

The C step (gs_cstep/c/gs_step.c) and an exported table are compiled with the system's C compiler
(``cc``, C99, ``-ffp-contract=off``) into a shared library loaded with ctypes. A recorded
sequence - 2000 steps of a closed loop of the Python core against the nonlinear model, with
the yaw crossing +-pi (telemetry wrapped), several sector switches, a saturated stretch and
dropped measurements - runs through both.

Stated tolerance: |u_C - u_py| <= 1e-9 max(1, |u_py|) per component and step (the same for the
estimate and the integrator), and identical sectors, switch counts and saturation flags.
Measured here (gcc 12, numpy's OpenBLAS Haswell kernel): 0, bit for bit, since the C step sums
its dot products in that kernel's order (docs/backend.md); with the C step's earlier plain
left-to-right sums it was 2.1e-14 (PI) and 2.4e-14 (P). The margin to 1e-9 covers other
compilers and BLAS kernels; a replay of a flight that
diverged would not stay within it (the compensator alone is not a stable system), so the
recorded flight is checked to be a sane one.
"""
from __future__ import annotations

import ctypes
import json
import math
import shutil
import subprocess

import numpy as np
import pytest

from gs_core.angles import wrap_pi
from gs_core.controller import Controller
from gs_core.model import rk4_step
from gs_core.table import GainTable
from tools.cli import main as gsq
from tools.export_c import export_table

TOL = 1e-9

_SHIM = r"""
#include <stddef.h>
#include "gs_table.h"

static gs_ctl_t ctl;

void shim_reset(void) { gs_reset(&ctl, &GS_TABLE); }

int shim_step(const double *y, int has_y, const double *r, int r_len, double *u)
{
    return gs_step(&ctl, has_y ? y : NULL, r, r_len, u);
}

int shim_run(int n, const double *ys, const int *has_y, const double *rs, int r_len,
             double *us, double *xh, double *sg, int *sec, int *sat, long *sw)
{
    int k, i, rc;
    gs_reset(&ctl, &GS_TABLE);
    for (k = 0; k < n; k++) {
        rc = gs_step(&ctl, has_y[k] ? ys + 4 * k : NULL, rs + (size_t)r_len * k, r_len, us + 4 * k);
        if (rc != GS_OK)
            return -(k * 10 + rc);
        for (i = 0; i < 12; i++) xh[12 * k + i] = ctl.x_hat[i];
        for (i = 0; i < 4; i++) sg[4 * k + i] = ctl.sigma[i];
        for (i = 0; i < 4; i++) sat[4 * k + i] = ctl.saturated[i];
        sec[k] = ctl.sector;
        sw[k] = ctl.switches;
    }
    return 0;
}

const char *shim_hash(void) { return GS_TABLE.hash; }
double shim_wrap(double a) { return gs_wrap_pi(a); }
"""


def _compiler() -> str:
    for cc in ("cc", "gcc", "clang"):
        if shutil.which(cc):
            return cc
    pytest.skip("no C compiler (cc, gcc or clang) on PATH")


def _build(table: GainTable, tmp_path) -> ctypes.CDLL:
    out = tmp_path / "export"
    export_table(table, out, source="test")
    (out / "shim.c").write_text(_SHIM)
    lib = out / "libgs.so"
    cmd = [_compiler(), "-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror",
           "-pedantic", "-shared", "-fPIC", "-o", str(lib), str(out / "shim.c"),
           str(out / "gs_step.c"), "-lm"]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=out)
    assert p.returncode == 0, p.stderr
    dll = ctypes.CDLL(str(lib))
    dll.shim_hash.restype = ctypes.c_char_p
    dll.shim_wrap.restype = ctypes.c_double
    dll.shim_wrap.argtypes = [ctypes.c_double]
    return dll


def _ptr(a: np.ndarray, ctype):
    return a.ctypes.data_as(ctypes.POINTER(ctype))


def _record(table: GainTable, n: int = 2000, *, full=None, seed: int = 0):
    """A closed loop of the Python core against the nonlinear model (RK4, 10 substeps)."""
    ctl = Controller(table, feedback="output", scheduler="sector")
    p = table.params
    dt = ctl.dt
    rng = np.random.default_rng(seed)
    x = np.zeros(12)
    x[2], x[5] = 1.0, 2.2
    if full is not None:
        x = full(0.0)[:12].copy()
    rows = {k: [] for k in ("y", "has", "r", "u", "xh", "sg", "sec", "sat", "sw")}
    for k in range(n):
        t = k * dt
        if full is not None:
            r = full(t)
        else:
            pos = (0.0, 0.0, 1.0) if t < 2.0 else (0.6, -0.4, 1.8) if t < 12.0 else (0.0, 0.2, 1.5)
            r = np.array([*pos, 2.2 + 0.12 * t])            # yaw 2.2 -> 4.6 rad: crosses pi
        has = k == 0 or k % 5 != 3                           # every 5th sample lost
        y = x[[0, 1, 2, 5]] + rng.normal(0.0, 1.0, 4) * [0.005, 0.005, 0.005, 0.002]
        y[3] = wrap_pi(float(y[3]))                           # telemetry yaw in (-pi, pi]
        u = ctl.step(y if has else None, r)
        for _ in range(10):
            x = rk4_step(x, u, p, dt / 10)
        for key, v in (("y", y), ("has", has), ("r", r), ("u", u), ("xh", ctl.x_hat.copy()),
                       ("sg", ctl.sigma.copy()), ("sec", ctl.sector),
                       ("sat", ctl.saturated.astype(int)), ("sw", ctl.switches)):
            rows[key].append(v)
    return {k: np.array(v) for k, v in rows.items()}


def _run_c(dll, rec):
    n, r_len = len(rec["u"]), rec["r"].shape[1]
    ys = np.ascontiguousarray(rec["y"], dtype=np.float64)
    has = np.ascontiguousarray(rec["has"], dtype=np.int32)
    rs = np.ascontiguousarray(rec["r"], dtype=np.float64)
    out = {"u": np.zeros((n, 4)), "xh": np.zeros((n, 12)), "sg": np.zeros((n, 4)),
           "sec": np.zeros(n, dtype=np.int32), "sat": np.zeros((n, 4), dtype=np.int32),
           "sw": np.zeros(n, dtype=np.int64 if ctypes.sizeof(ctypes.c_long) == 8 else np.int32)}
    rc = dll.shim_run(n, _ptr(ys, ctypes.c_double), _ptr(has, ctypes.c_int), _ptr(rs, ctypes.c_double),
                      r_len, _ptr(out["u"], ctypes.c_double), _ptr(out["xh"], ctypes.c_double),
                      _ptr(out["sg"], ctypes.c_double), _ptr(out["sec"], ctypes.c_int),
                      _ptr(out["sat"], ctypes.c_int), _ptr(out["sw"], ctypes.c_long))
    assert rc == 0, f"C step failed at step {-rc // 10} with code {-rc % 10}"
    return out


def _compare(rec, out) -> float:
    """Asserts the stated tolerance; returns the worst relative difference."""
    worst = 0.0
    for key in ("u", "xh", "sg"):
        err = np.abs(out[key] - rec[key]) / np.maximum(1.0, np.abs(rec[key]))
        k = int(np.argmax(err.max(axis=1)))
        assert err.max() <= TOL, f"{key} differs at step {k}: C {out[key][k]} vs py {rec[key][k]}"
        worst = max(worst, float(err.max()))
    assert np.array_equal(out["sec"], rec["sec"])
    assert np.array_equal(out["sw"], rec["sw"])
    assert np.array_equal(out["sat"], rec["sat"])
    return worst


@pytest.mark.integration  # runs the C compiler
@pytest.mark.parametrize("which", ["table_pi", "table_p"])
def test_c_step_matches_the_python_core_step_for_step(which, request, tmp_path):
    table = request.getfixturevalue(which)
    rec = _record(table)
    # the sequence exercises what it must
    assert np.any(np.abs(np.diff(rec["y"][:, 3])) > math.pi), "telemetry yaw never wrapped"
    assert rec["sw"][-1] >= 3, "fewer than 3 sector switches"
    assert rec["sat"].any(axis=1).sum() >= 10, "no saturated stretch"
    assert (~rec["has"]).sum() > 300
    assert np.abs(rec["y"][-1, :3] - rec["r"][-1, :3]).max() < 0.1, "the recorded flight is not sane"
    dll = _build(table, tmp_path)
    assert dll.shim_hash().decode() == table.content_hash
    worst = _compare(rec, _run_c(dll, rec))
    print(f"{which}: worst relative difference C vs Python over 2000 steps: {worst:.3g}")


@pytest.mark.integration
def test_c_step_with_the_full_feedforward_reference(table_pi, tmp_path):
    from gs_core.reference import make_scenario

    helix = make_scenario("helix")
    rec = _record(table_pi, 1500, full=lambda t: helix.full(t, table_pi.params), seed=2)
    assert rec["sw"][-1] >= 5
    assert np.abs(rec["y"][:, :3] - rec["r"][:, :3]).max() < 1.0
    dll = _build(table_pi, tmp_path)
    _compare(rec, _run_c(dll, rec))


@pytest.mark.integration
def test_c_step_errors(table_pi, tmp_path):
    dll = _build(table_pi, tmp_path)
    u = np.zeros(4)
    y = np.array([0.0, 0.0, 1.0, 0.0])
    r = np.array([0.0, 0.0, 1.0, 0.0])
    dbl = ctypes.c_double
    step = lambda yy, has, rr, n: dll.shim_step(_ptr(yy, dbl), has, _ptr(rr, dbl), n, _ptr(u, dbl))  # noqa: E731
    dll.shim_reset()
    assert step(y, 0, r, 4) == 2                              # GS_E_NOINIT
    assert step(np.array([0.0, math.nan, 1.0, 0.0]), 1, r, 4) == 3   # GS_E_NONFINITE
    assert step(y, 1, np.array([0.0, 0.0, math.inf, 0.0]), 4) == 3
    assert step(y, 1, r, 5) == 1                              # GS_E_ARG
    assert step(y, 1, r, 4) == 0 and step(y, 0, r, 4) == 0
    ctl = Controller(table_pi)
    ctl.step(y, r)
    assert np.allclose(u, ctl.step(None, r), rtol=1e-12, atol=1e-12)
    for a in (-7.0, -math.pi, 0.0, math.pi, 3 * math.pi + 0.1, 1e6):
        assert dll.shim_wrap(a) == wrap_pi(a)


def test_json_holds_the_table_bit_for_bit(table_pi, tmp_path):
    export_table(table_pi, tmp_path, sources=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gs_table.h", "gs_table.json"]
    d = json.loads((tmp_path / "gs_table.json").read_text())
    assert d["table_hash"] == table_pi.content_hash and d["control"] == "pi"
    assert d["n_sectors"] == 12 and d["nk"] == 16 and d["dt"] == table_pi.dt
    for name in ("psi_star", "K", "L", "K_fixed", "L_fixed"):
        assert np.array_equal(np.array(d[name]), getattr(table_pi, name)), name
    assert d["meta"] == table_pi.meta
    assert d["hysteresis"] == table_pi.meta["schedule"]["hysteresis"]
    assert d["limits"]["upper"] == list(table_pi.limits.upper)
    # rebuilding a GainTable from the JSON gives the same content hash
    t2 = GainTable(**{k: np.array(d[k]) for k in ("psi_star", "K", "L", "K_fixed", "L_fixed")},
                   meta=d["meta"])
    assert t2.content_hash == table_pi.content_hash
    h = (tmp_path / "gs_table.h").read_text()
    assert f'#define GS_TABLE_HASH "{table_pi.content_hash}"' in h
    assert "static const double GS_K[GS_N_SECTORS][4][GS_NK]" in h


def test_gsq_export_cli(table_p, tmp_path, capsys):
    path = tmp_path / "table.npz"
    table_p.save(path)
    out = tmp_path / "fw"
    assert gsq(["export", "--table", str(path), "--out", str(out)]) == 0
    assert {p.name for p in out.iterdir()} == {"gs_table.h", "gs_table.json", "gs_step.c", "gs_step.h"}
    assert "P, 12 sectors" in capsys.readouterr().out
    assert gsq(["export", "--table", str(tmp_path / "missing.npz"), "--out", str(out)]) == 2
    assert "not found" in capsys.readouterr().err
