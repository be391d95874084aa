"""``gsq vehicle`` options -> VehicleConfig (no sockets)."""
from __future__ import annotations

import pytest

from tools.cli import build_parser, main
from tools.cmd_vehicle import config_from_args


def parse(*argv):
    return build_parser().parse_args(["vehicle", *argv])


def test_flags_override_the_config_file(tmp_path):
    p = tmp_path / "v.toml"
    p.write_text('[vehicle]\nautopilot = "ardupilot"\nseed = 4\nlatency = 0.1\n')
    cfg = config_from_args(parse("--config", str(p), "--seed", "9", "--home", "1,2,3",
                                 "--noise", "0.1,0.02", "--wind", "0.5,0,0", "--lockstep",
                                 "--lockstep-period", "0.02", "--hover-thrust", "0.45",
                                 "--loss-in", "0.1", "--loss-out", "0.2", "--sysid", "3",
                                 "--gcs", "udpin:127.0.0.1:14550", "--duration", "5"))
    assert cfg.autopilot == "ardupilot" and cfg.seed == 9 and cfg.latency == 0.1
    assert cfg.home == (1.0, 2.0, 3.0) and cfg.noise == (0.1, 0.02) and cfg.wind == (0.5, 0, 0)
    assert cfg.lockstep and cfg.period_steps == 20 and cfg.hover == 0.45
    assert (cfg.loss_in, cfg.loss_out, cfg.sysid, cfg.duration) == (0.1, 0.2, 3, 5.0)
    assert cfg.gcs == "udpin:127.0.0.1:14550"
    d = config_from_args(parse())
    assert d.connect == "udpin:127.0.0.1:14540" and d.autopilot == "px4" and not d.lockstep


def test_the_height_error_is_the_inner_loops_by_default(tmp_path):
    from sim.vehicle.config import (ARDUPILOT_HEIGHT_ERROR, ARDUPILOT_HORIZONTAL_ERROR,
                                    PX4_HEIGHT_ERROR, PX4_HORIZONTAL_ERROR, load_config)

    assert config_from_args(parse()).height_error_in_force == PX4_HEIGHT_ERROR == (0.35, 6.0)
    assert config_from_args(parse()).horizontal_error_in_force == PX4_HORIZONTAL_ERROR == (0.15, 4.5)
    ardu = config_from_args(parse("--autopilot", "ardupilot"))
    assert ardu.horizontal_error_in_force == ARDUPILOT_HORIZONTAL_ERROR == (0.007, 2.3)
    assert ardu.height_error_in_force == ARDUPILOT_HEIGHT_ERROR == (0.007, 2.4)
    # the inner loop in force decides, not the autopilot's name
    assert config_from_args(parse("--autopilot", "ardupilot", "--inner-loop", "ideal")
                            ).height_error_in_force == (0.0, 0.0)
    assert config_from_args(parse("--horizontal-error", "0.1,2")).horizontal_error_in_force == (0.1, 2.0)
    assert config_from_args(parse("--inner-loop", "ideal")).height_error_in_force == (0.0, 0.0)
    assert config_from_args(parse("--height-error", "0,0")).height_error_in_force == (0.0, 0.0)
    assert config_from_args(parse("--height-error", "0.2,3")).height_error_in_force == (0.2, 3.0)
    # "auto" resolves against the inner loop in force, also after a replace()
    assert config_from_args(parse()).replace(inner_loop="ideal").height_error_in_force == (0.0, 0.0)
    p = tmp_path / "v.toml"
    p.write_text('[vehicle]\nheight_error = [0.1, 2.0]\n')
    assert load_config(p).height_error_in_force == (0.1, 2.0)
    p.write_text('[vehicle]\nheight_error = "big"\n')
    with pytest.raises(ValueError, match=r'height_error must be "auto" or \[std m'):
        load_config(p)


def test_the_estimate_bands_are_the_inner_loops_stacks_by_default(tmp_path):
    from sim.vehicle.config import ARDUPILOT_ESTIMATE_BANDS, PX4_ESTIMATE_BANDS, load_config

    assert config_from_args(parse()).estimate_bands_in_force is PX4_ESTIMATE_BANDS
    assert config_from_args(parse("--autopilot", "ardupilot")).estimate_bands_in_force is ARDUPILOT_ESTIMATE_BANDS
    assert config_from_args(parse("--estimate-bands", "ardupilot")).estimate_bands_in_force is ARDUPILOT_ESTIMATE_BANDS
    assert config_from_args(parse("--inner-loop", "ideal")).estimate_bands_in_force is None
    assert config_from_args(parse("--estimate-bands", "none")).estimate_bands_in_force is None
    assert config_from_args(parse("--autopilot", "ardupilot", "--estimate-bands", "px4")
                            ).estimate_bands_in_force is PX4_ESTIMATE_BANDS
    p = tmp_path / "v.toml"
    p.write_text('[vehicle]\nestimate_bands = "none"\n')
    assert load_config(p).estimate_bands_in_force is None
    p.write_text('[vehicle]\nestimate_bands = "sih"\n')
    with pytest.raises(ValueError, match=r"estimate_bands must be one of \['auto', 'px4', 'ardupilot', 'none'\]"):
        load_config(p)


def test_help_documents_the_parameters(capsys):
    with pytest.raises(SystemExit):
        parse("--help")
    out = capsys.readouterr().out
    for word in ("--lockstep", "--signing-key", "--ready-file", "att_wn", "motor_tau",
                 "offboard_loss_timeout", "guid_timeout", "[vehicle.rates]", "[vehicle.limits]",
                 "default stream rates"):
        assert word in out


@pytest.mark.parametrize("argv,msg", [
    (["--home", "1,2"], "--home"),
    (["--loss-in", "1.5"], "loss_in"),
    (["--sysid", "0"], "sysid"),
    (["--lockstep-period", "0.0005"], "lockstep_period"),
    (["--signing-key", "/nonexistent/key"], "signing key"),
    (["--height-error", "0.3"], "--height-error"),
    (["--height-error", "0.3,0"], "height_error"),
    (["--horizontal-error=-1,2"], "horizontal_error"),
])
def test_user_errors_are_one_line(capsys, argv, msg):
    assert main(["vehicle", *argv, "--duration", "0.01", "--connect", "udpin:127.0.0.1:0"]) == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1


def test_the_airframe_drag_is_arducopter_sitls_with_the_ardupilot_inner_loop(tmp_path):
    from sim.vehicle.config import load_config

    assert config_from_args(parse("--autopilot", "ardupilot")).airframe_drag_in_force == "ardupilot-sitl"
    assert config_from_args(parse()).airframe_drag_in_force == "none"                # PX4
    assert config_from_args(parse("--inner-loop", "ideal")).airframe_drag_in_force == "none"
    assert config_from_args(parse("--autopilot", "ardupilot", "--inner-loop", "ideal")
                            ).airframe_drag_in_force == "none"
    assert config_from_args(parse("--autopilot", "ardupilot", "--airframe-drag", "none")
                            ).airframe_drag_in_force == "none"
    assert config_from_args(parse("--airframe-drag", "ardupilot-sitl")).airframe_drag_in_force == "ardupilot-sitl"
    p = tmp_path / "v.toml"
    p.write_text('[vehicle]\nautopilot = "ardupilot"\nairframe_drag = "none"\n')
    assert load_config(p).airframe_drag_in_force == "none"
    p.write_text('[vehicle]\nairframe_drag = "linear"\n')
    with pytest.raises(ValueError, match="airframe_drag must be one of"):
        load_config(p)
    with pytest.raises(SystemExit):
        parse("--airframe-drag", "linear")
