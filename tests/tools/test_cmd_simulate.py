"""End-to-end tests of ``gsq simulate`` through tools.cli.main."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tools import cmd_simulate
from tools.cli import main

REQUIRED_KEYS = {
    "scenario", "scheduler", "control", "feedback", "psi_tol", "duration_s", "diverged",
    "rmse_pos_m", "rmse_x_m", "rmse_y_m", "rmse_z_m", "rmse_yaw_rad", "max_pos_err_m",
    "final_pos_err_m", "final_yaw_err_rad", "switches", "u_peak", "u_jump_max",
    "observer_err_at_3s", "wall_s", "realtime_factor", "diverged_reason", "feedforward", "seed",
}


def _json(path):
    text = path.read_text()
    for bad in ("NaN", "Infinity"):
        assert bad not in text
    return json.loads(text)


def _one_line_error(capsys, rc):
    err = capsys.readouterr().err
    assert rc == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("gsq simulate: error: ")
    assert "Traceback" not in err
    return lines[0]


def test_simulate_end_to_end_writes_json_and_png(tmp_path, capsys):
    out, png = tmp_path / "out.json", tmp_path / "out.png"
    rc = main(["simulate", "--scenario", "lissajous", "--scheduler", "sector", "--psi-tol", "0.5236",
               "--control", "pi", "--feedback", "output", "--duration", "4", "--json", str(out),
               "--plot", str(png), "--seed", "1", "--x-hat-error", "0.5,0.2",
               "--noise", "0.02,0.01"])
    assert rc == 0
    summary = capsys.readouterr().out
    assert "lissajous" in summary and "ok" in summary
    assert 3 <= len(summary.splitlines()) <= 8
    m = _json(out)
    assert REQUIRED_KEYS <= set(m)
    assert m["scenario"] == "lissajous" and m["scheduler"] == "sector"
    assert m["control"] == "pi" and m["feedback"] == "output" and m["seed"] == 1
    assert m["psi_tol"] == pytest.approx(math.pi / 6)
    assert m["duration_s"] == 4.0 and m["diverged"] is False and m["diverged_reason"] is None
    assert m["observer_err_at_3s"] < 0.05
    assert len(m["u_peak"]) == 4 and len(m["u_jump_max"]) == 4
    assert m["x_hat0_error"][:6] == [0.5, 0.5, 0.5, 0.0, 0.0, 0.2]
    assert m["output_noise"] == [0.02, 0.02, 0.02, 0.01]
    assert m["scenario_params"]["time_scale"] == 0.2
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_state_feedback_p_with_overrides_and_wind(tmp_path, capsys):
    out = tmp_path / "m.json"
    rc = main(["simulate", "--scenario", "circle", "--set", "radius=3", "--set", "period=30",
               "--control", "p", "--feedback", "state", "--scheduler", "interp", "--duration", "3",
               "--wind", "0.2,0,0", "--wu", "0.01", "--json", str(out), "--quiet"])
    assert rc == 0
    assert capsys.readouterr().out == ""
    m = _json(out)
    assert m["scenario_params"]["radius"] == 3.0 and m["scenario_params"]["period"] == 30.0
    assert m["control"] == "p" and m["feedback"] == "state" and m["scheduler"] == "interp"
    assert m["wind"] == [0.2, 0.0, 0.0]
    assert m["observer_err_at_3s"] is None


def test_scenario_file_and_set_precedence(tmp_path):
    scen = tmp_path / "scen.toml"
    scen.write_text('scenario = "helix"\nturns = 2.0\nradius = 4.0\n')
    out = tmp_path / "m.json"
    rc = main(["simulate", "--scenario-file", str(scen), "--set", "radius=2.5", "--duration", "2",
               "--feedback", "state", "--json", str(out), "--quiet"])
    assert rc == 0
    m = _json(out)
    assert m["scenario"] == "helix"
    assert m["scenario_params"]["turns"] == 2.0 and m["scenario_params"]["radius"] == 2.5


def test_csv_reference(tmp_path):
    csv = tmp_path / "ref.csv"
    t = np.linspace(0.0, 4.0, 81)
    rows = ["t,x,y,z,psi"] + [f"{a},{0.5 * a},0,2,{0.1 * a}" for a in t]
    csv.write_text("\n".join(rows) + "\n")
    out = tmp_path / "m.json"
    rc = main(["simulate", "--reference", str(csv), "--feedback", "state", "--feedforward",
               "--json", str(out), "--quiet"])
    assert rc == 0
    m = _json(out)
    assert m["scenario"] == "csv" and m["duration_s"] == 4.0 and m["feedforward"] is True
    assert m["max_pos_err_m"] < 0.2


def test_saved_table_sets_the_control_mode(tmp_path, table_p):
    path = tmp_path / "table.npz"
    table_p.save(path)
    out = tmp_path / "m.json"
    rc = main(["simulate", "--table", str(path), "--scenario", "hover", "--duration", "1",
               "--json", str(out), "--quiet"])
    assert rc == 0
    m = _json(out)
    assert m["control"] == "p" and m["table_hash"] == table_p.content_hash


def test_json_to_stdout_and_determinism(capsys):
    argv = ["simulate", "--scenario", "circle-tangent", "--duration", "2", "--noise", "0.02,0.01",
            "--seed", "5", "--quiet", "--json", "-"]
    assert main(argv) == 0
    a = json.loads(capsys.readouterr().out)
    assert main(argv) == 0
    b = json.loads(capsys.readouterr().out)
    for k in ("wall_s", "realtime_factor"):
        a.pop(k), b.pop(k)
    assert a == b


def test_diverged_run_exits_1_with_reason_and_clean_json(tmp_path, capsys):
    out = tmp_path / "m.json"
    cfg = tmp_path / "no_tilt.toml"  # the thesis' model as printed: no tilt limit
    cfg.write_text("[limits]\nmax_tilt = inf\n")
    rc = main(["simulate", "--scenario", "lissajous", "--set", "time_scale=1", "--duration", "3",
               "--feedback", "state", "--control", "p", "--config", str(cfg), "--json", str(out)])
    assert rc == 1
    assert "DIVERGED" in capsys.readouterr().out
    m = _json(out)
    assert m["diverged"] is True and m["diverged_reason"]


def test_refused_schedule_is_exit_2_unless_forced(tmp_path, capsys):
    # two sectors of pi: worst deviation pi/2 > delta_crit ~ 0.64
    rc = main(["simulate", "--scenario", "hover", "--psi-tol", str(math.pi), "--duration", "1",
               "--feedback", "state"])
    line = _one_line_error(capsys, rc)
    assert "delta_crit" in line and "--force" in line
    out = tmp_path / "m.json"
    rc = main(["simulate", "--scenario", "hover", "--psi-tol", str(math.pi), "--duration", "1",
               "--feedback", "state", "--force", "--json", str(out), "--quiet"])
    assert rc == 0
    assert "forced" in _json(out)["schedule_warning"]


@pytest.mark.parametrize("argv", [
    ["--noise", "a,b"],
    ["--noise", "0.1,0.2,0.3"],
    ["--wind", "1,2"],
    ["--x-hat-error", "1,2,3"],
    ["--set", "radius"],
    ["--set", "nope=3"],
    ["--set", "radius=abc"],
    ["--scenario", "nope"],
    ["--psi-tol", "0.7"],
    ["--duration", "-1"],
    ["--plant-rate", "250"],
    ["--reference", "/nonexistent/ref.csv"],
    ["--table", "/nonexistent/table.npz"],
    ["--config", "/nonexistent/cfg.toml"],
    ["--scenario-file", "/nonexistent/scen.toml"],
    ["--json", "/nonexistent/dir/out.json"],
    ["--reference", "ref.csv", "--scenario", "helix"],
])
def test_bad_options_are_one_line_exit_2(argv, capsys):
    rc = main(["simulate", "--duration", "1", *argv] if "--duration" not in argv
              else ["simulate", *argv])
    _one_line_error(capsys, rc)


def test_table_conflicts_are_user_errors(tmp_path, table_p, capsys):
    path = tmp_path / "table.npz"
    table_p.save(path)
    for extra in (["--control", "pi"], ["--wu", "1"], ["--psi-tol", "0.2"]):
        rc = main(["simulate", "--table", str(path), "--duration", "1", *extra])
        _one_line_error(capsys, rc)


def test_bad_config_key_is_a_user_error(tmp_path, capsys):
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("[design]\nnope = 1\n")
    rc = main(["simulate", "--config", str(cfg), "--duration", "1"])
    assert "nope" in _one_line_error(capsys, rc)


def test_progress_bar_only_on_a_terminal(monkeypatch):
    class Tty:
        def __init__(self, tty):
            self.tty = tty

        def isatty(self):
            return self.tty

        def write(self, s):
            return len(s)

        def flush(self):
            pass

    monkeypatch.setattr("sys.stderr", Tty(False))
    assert cmd_simulate._progress(5000) is None
    monkeypatch.setattr("sys.stderr", Tty(True))
    assert cmd_simulate._progress(100) is None  # short run
    bar = cmd_simulate._progress(5000)
    assert bar is not None
    wrapped = bar(range(3))
    assert list(wrapped) == [0, 1, 2]
    wrapped.close()


def test_shared_option_helpers_for_other_subcommands():
    import argparse

    p = argparse.ArgumentParser()
    cmd_simulate.add_scenario_options(p)
    cmd_simulate.add_controller_options(p, feedback=False)
    args = p.parse_args(["--scenario", "helix", "--set", "turns=1", "--control", "p"])
    assert not hasattr(args, "feedback")
    tr = cmd_simulate.trajectory_from_args(args)
    assert tr.name == "helix" and tr.params_dict()["turns"] == 1.0
    table, scheduler, switch_tol, force = cmd_simulate.table_and_config(args)
    assert table.control == "p" and scheduler == "sector" and switch_tol is None and not force


def test_plot_flight_draws_a_flight_log(tmp_path):
    """tools.plots.plot_flight (used by gsq fly) on a stand-in log with the FlightLog columns."""
    from tools.plots import plot_flight

    names = (["t", "phase", "meas_x", "meas_y", "meas_z", "meas_psi", "ref_x", "ref_y", "ref_z",
              "ref_psi", "u1", "u2", "u3", "u4", "sector", "switches"]
             + [f"xhat_{i}" for i in range(12)])

    class Log:
        def __init__(self, n):
            t = np.arange(n) * 0.01
            self.cols = {k: np.zeros(n) for k in names}
            self.cols.update(t=t, meas_x=np.sin(0.3 * t), meas_y=-np.cos(0.3 * t),
                             meas_z=np.minimum(t, 2.0), meas_psi=0.3 * t, ref_z=np.full(n, 2.0),
                             u1=np.full(n, 9.8), sector=(0.3 * t // (math.pi / 6)) % 12,
                             switches=0.3 * t // (math.pi / 6))
            self.cols["meas_x"][:3] = np.nan  # before the first telemetry
            self.cols["phase"] = np.array(["takeoff" if v < 2 else "mission" for v in t],
                                          dtype=object)
            self.rows = list(range(n))

        def column(self, name):
            return self.cols[name]

    out = plot_flight(Log(1500), tmp_path / "flight.png", title="test flight")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plot_flight(Log(0), tmp_path / "empty.png").exists()


@pytest.mark.parametrize("command", [
    ["simulate", "--scenario", "hover", "--duration", "1"],
    ["export", "--out", "OUT"],
])
def test_table_with_dt_zero_is_a_one_line_error_for_every_command(tmp_path, table_p, capsys, command):
    import json as _json_mod

    from gs_core.table import content_hash

    meta = _json_mod.loads(_json_mod.dumps(table_p.meta))
    meta["design"]["dt"] = 0
    arrays = {n: getattr(table_p, n) for n in ("psi_star", "K", "L", "K_fixed", "L_fixed")}
    path = tmp_path / "dt0.npz"
    with open(path, "wb") as fh:
        np.savez(fh, **arrays, meta=np.array(_json_mod.dumps(meta)),
                 hash=np.array(content_hash(arrays, meta)), format_version=np.array(1))
    argv = [str(tmp_path / a) if a == "OUT" else a for a in command]
    rc = main([argv[0], "--table", str(path), *argv[1:]])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"gsq {argv[0]}: error: ") and "dt must be > 0" in lines[0]


def test_reference_beyond_the_row_limit_is_a_one_line_error(tmp_path, capsys, monkeypatch):
    import gs_core.reference as ref_mod

    path = tmp_path / "long.csv"
    path.write_text("".join(f"{0.01 * k:.2f},0,0,1,0\n" for k in range(1, 101)))
    monkeypatch.setattr(ref_mod, "MAX_CSV_ROWS", 50)
    rc = main(["simulate", "--reference", str(path)])
    assert "100 data rows, more than the 50" in _one_line_error(capsys, rc)
