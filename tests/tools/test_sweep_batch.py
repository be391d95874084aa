"""``gsq sweep`` batched vs one at a time: the same table but for the engine column; what cannot
be batched runs one at a time and says so."""
from __future__ import annotations

import csv

import pytest

import gs_cstep

from tools.cli import main

SPEC = """
[sweep]
seed = 11
repeat = 3
[fixed]
scenario = "lissajous"
duration = 0.6
[grid]
scheduler = ["sector", "exact"]
feedback = ["output", "state"]
[random]
wind_x = { dist = "uniform", low = -3.0, high = 3.0 }
mass_error = { dist = "normal", mean = 0.0, std = 0.3 }
noise_pos = { dist = "choice", values = [0.0, 0.05] }
x_hat_error_pos = { dist = "uniform", low = 0.0, high = 1.0 }
"""


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _both_engines(tmp_path, spec_text):
    """The sweep of ``spec_text`` batched (out dir b) and one at a time (s): their rows."""
    spec = tmp_path / "spec.toml"
    spec.write_text(spec_text)
    for d, extra in (("b", []), ("s", ["--no-batch"])):
        assert main(["sweep", str(spec), "--out", str(tmp_path / d), "--scheduler", "inline",
                     "--quiet", *extra]) == 0
    return _rows(tmp_path / "b" / "sweep.csv"), _rows(tmp_path / "s" / "sweep.csv")


@pytest.mark.parametrize("rk4", ["c", "numpy"])
def test_batched_sweep_equals_one_at_a_time(tmp_path, monkeypatch, rk4):
    """With the C RK4 (batch and plant) and with numpy's (GSQ_CSTEP_DISABLE=1)."""
    if rk4 == "numpy":
        monkeypatch.setenv(gs_cstep.DISABLE_ENV, "1")
    else:
        monkeypatch.delenv(gs_cstep.DISABLE_ENV, raising=False)
        if gs_cstep.available():
            pytest.skip(f"C step: {gs_cstep.available()}")
    b, s = _both_engines(tmp_path, SPEC)
    assert len(b) == 12
    assert {r["engine"] for r in b} == {"batch"} and {r["engine"] for r in s} == {"single"}
    for rb, rs in zip(b, s):
        rb.pop("engine"), rs.pop("engine")
        assert rb == rs


