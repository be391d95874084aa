"""tools.height_error: the height estimate's error against a downward rangefinder, from a
.tlog written here with a known error (real MAVLink bytes from pymavlink)."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from tools.height_error import height_error, main


def _write(path, *, error, tilt=0.2, duration=120.0, rate=10.0, ranges=True, ground=10.0):
    """A vehicle at 5 m (true), rolled by ``tilt`` rad, whose estimate is 5 m + error(t); the
    rangefinder reads the slant range; the first ``ground`` s on the ground (range 0)."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out = bytearray()
    for k in range(int(duration * rate)):
        t = k / rate
        ms = int(round(t * 1000))
        up = t >= ground
        h = 5.0 if up else 0.0
        msgs = [mavlink.MAVLink_attitude_message(ms, tilt if up else 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                mavlink.MAVLink_local_position_ned_message(ms, 0.0, 0.0, -(h + error(t)), 0.0, 0.0, 0.0)]
        if ranges:
            d = h / math.cos(tilt) if up else 0.0
            msgs.append(mavlink.MAVLink_distance_sensor_message(ms, 10, 10000, int(round(d * 100)),
                                                                0, 0, mavlink.MAV_SENSOR_ROTATION_PITCH_270, 0))
        for m in msgs:
            out += struct.pack(">Q", 1_700_000_000_000_000 + int(t * 1e6)) + bytes(m.pack(mav))
    path.write_bytes(bytes(out))
    return path


def test_a_known_error_is_measured_through_the_slanted_range(tmp_path):
    # error 0.1 + 0.3 sin(2 pi t / 40): std 0.3 / sqrt 2, autocorrelation cos(2 pi lag / 40),
    # 1/e at lag 40 acos(1/e) / (2 pi) = 7.6 s; change per 0.1 s at most 0.3 * 2 pi / 40 * 0.1
    f = _write(tmp_path / "f.tlog", error=lambda t: 0.1 + 0.3 * math.sin(2 * math.pi * t / 40.0))
    r = height_error(f)
    assert r["samples"] == pytest.approx(1100, abs=2)               # the 10 s on the ground left out
    assert r["mean_m"] == pytest.approx(0.1, abs=0.03)              # the range is de-slanted (a
    assert r["std_m"] == pytest.approx(0.3 / math.sqrt(2), abs=0.02)  # raw range would be 0.1 m off)
    assert r["tau_s"] == pytest.approx(40.0 * math.acos(math.exp(-1)) / (2 * math.pi), abs=1.0)
    assert 0.0 < r["step_std_m"] < 0.3 * 2 * math.pi / 40.0 * 0.1 + 0.002
    assert r["period_s"] == pytest.approx(0.1)


def test_a_log_without_ranges_is_a_clear_error_and_the_cli_says_it(tmp_path, capsys):
    f = _write(tmp_path / "n.tlog", error=lambda t: 0.0, ranges=False)
    with pytest.raises(ValueError, match="DISTANCE_SENSOR"):
        height_error(f)
    ok = _write(tmp_path / "ok.tlog", error=lambda t: 0.2 * math.sin(t / 5.0))
    assert main([str(ok), str(f), str(tmp_path / "missing.tlog")]) == 2
    cap = capsys.readouterr()
    assert "ok.tlog: 1100 samples every 0.10 s; estimate - true height: mean" in cap.out
    assert "n.tlog: 0 samples of a valid DISTANCE_SENSOR" in cap.err and "missing.tlog" in cap.err
