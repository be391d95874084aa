"""``gsq design --vehicle-profile`` and ``gsq simulate --vehicle-profile`` end to end."""
from __future__ import annotations

import json

import pytest

from gs_core.table import GainTable
from tools.cli import main

PROFILE = """\
[profile]
name = "ac-like"
source = "hand-written for the test"
hover_thrust = 0.39
angle_boost = true
[profile.roll]
wn = 8.0
zeta = 0.9
delay = 0.2
[profile.pitch]
wn = 8.0
zeta = 0.9
delay = 0.2
[profile.yaw]
wn = 5.0
zeta = 1.0
delay = 0.2
"""


@pytest.fixture
def profile_file(tmp_path):
    p = tmp_path / "ac.toml"
    p.write_text(PROFILE)
    return p


def test_design_records_the_profile_and_prints_delay_margins(tmp_path, profile_file, capsys):
    out = tmp_path / "t.npz"
    rc = main(["design", "--vehicle-profile", str(profile_file), "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0
    assert "model: profile 'ac-like'" in text and "delay margin" in text
    t = GainTable.load(out)
    assert t.model_kind == "profile" and t.profile.name == "ac-like"
    assert t.meta["model"]["delay_steps"] == [0, 20, 20, 20]


def test_simulate_profile_design_vs_thesis_design_on_the_same_vehicle(tmp_path, profile_file):
    runs = {}
    for model in ("profile", "thesis"):
        out = tmp_path / f"{model}.json"
        rc = main(["simulate", "--scenario", "circle-tangent", "--feedforward", "--duration", "20",
                   "--vehicle-profile", str(profile_file), "--design-model", model,
                   "--json", str(out), "--quiet"])
        runs[model] = (rc, json.loads(out.read_text()))
    assert runs["profile"][0] == 0 and runs["profile"][1]["rmse_pos_m"] < 0.5
    assert runs["thesis"][1]["rmse_pos_m"] > 4 * runs["profile"][1]["rmse_pos_m"]


def test_simulate_flies_a_profile_table_behind_its_own_profile(tmp_path, profile_file):
    table = tmp_path / "t.npz"
    assert main(["design", "--vehicle-profile", str(profile_file), "--out", str(table),
                 "--quiet"]) == 0
    out = tmp_path / "m.json"
    assert main(["simulate", "--table", str(table), "--scenario", "hover", "--duration", "2",
                 "--json", str(out), "--quiet"]) == 0
    assert json.loads(out.read_text())["final_pos_err_m"] < 1e-6


def test_bad_profile_and_misuse_are_one_line_errors(tmp_path, profile_file, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[profile]\nname = 'x'\nhover_thrust = 2.0\n")
    assert main(["simulate", "--scenario", "hover", "--vehicle-profile", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "Traceback" not in err
    assert main(["simulate", "--scenario", "hover", "--design-model", "thesis"]) == 2
    assert "--design-model needs --vehicle-profile" in capsys.readouterr().err


def test_export_writes_a_profile_table_of_a_profile_file(tmp_path, profile_file, capsys):
    """A table designed for a profile TOML file exports with its profile model (the export
    itself is checked against the core in tests/tools/test_export_c.py)."""
    table = tmp_path / "t.npz"
    assert main(["design", "--vehicle-profile", str(profile_file), "--out", str(table),
                 "--quiet"]) == 0
    capsys.readouterr()
    assert main(["export", "--table", str(table), "--out", str(tmp_path / "c")]) == 0
    header = (tmp_path / "c" / "gs_table.h").read_text()
    assert "GS_MODEL_PROFILE" in header and "GS_MODEL_THESIS, /* model */" not in header


def test_the_hil_path_refuses_a_profile_table(tmp_path, profile_file):
    """gsq hil drives motors through the mixer: it needs the thesis model (gsq fly maps a
    profile table with mavbridge.setpoint.profile_setpoint)."""
    import argparse

    from tools.cli import UserError
    from tools.cmd_simulate import add_controller_options, table_and_config

    table = tmp_path / "t.npz"
    assert main(["design", "--vehicle-profile", str(profile_file), "--out", str(table),
                 "--quiet"]) == 0
    p = argparse.ArgumentParser()
    add_controller_options(p, feedback=False)  # as gsq fly and gsq hil build theirs
    args = p.parse_args(["--table", str(table)])
    with pytest.raises(UserError, match="designed for a vehicle profile"):
        table_and_config(args)
