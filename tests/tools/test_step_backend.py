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


def test_simulate_and_replay_default_to_the_numpy_core():
    # gsq sweep's batched runs are bit-identical to gsq simulate's numpy core, and a replay is
    # byte-identical from run to run: the C step is chosen, not defaulted to, offline
    p = build_parser()
    assert p.parse_args(["simulate"]).step_backend == "numpy"
    assert p.parse_args(["replay", "x.tlog", "--table", "t.npz"]).step_backend == "numpy"
    assert p.parse_args(["simulate", "--step-backend", "c"]).step_backend == "c"


def _csv_numbers(path):
    import csv

    import numpy as np

    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], rows[1:]
    keep = [i for i, h in enumerate(head) if h and all(r[i] not in ("",) for r in body)]
    return [head[i] for i in keep], np.array([[float(r[i]) for i in keep] for r in body])


@pytest.mark.skipif(bool(gs_cstep.available()), reason=f"no C step here: {gs_cstep.available()}")
def test_the_c_step_offline_gives_the_numpy_results(table_file, tmp_path, capsys):
    """gsq simulate and gsq replay with --step-backend c: the metrics and every logged command
    and estimate of the numpy core, within 1e-12 (relative)."""
    import json

    import numpy as np

    from tools.synthlog import write_synthetic_tlog

    out = {}
    for b in ("numpy", "c"):
        js = tmp_path / f"sim-{b}.json"
        assert main(["simulate", "--table", table_file, "--scenario", "lissajous", "--feedforward",
                     "--step-backend", b, "--json", str(js)]) == 0
        out[b] = json.loads(js.read_text())
    assert "gsq simulate: step backend: c (compiled gs_step.c)" in capsys.readouterr().err
    m_np, m_c = out["numpy"], out["c"]
    assert (m_np["step_backend"], m_c["step_backend"]) == ("numpy", "c")  # as gsq fly's JSON
    for k in ("rmse_pos_m", "max_pos_err_m", "rmse_yaw_rad", "max_tilt_deg", "final_pos_err_m"):
        assert m_c[k] == pytest.approx(m_np[k], rel=1e-12), k
    log = write_synthetic_tlog(tmp_path / "f.tlog", duration=10.0, period=10.0, noise=0.01).path
    for b in ("numpy", "c"):
        assert main(["replay", str(log), "--table", table_file, "-o", str(tmp_path / f"r-{b}.csv"),
                     "--hold-first", "--step-backend", b, "--quiet"]) == 0
    h_np, a_np = _csv_numbers(tmp_path / "r-numpy.csv")
    h_c, a_c = _csv_numbers(tmp_path / "r-c.csv")
    assert h_np == h_c and a_np.shape == a_c.shape and a_np.shape[0] > 400
    np.testing.assert_allclose(a_c, a_np, rtol=1e-12, atol=1e-12)
