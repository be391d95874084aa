import math

import pytest

from gs_core.config import Config, Limits
from gs_core.params import Params


def test_params_default_to_appendix_a():
    p = Params()
    assert (p.g, p.m, p.l, p.I1, p.I2, p.I3) == (9.8, 2.0, 0.2, 1.25, 1.25, 2.5)
    assert (p.k1, p.k2, p.k3, p.k4, p.k5, p.k6) == (0.010, 0.010, 0.010, 0.012, 0.012, 0.012)
    assert p.drag == pytest.approx((0.005, 0.005, 0.005, 0.012 * 0.2 / 1.25, 0.012 * 0.2 / 1.25, 0.012 / 2.5))


def test_config_defaults_are_the_thesis_values():
    c = Config()
    assert c.design.Q_diag == (10, 10, 10, 1, 1, 10, 1, 1, 1, 1, 1, 1)  # (5.1)
    assert c.design.wu == (0.001,) * 4
    assert c.design.psi_tol == pytest.approx(math.pi / 6)


def test_config_from_toml(tmp_path):
    f = tmp_path / "cfg.toml"
    f.write_text('[params]\nm = 1.5\n[design]\ncontrol = "p"\nwu = [1, 1, 1, 1]\n'
                 '[limits]\nu1_max = 15.0\n[schedule]\nscheduler = "interp"\n')
    c = Config.from_toml(f)
    assert c.params.m == 1.5 and c.design.control == "p" and c.design.wu == (1.0,) * 4
    assert c.limits.u1_max == 15.0 and c.schedule.scheduler == "interp"
    assert c.params.g == 9.8  # untouched defaults stay


@pytest.mark.parametrize("text, match", [
    ("[params]\nmass = 2\n", "unknown key"),
    ("[param]\nm = 2\n", "unknown config table"),
    ("[params]\nm = -1\n", "params.m must be > 0"),
    ("[params]\nm = nan\n", "finite"),
    ('[design]\ncontrol = "pid"\n', "design.control"),
    ("[design]\nwu = [1, 1]\n", "list of 4"),
    ("[limits]\nu1_min = 20\nu1_max = 10\n", "must be below"),
    ('[schedule]\nscheduler = "magic"\n', "schedule.scheduler"),
    ("[design\n", "not valid TOML"),
])
def test_bad_configs_are_refused_clearly(tmp_path, text, match):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ValueError, match=match):
        Config.from_toml(f)


def test_missing_config_file(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        Config.from_toml(tmp_path / "nope.toml")


def test_ignored_tables_belong_to_other_tools(tmp_path):
    f = tmp_path / "cfg.toml"
    f.write_text("[vehicle]\nhover_thrust = 0.5\n")
    with pytest.raises(ValueError):
        Config.from_toml(f)
    assert Config.from_toml(f, ignore=("vehicle",)) == Config()


def test_limits_bounds():
    lim = Limits(1.0, 20.0, (5.0, 6.0, 7.0))
    assert lim.lower == (1.0, -5.0, -6.0, -7.0)
    assert lim.upper == (20.0, 5.0, 6.0, 7.0)


def test_config_round_trips_through_dict():
    c = Config().replace(design={"control": "p", "psi_tol": 0.1})
    assert Config.from_dict(c.to_dict()) == c


def test_the_documented_example_config_is_the_default():
    from pathlib import Path

    example = Path(__file__).resolve().parents[2] / "docs" / "config.example.toml"
    assert Config.from_toml(example) == Config()


@pytest.mark.parametrize("text, key", [
    ("[design]\nbogus = 1\n", r"unknown key\(s\) \['bogus'\] in \[design\]"),
    ('[design]\nwx = "ten"\n', "design.wx must be a finite number"),
    ("design = 3\n", r"\[design\] must be a table"),
])
def test_config_errors_name_the_file_table_and_key(tmp_path, text, key):
    f = tmp_path / "named.toml"
    f.write_text(text)
    with pytest.raises(ValueError, match=f"named.toml: {key}"):
        Config.from_toml(f)


def test_from_table_is_the_one_table_check_every_config_uses():
    from gs_core.config import Limits, from_table

    lim = from_table(Limits, {"u1_max": 15.0}, "vehicle.limits", source="v.toml",
                     base={"u_ang_max": (60.0, 60.0, 30.0)})
    assert lim.u1_max == 15.0 and lim.u_ang_max == (60.0, 60.0, 30.0)
    with pytest.raises(ValueError, match=r"v.toml: unknown key\(s\) \['x'\] in \[vehicle.limits\]"):
        from_table(Limits, {"x": 1}, "vehicle.limits", source="v.toml")
    with pytest.raises(ValueError, match="v.toml: limits.u1_max must be a finite number"):
        from_table(Limits, {"u1_max": "a lot"}, "limits", source="v.toml")
