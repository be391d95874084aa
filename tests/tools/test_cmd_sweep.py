"""``gsq sweep``: spec checks, determinism, resume, reproducing commands, outputs."""
from __future__ import annotations

import csv
import json
import shlex

import pytest

from tools.cli import main
from tools.sweep_spec import SpecError, parse_spec

SPEC = """
[sweep]
seed = 3
repeat = 2
[fixed]
scenario = "lissajous"
duration = 0.5
[grid]
scheduler = ["sector", "interp"]
[random]
wind_x = { dist = "uniform", low = -1.0, high = 1.0 }
mass_error = { dist = "normal", mean = 0.0, std = 0.1 }
noise_pos = { dist = "choice", values = [0.0, 0.02] }
[success]
rmse_pos_m = 0.5
[plot]
x = "scheduler"
y = "wind_x"
bins = 3
worst = 3
"""


def _write(tmp_path, text=SPEC, name="spec.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_same_spec_and_seed_give_the_same_table_and_commands_reproduce(tmp_path, capsys):
    spec = _write(tmp_path)
    for d in ("a", "b"):
        assert main(["sweep", str(spec), "--out", str(tmp_path / d), "--scheduler", "inline",
                     "--quiet"]) == 0
    a, b = (tmp_path / d / "sweep.csv" for d in ("a", "b"))
    assert a.read_bytes() == b.read_bytes()
    rows = _rows(a)
    assert len(rows) == 4 and [r["case"] for r in rows] == ["0", "1", "2", "3"]
    assert {r["scheduler"] for r in rows} == {"sector", "interp"}
    assert len({r["wind_x"] for r in rows}) == 4  # drawn per case
    assert len({r["seed"] for r in rows}) == 4    # each case its own noise seed
    for name in ("success_rate.png", "rmse.png", "oscillation.png", "worst.md"):
        assert (tmp_path / "a" / name).stat().st_size > 0
    assert rows[0]["command"] in (tmp_path / "a" / "worst.md").read_text() or \
        any(r["command"] in (tmp_path / "a" / "worst.md").read_text() for r in rows)
    # the command of a row reproduces its metrics exactly
    r = rows[3]
    out = tmp_path / "one.json"
    argv = shlex.split(r["command"])[1:]
    assert argv[0] == "simulate"
    main(argv + ["--json", str(out), "--quiet"])
    m = json.loads(out.read_text())
    for k in ("rmse_pos_m", "max_pos_err_m", "final_yaw_err_rad", "max_tilt_deg"):
        assert repr(m[k]) == r[k]
    assert m["model_error"] == {"mass": float(r["mass_error"])}


def test_a_different_seed_gives_different_draws(tmp_path):
    spec = _write(tmp_path)
    other = _write(tmp_path, SPEC.replace("seed = 3", "seed = 4"), "other.toml")
    outs = []
    for s, d in ((spec, "a"), (other, "b")):
        main(["sweep", str(s), "--out", str(tmp_path / d), "--dry-run"])
    # dry runs list commands only; compare the case keys
    from tools.sweep_spec import load_spec

    ka = [c.key for c in load_spec(spec).cases()]
    kb = [c.key for c in load_spec(other).cases()]
    assert ka != kb and len(set(ka)) == 4


def test_an_interrupted_sweep_resumes_where_it_stopped(tmp_path, monkeypatch):
    spec = _write(tmp_path)
    out = tmp_path / "o"
    from tools import sweep

    calls = []
    real = sweep.run_task

    def counting(task):
        calls.append(len(task[1]))
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(sweep, "run_task", counting)
    assert main(["sweep", str(spec), "--out", str(out), "--scheduler", "inline", "--quiet"]) == 130
    lines = (out / "runs.jsonl").read_text().splitlines()
    assert len(lines) == sum(calls[:1])  # the first task's rows were kept
    with open(out / "runs.jsonl", "a") as fh:
        fh.write('{"key": "cut sh')  # a line cut short by the interruption
    calls.clear()
    monkeypatch.setattr(sweep, "run_task", real)
    ran = []
    monkeypatch.setattr(sweep, "run_task", lambda task: ran.append(len(task[1])) or real(task))
    assert main(["sweep", str(spec), "--out", str(out), "--scheduler", "inline", "--quiet"]) == 0
    assert sum(ran) == 4 - len(lines)
    fresh = tmp_path / "fresh"
    monkeypatch.setattr(sweep, "run_task", real)
    assert main(["sweep", str(spec), "--out", str(fresh), "--scheduler", "inline", "--quiet"]) == 0
    assert (out / "sweep.csv").read_bytes() == (fresh / "sweep.csv").read_bytes()


@pytest.mark.parametrize("text, match", [
    ("[grid]\nbogus = [1]", "unknown parameter 'bogus'"),
    ("[grid]\nscheduler = \"sector\"", "non-empty list"),
    ("[grid]\nscheduler = [\"nope\"]", "not one of"),
    ("[random]\nwind_x = { dist = \"gamma\", k = 1 }", "unknown dist 'gamma'"),
    ("[random]\nwind_x = { dist = \"uniform\", low = 1.0, high = 0.0 }", "low must be < high"),
    ("[random]\nwind_x = { dist = \"normal\", mean = 0.0 }", "takes mean, std"),
    ("[random]\nscheduler = { dist = \"uniform\", low = 0, high = 1 }", "not a number"),
    ("[fixed]\nwind_x = 1.0\n[grid]\nwind_x = [1.0]", "both"),
    ("[success]\nrmse = 1.0", "unknown metric"),
    ("[plot]\nx = \"wind_x\"", "not a parameter"),
    ("[sweep]\nrepeat = 0", "repeat must be"),
    ("[weird]\na = 1", "unknown section"),
])
def test_bad_specs_are_clear_errors(text, match):
    with pytest.raises(SpecError, match=match):
        parse_spec(__import__("tomllib").loads(text))


def test_bad_spec_file_is_one_line_exit_2(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "missing.toml")]) == 2
    assert "spec file not found" in capsys.readouterr().err
    bad = _write(tmp_path, "[grid\n")
    assert main(["sweep", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "not valid TOML" in err and "Traceback" not in err


def test_a_case_that_cannot_run_is_an_error_row_and_exit_1(tmp_path, capsys):
    spec = _write(tmp_path, '[fixed]\nduration = 0.2\n[grid]\npsi_tol = [0.5236, 0.3]\n')
    out = tmp_path / "o"
    assert main(["sweep", str(spec), "--out", str(out), "--scheduler", "inline", "--quiet"]) == 1
    rows = _rows(out / "sweep.csv")
    assert rows[0]["error"] == "" and rows[0]["success"] == "True"
    assert rows[1]["error"] and rows[1]["success"] == "False"
    assert "could not run" in capsys.readouterr().err


def test_the_example_spec_of_the_docs_expands():
    from pathlib import Path

    from tools.sweep_spec import load_spec

    spec = load_spec(Path(__file__).resolve().parents[2] / "docs" / "sweep.example.toml")
    cases = spec.cases()
    assert len(cases) == 1000 and len({c.key for c in cases}) == 1000
    assert spec.plot["x"] == "psi_tol" and spec.success == {"rmse_pos_m": 2.55}
