"""``--step-backend`` of ``gsq fly`` and ``gsq hil`` (tools/step_backend.py): the default, the
start-up refusal of ``c`` for a configuration the C step does not implement (exit 2, before
any link is opened), and the one-line note of the fallback."""
from __future__ import annotations

import argparse

import pytest

import gs_cstep
from gs_core.controller import Controller
from tools.cli import UserError, build_parser, main
from tools.procs import free_udp_port
from tools.step_backend import make_controller


@pytest.fixture(scope="module")
def table_file(table_pi, tmp_path_factory):
    path = tmp_path_factory.mktemp("t") / "table.npz"
    table_pi.save(path)
    return str(path)


def test_default_is_auto():
    p = build_parser()
    assert p.parse_args(["fly"]).step_backend == "auto"
    assert p.parse_args(["hil", "--step-backend", "numpy"]).step_backend == "numpy"
    with pytest.raises(SystemExit):
        p.parse_args(["fly", "--step-backend", "fortran"])


@pytest.mark.parametrize("cmd", ["fly", "hil"])
def test_c_refuses_an_unsupported_scheduler_at_start_up(cmd, table_file, capsys):
    port = free_udp_port()  # nobody listens: the refusal comes before any connection
    rc = main([cmd, "--table", table_file, "--scheduler", "interp", "--step-backend", "c",
               "--connect", f"udpout:127.0.0.1:{port}", "--connect-timeout", "1"])
    assert rc == 2
    err = capsys.readouterr().err
    assert f"gsq {cmd}: error: --step-backend c: the C step implements the sector and fixed " \
           "schedulers, not 'interp'" in err


def test_auto_falls_back_with_a_note(table_pi, monkeypatch, capsys):
    monkeypatch.setenv(gs_cstep.DISABLE_ENV, "1")
    ctl = make_controller(argparse.Namespace(step_backend="auto"), table_pi, "gsq fly")
    assert type(ctl) is Controller
    assert capsys.readouterr().err == ("gsq fly: step backend: numpy (C step not used: disabled by "
                                       "GSQ_CSTEP_DISABLE=1)\n")
    with pytest.raises(UserError, match="--step-backend c: disabled"):
        make_controller(argparse.Namespace(step_backend="c"), table_pi, "gsq hil")
