"""``gsq sweep`` on Dask: a real ``dask scheduler`` and two ``dask worker`` processes on
loopback (``--scheduler tcp://127.0.0.1:PORT``), and the embedded local cluster; both tables
equal the in-process one byte for byte."""
from __future__ import annotations

import pytest

from tools.cli import main
from tools.dask_loopback import loopback_cluster

pytestmark = pytest.mark.integration

SPEC = """
[sweep]
seed = 7
repeat = 3
[fixed]
scenario = "lissajous"
duration = 0.3
[grid]
feedback = ["output", "state"]
[random]
wind_y = { dist = "uniform", low = -0.5, high = 0.5 }
noise_pos = { dist = "choice", values = [0.0, 0.02] }
"""


def test_sweep_on_a_loopback_dask_cluster_equals_the_local_run(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "inline"), "--scheduler", "inline",
                 "--quiet"]) == 0
    with loopback_cluster(2, tmp_path / "dask", timeout=60.0) as address:
        assert address.startswith("tcp://127.0.0.1:")
        assert main(["sweep", str(spec), "--out", str(tmp_path / "remote"), "--scheduler",
                     address, "--quiet"]) == 0
    assert main(["sweep", str(spec), "--out", str(tmp_path / "local"), "--workers", "2",
                 "--quiet"]) == 0
    ref = (tmp_path / "inline" / "sweep.csv").read_bytes()
    assert ref.count(b"\n") == 7
    assert (tmp_path / "remote" / "sweep.csv").read_bytes() == ref
    assert (tmp_path / "local" / "sweep.csv").read_bytes() == ref


def test_an_unreachable_scheduler_is_a_clear_error(tmp_path, capsys):
    import socket

    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    rc = main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--scheduler",
               f"tcp://127.0.0.1:{port}", "--connect-timeout", "2", "--quiet"])
    assert rc == 2
    assert "cannot reach the Dask scheduler" in capsys.readouterr().err
