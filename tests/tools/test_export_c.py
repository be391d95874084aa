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

Vehicle-profile tables (``gsq design --vehicle-profile``, here PX4 SIH's shipped profile)
export too: the same recorded-sequence comparison with the profile model as the plant (every
channel's own transport delay), with and without ``--preview``: stated tolerance 1e-12 absolute
on every command, estimate and integrator component, identical sectors, switches and saturation
flags; measured here 5.2e-14 (position steps) and 2.2e-13 (the helix with preview), not 0: the
profile step's observer sums six innovation terms in another order than numpy and its tilt scale
uses libm's hypot (docs/backend.md). Against the runtime backend (gs_cstep.CController) on the
same inputs the exported step gives the same bits, and the exported GS_TABLE equals, field for
field and bit for bit, the gs_table_t that backend builds for the same table and options. A
profile table the C step cannot run is refused by ``gsq export`` with exit code 2.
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

int shim_run(int n, int ny, const double *ys, const int *has_y, const double *rs, int r_len,
             double *us, double *xh, double *sg, int *sec, int *sat, long *sw)
{
    int k, i, rc;
    gs_reset(&ctl, &GS_TABLE);
    for (k = 0; k < n; k++) {
        rc = gs_step(&ctl, has_y[k] ? ys + (size_t)ny * k : NULL, rs + (size_t)r_len * k, r_len,
                     us + 4 * k);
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
const gs_table_t *shim_table(void) { return &GS_TABLE; }
double shim_wrap(double a) { return gs_wrap_pi(a); }
"""


def _compiler() -> str:
    for cc in ("cc", "gcc", "clang"):
        if shutil.which(cc):
            return cc
    pytest.skip("no C compiler (cc, gcc or clang) on PATH")


def _build(table: GainTable, tmp_path, preview: bool = False) -> ctypes.CDLL:
    out = tmp_path / "export"
    export_table(table, out, source="test", preview=preview)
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
    dll.shim_table.restype = ctypes.c_void_p
    return dll


def _ptr(a: np.ndarray, ctype):
    return a.ctypes.data_as(ctypes.POINTER(ctype))


def _record(table: GainTable, n: int = 2000, *, full=None, seed: int = 0, preview: bool = False):
    """A closed loop of the Python core against the nonlinear model (RK4, 10 substeps): (4.4),
    or for a profile table the profile model with every channel's own transport delay (the
    command sent delay_steps[i] steps before), measured y = (x, y, z, theta, phi, psi)."""
    ctl = Controller(table, feedback="output", scheduler="sector", preview=preview)
    prof = table.model_kind == "profile"
    model, p = table.model, table.params
    dt = ctl.dt
    ahead = ctl.preview_s if preview else 0.0
    delays = model.delay_steps if prof else (0, 0, 0, 0)
    sent = [ctl.u.copy()] * (max(delays) + 1)              # the commands sent, newest last
    rng = np.random.default_rng(seed)
    x = np.zeros(12)
    x[2], x[5] = 1.0, 2.2
    if full is not None:
        x = full(0.0)[:12].copy()
    rows = {k: [] for k in ("y", "has", "r", "u", "xh", "sg", "sec", "sat", "sw")}
    for k in range(n):
        t = k * dt
        if full is not None:
            r = full(t + ahead)
        else:
            pos = (0.0, 0.0, 1.0) if t < 2.0 else (0.6, -0.4, 1.8) if t < 12.0 else (0.0, 0.2, 1.5)
            r = np.array([*pos, 2.2 + 0.12 * t])            # yaw 2.2 -> 4.6 rad: crosses pi
        has = k == 0 or k % 5 != 3                           # every 5th sample lost
        if prof:
            y = x[:6] + rng.normal(0.0, 1.0, 6) * [0.005, 0.005, 0.005, 0.002, 0.002, 0.002]
        else:
            y = x[[0, 1, 2, 5]] + rng.normal(0.0, 1.0, 4) * [0.005, 0.005, 0.005, 0.002]
        y[-1] = wrap_pi(float(y[-1]))                         # telemetry yaw in (-pi, pi]
        u = ctl.step(y if has else None, r)
        if prof:
            sent = sent[1:] + [u]
            u_applied = np.array([sent[-1 - d][i] for i, d in enumerate(delays)])
            for _ in range(10):
                x = model.rk4_step(x, u_applied, dt / 10)
        else:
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
    rc = dll.shim_run(n, ys.shape[1], _ptr(ys, ctypes.c_double), _ptr(has, ctypes.c_int),
                      _ptr(rs, ctypes.c_double), r_len, _ptr(out["u"], ctypes.c_double),
                      _ptr(out["xh"], ctypes.c_double),
                      _ptr(out["sg"], ctypes.c_double), _ptr(out["sec"], ctypes.c_int),
                      _ptr(out["sat"], ctypes.c_int), _ptr(out["sw"], ctypes.c_long))
    assert rc == 0, f"C step failed at step {-rc // 10} with code {-rc % 10}"
    return out


def _compare(rec, out, tol: float = TOL, relative: bool = True) -> float:
    """Asserts the tolerance (relative: |d| / max(1, |py|), else absolute); returns the worst
    difference."""
    worst = 0.0
    for key in ("u", "xh", "sg"):
        err = np.abs(out[key] - rec[key])
        if relative:
            err = err / np.maximum(1.0, np.abs(rec[key]))
        k = int(np.argmax(err.max(axis=1)))
        assert err.max() <= tol, f"{key} differs at step {k}: C {out[key][k]} vs py {rec[key][k]}"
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


# ------------------------------------------------------------------ vehicle-profile tables
#: the stated tolerance of an exported profile table against the Python core (absolute)
TOL_PROFILE = 1e-12


@pytest.fixture(scope="module")
def table_px4():
    """A PI table of the PX4 SIH profile (gsq design --vehicle-profile px4-sih; about 3 s): its
    channels' delays differ (5, 5, 5, 7 steps), so the step holds the shorter ones back."""
    from gs_core.config import Config
    from gs_core.design import build_table
    from gs_core.vehicle_profile import resolve_profile

    return build_table(Config(), profile=resolve_profile("px4-sih"))[0]


def _cstep_or_skip():
    """gs_cstep's compiled module (its ffi and the CController), or skip saying why not."""
    import gs_cstep

    why = gs_cstep.available()
    if why:
        pytest.skip(f"C step backend unavailable: {why}")
    from gs_cstep import _cstep

    return _cstep.ffi, gs_cstep.CController


@pytest.mark.integration  # runs the C compiler
@pytest.mark.parametrize("preview", [False, True], ids=["steps", "helix-preview"])
def test_a_profile_table_exports_and_matches_the_python_core(preview, table_px4, tmp_path):
    from gs_core.reference import make_scenario

    if preview:  # the helix given ahead by the delay, as gsq fly flies a profile table
        helix = make_scenario("helix")
        rec = _record(table_px4, 1500, full=lambda t: helix.full(t, table_px4.model.params),
                      seed=2, preview=True)
    else:
        rec = _record(table_px4, 1500, seed=1)
        assert rec["sat"].any(axis=1).sum() >= 10, "no saturated stretch"
    assert rec["y"].shape[1] == 6 and (~rec["has"]).sum() > 250
    assert rec["sw"][-1] >= 3, "fewer than 3 sector switches"
    assert np.any(np.abs(np.diff(rec["y"][:, 5])) > math.pi), "telemetry yaw never wrapped"
    assert np.isfinite(rec["xh"]).all()
    assert np.abs(rec["y"][-1, :3] - rec["r"][-1, :3]).max() < 0.5, "the recorded flight is not sane"
    dll = _build(table_px4, tmp_path, preview=preview)
    assert dll.shim_hash().decode() == table_px4.content_hash
    h = (tmp_path / "export" / "gs_table.h").read_text()
    assert "GS_MODEL_PROFILE, /* model */" in h and '#define GS_PROFILE_NAME "px4-sih"' in h
    assert f"#define GS_PREVIEW {int(preview)}" in h and "#define GS_N_DELAY 7" in h
    out = _run_c(dll, rec)
    worst = _compare(rec, out, tol=TOL_PROFILE, relative=False)
    print(f"px4-sih preview={preview}: worst |C - Python| over {len(rec['u'])} steps: {worst:.3g}")
    # and the runtime backend on the same inputs: the same source and table, so the same bits
    import gs_cstep

    if gs_cstep.available():
        print(f"(runtime backend not compared: {gs_cstep.available()})")
        return
    c = gs_cstep.CController(table_px4, feedback="output", scheduler="sector", preview=preview)
    for k, (y, has, r) in enumerate(zip(rec["y"], rec["has"], rec["r"])):
        assert np.array_equal(c.step(y if has else None, r), out["u"][k]), k
        assert np.array_equal(c.x_hat, out["xh"][k]) and np.array_equal(c.sigma, out["sg"][k]), k


def _field_bytes(ffi, t, name: str, sizes: dict) -> bytes:
    """The bytes of gs_table_t field ``name`` of ``t`` (gs_table_t *); for a pointer, of what it
    points to (sizes: doubles per array field)."""
    ftype = dict(ffi.typeof(t).item.fields)[name].type
    v = getattr(t, name)
    if name == "hash":
        return ffi.string(v)
    if ftype.kind == "pointer":
        return bytes(ffi.buffer(v, 8 * sizes[name]))
    return bytes(ffi.buffer(ffi.addressof(t[0], name), ffi.sizeof(ftype)))


@pytest.mark.integration  # runs the C compiler
@pytest.mark.parametrize("which", ["table_px4", "table_px4-preview", "table_p"])
def test_the_exported_table_is_the_struct_the_runtime_backend_builds(which, request, tmp_path):
    from gs_cstep.controller import TABLE_FIELDS

    ffi, CController = _cstep_or_skip()
    preview = which.endswith("-preview")
    table = request.getfixturevalue(which.removesuffix("-preview"))
    assert tuple(f for f, _ in ffi.typeof("gs_table_t").fields) == TABLE_FIELDS
    dll = _build(table, tmp_path, preview=preview)
    exported = ffi.cast("gs_table_t *", dll.shim_table())
    runtime = CController(table, feedback="output", scheduler="sector", preview=preview)._table_c
    n, nk, ny = table.n_sectors, table.K.shape[2], table.L.shape[2]
    sizes = {"psi_star": n, "K": n * 4 * nk, "L": n * 12 * ny, "K_fixed": 4 * nk, "L_fixed": 12 * ny}
    for name in TABLE_FIELDS:
        assert _field_bytes(ffi, exported, name, sizes) == _field_bytes(ffi, runtime, name, sizes), name
    prof = table.model_kind == "profile"
    assert exported.model == (1 if prof else 0) and exported.ny == (6 if prof else 4)
    assert exported.preview == int(preview) and exported.n_delay == (7 if prof else 0)


def test_a_profile_table_json_carries_the_struct_and_the_profile(table_px4, tmp_path):
    from gs_cstep.controller import table_fields

    export_table(table_px4, tmp_path, sources=False, preview=True)
    d = json.loads((tmp_path / "gs_table.json").read_text())
    f = table_fields(Controller(table_px4, feedback="output", scheduler="sector", preview=True))
    assert d["format_version"] == 5 and d["ny"] == 6 and d["nk"] == 16
    for name in ("dt", "g", "drag", "sector_width", "keep", "psi_fixed"):
        assert d[name] == f[name], name
    assert d["limits"]["lower"] == f["u_lo"] and d["limits"]["upper"] == f["u_hi"]
    assert d["limits"]["max_tilt"] == f["max_tilt"] and d["limits"]["brake"] == f["brake"]
    m = d["model"]
    assert m["kind"] == "profile" and m["preview"] is True and m["preview_s"] == 7 * table_px4.dt
    for name in ("coef", "n_delay", "hold", "max_yaw_offset"):
        assert m[name] == f[name], name
    assert m["delay_steps"] == [5, 5, 5, 7] and m["hold"] == [2, 2, 2, 0]
    for name in ("psi_star", "K", "L", "K_fixed", "L_fixed"):
        assert np.array_equal(np.array(d[name]), f[name]), name
    assert np.array(d["L"]).shape == (12, 12, 6)
    assert d["profile"]["name"] == "px4-sih" and d["profile"] == table_px4.profile.to_dict()
    assert d["profile"]["yaw"]["delay"] == table_px4.profile.yaw.delay
    assert d["meta"] == table_px4.meta and d["table_hash"] == table_px4.content_hash
    # the drag the step uses is the profile model's (the table's params plus the profile's)
    assert d["drag"][0] == table_px4.model.params.drag[0] != d["params"]["k1"] / d["params"]["m"]
    h = (tmp_path / "gs_table.h").read_text()
    assert "static const double GS_L[GS_N_SECTORS][12][GS_TABLE_NY]" in h
    assert "#define GS_TABLE_NY 6" in h and "#define GS_PREVIEW_S 0.07" in h


def _too_long_a_delay(table: GainTable) -> GainTable:
    """The px4-sih table with its yaw delay set to 0.7 s (70 steps, beyond GS_MAX_DELAY): a
    table the C step cannot run (the gains stay px4-sih's: designing a 70-step profile takes
    over half a minute, and the refusal does not look at the gains)."""
    import copy

    meta = copy.deepcopy(table.meta)
    meta["model"]["profile"]["yaw"]["delay"] = 0.7
    meta["model"]["delay_steps"][3] = 70
    t = GainTable(**{k: getattr(table, k) for k in ("psi_star", "K", "L", "K_fixed", "L_fixed")},
                  meta=meta)
    assert t.model.n_delay == 70
    return t


def test_gsq_export_of_profile_tables(table_px4, table_p, tmp_path, capsys):
    path = tmp_path / "px4.npz"
    table_px4.save(path)
    out = tmp_path / "fw"
    assert gsq(["export", "--table", str(path), "--out", str(out), "--preview"]) == 0
    assert {p.name for p in out.iterdir()} == {"gs_table.h", "gs_table.json", "gs_step.c", "gs_step.h"}
    said = capsys.readouterr().out
    assert "PI, 12 sectors" in said and "vehicle profile 'px4-sih', delay 7 steps, preview on" in said
    assert json.loads((out / "gs_table.json").read_text())["model"]["preview"] is True
    # a delay beyond the C step's input history: one line, exit 2, nothing written
    slow = tmp_path / "slow.npz"
    _too_long_a_delay(table_px4).save(slow)
    assert gsq(["export", "--table", str(slow), "--out", str(tmp_path / "slow")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("gsq export: error: cannot export this table:") and "Traceback" not in err
    assert "at most 64 steps" in err and "needs 70" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "slow").exists()
    # --preview is a profile table's option
    thesis = tmp_path / "thesis.npz"
    table_p.save(thesis)
    assert gsq(["export", "--table", str(thesis), "--out", str(tmp_path / "t"), "--preview"]) == 2
    assert "preview is for a vehicle-profile table" in capsys.readouterr().err
