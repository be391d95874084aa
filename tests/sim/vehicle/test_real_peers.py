"""Integration with real MAVLink peers (installed packages, not mocks): MAVSDK-Python 4.x,
MAVProxy, and pymavlink's mavlogdump.py reading the vehicle's tlog."""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

pytestmark = pytest.mark.integration

HERE = Path(__file__).resolve().parent


def test_mavsdk_flies_the_vehicle(vehicle, udp_port):
    pytest.importorskip("mavsdk", reason="mavsdk (test extra) is not installed")
    port = udp_port
    v = vehicle(connect=f"udpout:127.0.0.1:{port}")
    r = subprocess.run([sys.executable, str(HERE / "mavsdk_flight.py"), str(port)],
                       capture_output=True, text=True, timeout=90, stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["found"] and out["connected"]
    assert out["telemetry"]["pos_n"] >= 5 and out["telemetry"]["att_n"] >= 20
    assert out["armed"] is True
    assert out["mode_offboard"] == "7"        # mavsdk FlightMode.OFFBOARD
    assert out["alt_climb"] > out["alt_start"] + 0.5
    roll, pitch, yaw = out["att_hold"]
    assert abs(roll - 3.0) < 1.0 and abs(pitch) < 1.0 and abs(yaw) < 2.0  # follows the command
    alts = [a for a in out["alts_hold"] if a is not None]
    assert max(alts) - min(alts) < 0.3        # holds with hover thrust
    assert out["still_offboard"] == "7"
    assert out["mode_after_stop"] == "3"      # FlightMode.HOLD after offboard stop
    assert out["disarmed"] and abs(out["landed_alt"]) < 0.05
    assert v.stop() == 0


def _wait_for(path: Path, text: str, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if text in path.read_text(errors="replace"):
            return True
        time.sleep(0.1)
    return False


def test_mavproxy_reports_mode_and_arming_and_mavlogdump_reads_the_tlog(vehicle, venv_bin,
                                                                         tmp_path):
    mavproxy = venv_bin / "mavproxy.py"
    mavlogdump = venv_bin / "mavlogdump.py"
    if not mavproxy.exists():
        pytest.skip("mavproxy (test extra) is not installed")
    log = tmp_path / "flight.tlog"
    v = vehicle("--gcs", "udpin:127.0.0.1:0", "--log", log)
    c = v.client()
    assert c.recv("HEARTBEAT", 3.0) is not None
    mp_out = tmp_path / "mavproxy.out"
    with mp_out.open("w") as fh:
        mp = subprocess.Popen(
            [sys.executable, str(mavproxy), f"--master=udpout:127.0.0.1:{v.info['gcs_port']}",
             "--non-interactive", "--no-state", "--cmd=arm throttle"],
            stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            cwd=tmp_path)
        try:
            assert _wait_for(mp_out, "Mode LOITER", 20.0), mp_out.read_text()[-2000:]
            assert _wait_for(mp_out, "ARMED", 10.0), mp_out.read_text()[-2000:]
            hb = c.recv("HEARTBEAT", 3.0, cond=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            assert hb is not None                 # MAVProxy's arm reached the vehicle
            assert c.arm(False).result == M.MAV_RESULT_ACCEPTED   # another peer disarms
            assert _wait_for(mp_out, "DISARMED", 10.0), mp_out.read_text()[-2000:]
        finally:
            mp.terminate()
            try:
                mp.wait(10)
            except subprocess.TimeoutExpired:
                mp.kill()
                mp.wait(5)
    assert v.stop() == 0
    r = subprocess.run([sys.executable, str(mavlogdump), "--types",
                        "HEARTBEAT,ATTITUDE,COMMAND_LONG,COMMAND_ACK", str(log)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.splitlines()
    assert sum("HEARTBEAT" in l for l in lines) >= 3
    assert sum(" ATTITUDE " in l for l in lines) >= 20
    assert any("COMMAND_LONG" in l and "command : 400" in l for l in lines)  # incoming logged
    assert any("COMMAND_ACK" in l for l in lines)