def test_a_vehicle_profile_runs_one_at_a_time_and_the_table_says_so(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text('[fixed]\nscenario = "hover"\nduration = 0.3\n'
                    '[grid]\nvehicle_profile = ["gsq-vehicle-ideal"]\nwind_y = [0.0, 0.5]\n')
    out = tmp_path / "o"
    assert main(["sweep", str(spec), "--out", str(out), "--scheduler", "inline", "--quiet"]) == 0
    rows = _rows(out / "sweep.csv")
    assert [r["engine"] for r in rows] == ["single", "single"]
    assert all(r["error"] == "" for r in rows)


TILT_SPEC = """
[sweep]
seed = 5
repeat = 2
[fixed]
scenario = "lissajous"
duration = 12.5
[random]
wind_x = { dist = "uniform", low = -1.0, high = 1.0 }
[success]
tilt_oscillation = 0
tilt_oscillation_amp_deg = 1000.0
[plot]
x = "wind_x"
y = "duration"
"""


def test_the_tilt_verdict_is_in_the_table_as_simulate_gives_it(tmp_path):
    """``tilt_oscillation`` flattened into columns (long enough runs for a verdict: two 6 s
    windows), the same batched and one at a time, equal to ``gsq simulate``'s metrics, and
    usable as a [success] bound and in the heat maps."""
    import json
    import shlex

    from tools.sweep import FLAT_DICTS

    b, s = _both_engines(tmp_path, TILT_SPEC)
    assert [r["engine"] for r in b] == ["batch", "batch"]
    assert (tmp_path / "b" / "oscillation.png").stat().st_size > 0
    verdict, fields = FLAT_DICTS["tilt_oscillation"]
    cols = ["tilt_oscillation", *(f"tilt_oscillation_{f}" for f in fields)]
    for rb, rs in zip(b, s):
        assert {c: rb[c] for c in cols} == {c: rs[c] for c in cols}
        out = tmp_path / f"{rb['case']}.json"
        assert main(shlex.split(rb["command"])[1:] + ["--json", str(out), "--quiet"]) == 0
        osc = json.loads(out.read_text())["tilt_oscillation"]
        assert osc[verdict] in (True, False)  # a verdict: the run spans two windows
        assert rb["tilt_oscillation"] == str(osc[verdict])
        for f in fields:
            assert rb[f"tilt_oscillation_{f}"] == ("" if osc[f] is None else repr(osc[f]))
        assert rb["success"] == str(not osc[verdict])
    assert "axis" not in b[0] and "tilt_oscillation_reason" not in b[0]


C_SPEC = """
[sweep]
seed = 7
repeat = 2
[fixed]
scenario = "lissajous"
duration = 0.6
step_backend = "c"
[grid]
scheduler = ["sector", "fixed"]
feedback = ["output", "state"]
[random]
wind_x = { dist = "uniform", low = -3.0, high = 3.0 }
mass_error = { dist = "normal", mean = 0.0, std = 0.3 }
noise_pos = { dist = "choice", values = [0.0, 0.05] }
x_hat_error_pos = { dist = "uniform", low = 0.0, high = 1.0 }
"""


def test_a_c_step_sweep_batched_equals_one_at_a_time_and_gsq_simulate(tmp_path, monkeypatch):
    """``step_backend = "c"``: the batch steps the C step run by run (sim.batch's C core), the
    table equals the one-at-a-time table, and a row's command (``gsq simulate --step-backend
    c``) gives its numbers bit for bit."""
    import json
    import shlex

    monkeypatch.delenv(gs_cstep.DISABLE_ENV, raising=False)
    if gs_cstep.available():
        pytest.skip(f"C step: {gs_cstep.available()}")
    b, s = _both_engines(tmp_path, C_SPEC)
    assert len(b) == 8 and {r["engine"] for r in b} == {"batch"}
    for rb, rs in zip(b, s):
        assert rb.pop("engine") == "batch" and rs.pop("engine") == "single"
        assert rb == rs
    for r in (b[0], b[-1]):
        assert "--step-backend=c" in r["command"]
        out = tmp_path / f"{r['case']}.json"
        assert main(shlex.split(r["command"])[1:] + ["--json", str(out), "--quiet"]) == 0
        m = json.loads(out.read_text())
        for k in ("rmse_pos_m", "max_pos_err_m", "final_yaw_err_rad", "max_tilt_deg", "lag_m",
                  "u_peak", "saturated_frac"):
            got = [r[f"{k}_{i}"] for i in range(4)] if isinstance(m[k], list) else r[k]
            assert got == ([repr(v) for v in m[k]] if isinstance(m[k], list) else repr(m[k]))


def test_without_the_c_module_a_c_step_sweep_says_why_and_auto_runs_numpy(tmp_path,
                                                                           monkeypatch):
    """``step_backend = "c"`` where the C step is unavailable: every case an error row with the
    reason ``gsq simulate --step-backend c`` gives (exit 1); ``auto`` batches the numpy core."""
    monkeypatch.setenv(gs_cstep.DISABLE_ENV, "1")
    spec = tmp_path / "spec.toml"
    spec.write_text(C_SPEC)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "c"), "--scheduler", "inline",
                 "--quiet"]) == 1
    rows = _rows(tmp_path / "c" / "sweep.csv")
    assert all("--step-backend c" in r["error"] and "GSQ_CSTEP_DISABLE" in r["error"]
               for r in rows)
    b, s = _both_engines(tmp_path, C_SPEC.replace('step_backend = "c"', 'step_backend = "auto"'))
    assert {r["engine"] for r in b} == {"batch"}
    for rb, rs in zip(b, s):
        rb.pop("engine"), rs.pop("engine")
        assert rb == rs
