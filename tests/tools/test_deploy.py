"""Companion-computer deployment (docs/deploy.md): the runtime install, the example
configuration and the systemd unit.

The integration test builds the project's wheel, installs it with the ``bridge`` extra into a
fresh virtual environment, checks that no design-time package (scipy, python-control, ...)
came with it, and flies the demo's Lissajous with that environment's ``gsq fly`` (configured by
docs/deploy/bridge.example.toml, table designed here) against ``gsq vehicle`` of the main
environment over UDP loopback (lockstep vehicle, event timing). pip may download numpy and
pymavlink for the fresh environment (its cache makes repeated runs fast).
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
import tomllib
from dataclasses import fields
from pathlib import Path

import pytest

from tools.procs import free_udp_port, gsq_command, start_ready, stop_process

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "docs" / "deploy"
EXAMPLE = DEPLOY / "bridge.example.toml"
UNIT = DEPLOY / "gsq-bridge.service"
#: what a runtime install must never pull in
FORBIDDEN = {"scipy", "control", "slycot", "threadpoolctl", "matplotlib", "tqdm", "pyulog",
             "python-can", "msgpack", "dronecan", "pytest", "hypothesis", "mavsdk", "mavproxy"}


# -- the example configuration ---------------------------------------------------------------

def test_example_config_loads_and_lists_every_bridge_key():
    from gs_core.config import Config
    from mavbridge.config import BridgeConfig

    cfg = BridgeConfig.from_toml(EXAMPLE)
    assert cfg.connect == "/dev/ttyAMA0,921600" and cfg.profile == "px4"
    core = Config.from_toml(EXAMPLE, ignore=("bridge",))
    assert core.schedule.scheduler == "sector" and core.schedule.force is False
    d = tomllib.loads(EXAMPLE.read_text())
    missing = sorted({f.name for f in fields(BridgeConfig)} - set(d["bridge"]))
    assert not missing, f"bridge.example.toml lacks {missing}"
    # every key but connect shows the default
    for f in fields(BridgeConfig):
        if f.name != "connect":
            assert getattr(cfg, f.name) == f.default, f.name
    text = EXAMPLE.read_text()
    for line in text.splitlines():  # every key is commented (on its line or just above)
        if re.match(r"^[a-z_0-9]+ =", line):
            key = line.split()[0]
            above = text[:text.index(line)].rstrip().splitlines()[-1]
            assert "#" in line or above.startswith("#"), f"{key} has no comment"


def _unit() -> dict[str, dict[str, list[str]]]:
    """A systemd unit as {section: {key: [values]}} (keys may repeat)."""
    out: dict[str, dict[str, list[str]]] = {}
    sec = None
    for raw in UNIT.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            sec = out.setdefault(line.strip("[]"), {})
            continue
        key, sep, val = line.partition("=")
        assert sep and sec is not None, f"bad unit line {raw!r}"
        sec.setdefault(key.strip(), []).append(val.strip())
    return out


def test_systemd_unit():
    from mavbridge.config import BridgeConfig

    u = _unit()
    svc = u["Service"]
    (exec_start,) = svc["ExecStart"]
    assert "gsq fly --config /etc/gsq/bridge.toml" in exec_start and "--table" in exec_start
    assert svc["Restart"] == ["on-failure"]
    assert set(svc["RestartPreventExitStatus"][0].split()) == {"2", "3"}  # never re-take-off
    assert svc["KillSignal"] == ["SIGTERM"]
    assert svc["StandardOutput"] == ["journal"] and svc["StandardError"] == ["journal"]
    assert "PYTHONUNBUFFERED=1" in svc["Environment"]
    # long enough to land from 50 m at the configured descent rate, plus touchdown and disarm
    descent = BridgeConfig.from_toml(EXAMPLE).descent_rate
    assert int(svc["TimeoutStopSec"][0]) >= 50 / descent + 15
    assert "Install" not in u, "starting the unit takes off: it must not be enabled at boot"
    if os.path.exists("/usr/bin/systemd-analyze"):  # pragma: no cover - not in containers
        p = subprocess.run(["systemd-analyze", "verify", str(UNIT)], capture_output=True, text=True)
        assert "Unknown key" not in p.stderr and "Invalid" not in p.stderr, p.stderr


def test_deploy_guide_covers_serial_and_mavlink_router():
    text = (ROOT / "docs" / "deploy.md").read_text()
    for needle in ("921600", "mavlink-router", "GUID_OPTIONS", "MPC_THR_HOVER", "MAV_1_CONFIG",
                   "SERIAL2_BAUD", "SIGTERM", "journalctl", "gsq-bridge.service", "table.npz"):
        assert needle in text, needle


# -- the runtime install flies ------------------------------------------------------------------

def _run(cmd, *, timeout, cwd=None, env=None):
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env)
    assert p.returncode == 0, f"{' '.join(map(str, cmd))} failed ({p.returncode}):\n{p.stdout}\n{p.stderr}"
    return p


@pytest.fixture(scope="module")
def runtime_venv(tmp_path_factory):
    """A fresh venv with the built wheel and its bridge extra; yields (python, gsq, seconds)."""
    t0 = time.monotonic()
    base = tmp_path_factory.mktemp("deploy")
    wheels = base / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-q",
          "--disable-pip-version-check", "-w", str(wheels)], timeout=180)
    (wheel,) = wheels.glob("gsq-*.whl")
    venv = base / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], timeout=120)
    py = venv / "bin" / "python"
    _run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check",
          f"{wheel}[bridge]"], timeout=300)
    yield py, venv / "bin" / "gsq", time.monotonic() - t0


def _clean_env() -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.mark.integration
def test_runtime_install_has_no_design_dependencies(runtime_venv, tmp_path):
    py, _, _ = runtime_venv
    p = _run([str(py), "-m", "pip", "list", "--format=json", "--disable-pip-version-check"],
             timeout=60, cwd=tmp_path)
    names = {d["name"].lower() for d in json.loads(p.stdout)}
    print("runtime install:", sorted(names))
    assert {"gsq", "numpy", "pymavlink"} <= names
    assert not names & FORBIDDEN, f"runtime install pulled in {sorted(names & FORBIDDEN)}"
    # the installed packages are the ones used (not the source tree), and scipy is absent
    code = ("import importlib.util as u, gs_core, mavbridge, tools, sim.vehicle; "
            "print(gs_core.__file__); print(u.find_spec('scipy'), u.find_spec('control'))")
    p = _run([str(py), "-c", code], timeout=60, cwd=tmp_path, env=_clean_env())
    where, absent = p.stdout.splitlines()
    assert where.startswith(str(py.parent.parent)), where
    assert absent == "None None"


@pytest.mark.integration
def test_runtime_install_flies_the_demo_with_the_example_config(runtime_venv, table_pi, tmp_path):
    """gsq fly from the fresh venv, configured by bridge.example.toml, flies the demo's mission
    (the thesis' Lissajous, gsq demo's scenario) against gsq vehicle and lands."""
    from tools.cmd_demo import DEMO_SCENARIO

    py, gsq, setup_s = runtime_venv
    t0 = time.monotonic()
    from gs_core.config import Config
    from gs_core.design import build_table
    from gs_core.vehicle_profile import resolve_profile

    table = tmp_path / "table.npz"  # designed here, in the main environment (scipy), copied as a file:
    build_table(Config(), profile=resolve_profile("gsq-vehicle-px4"))[0].save(table)  # for the vehicle
    thesis_table = tmp_path / "thesis.npz"  # the firmware export is of the thesis model
    table_pi.save(thesis_table)
    port = free_udp_port()
    ready = tmp_path / "vehicle.ready"
    with open(tmp_path / "vehicle.out", "w") as log:
        vehicle = start_ready(gsq_command("vehicle", "--connect", f"udpin:127.0.0.1:{port}",
                                          "--lockstep", "--ready-file", str(ready)), ready, log=log)
        try:
            out = tmp_path / "fly.json"
            p = subprocess.run(
                [str(gsq), "fly", "--config", str(EXAMPLE), "--table", str(table),
                 "--connect", f"udpout:127.0.0.1:{port}", "--timing", "event",
                 *DEMO_SCENARIO, "--json", str(out)],
                capture_output=True, text=True, timeout=120, cwd=tmp_path, env=_clean_env())
        finally:
            stop_process(vehicle)
    assert p.returncode == 0, p.stdout + p.stderr
    m = json.loads(out.read_text())
    assert m["outcome"] == "landed" and m["disarmed"], m
    assert m["scenario"] == "lissajous" and m["rmse_pos_m"] < 4.0  # offline: 2.5 m
    assert "Traceback" not in p.stderr
    # and the firmware export runs on the runtime install too (numpy only)
    fw = tmp_path / "fw"
    _run([str(gsq), "export", "--table", str(thesis_table), "--out", str(fw), "--no-sources"],
         timeout=60, cwd=tmp_path, env=_clean_env())
    assert (fw / "gs_table.h").exists()
    print(f"deploy: venv + wheel {setup_s:.1f} s, flight {time.monotonic() - t0:.1f} s")
