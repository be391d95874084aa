"""``gsq design`` and the commands that fly turn flags into a configuration the same way."""
from __future__ import annotations

from tools.cli import build_parser
from tools.cmd_design import config_from_args as design_config
from tools.cmd_simulate import config_from_args, table_sector_width


def _args(*argv):
    return build_parser().parse_args(list(argv))


def test_design_and_simulate_read_the_same_flags_into_the_same_config(tmp_path):
    f = tmp_path / "cfg.toml"
    # tables of other tools are skipped by every command alike
    f.write_text('[design]\nwx = 5.0\n[schedule]\nhysteresis = 0.05\n[bridge]\nrate_hz = 100.0\n'
                 '[hil]\nanything = 1\n[vehicle]\nsysid = 2\n')
    common = ["--config", str(f), "--control", "p", "--psi-tol", "0.7854", "--wu", "0.01",
              "--w-sigma", "2", "--scheduler", "interp", "--force"]
    d = design_config(_args("design", *common, "--out", str(tmp_path / "t.npz")))
    s = config_from_args(_args("simulate", *common))
    assert d == s
    assert d.design.wx == 5.0 and d.schedule.hysteresis == 0.05  # the file
    assert d.design.control == "p" and d.design.psi_tol == 0.7854  # the flags
    assert d.design.wu == (0.01,) * 4 and d.design.w_sigma == 2.0
    assert d.schedule.scheduler == "interp" and d.schedule.force is True


def test_wu_sets_the_r_of_the_model_being_designed():
    d = design_config(_args("design", "--wu", "0.5", "--vehicle-profile", "arducopter-sitl",
                            "--out", "t.npz"))
    assert d.design.wu_profile == (0.5,) * 4 and d.design.wu == (0.001,) * 4
    s = config_from_args(_args("simulate", "--wu", "0.5"))
    assert s.design.wu == (0.5,) * 4 and s.design.wu_profile == (0.001, 1.0, 1.0, 1.0)


def test_design_only_flags_and_the_switch_grid():
    d = design_config(_args("design", "--dt", "0.02", "--observer", "kalman",
                            "--observer-factor", "0.5", "--scheduler", "switch", "--out", "t.npz"))
    assert d.design.dt == 0.02 and d.observer.method == "kalman" and d.observer.factor == 0.5
    assert table_sector_width(d) == d.schedule.switch_resolution
    assert table_sector_width(config_from_args(_args("simulate"))) == d.design.psi_tol
