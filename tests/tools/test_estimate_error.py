"""tools.estimate_error: the position estimate's error against the simulator's truth
(HIL_STATE_QUATERNION), from a .tlog written here with a known error (real MAVLink bytes from
pymavlink), and recorded from a real ``gsq vehicle`` over UDP on 127.0.0.1."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from tools.estimate_error import error_series, estimate_error, main, record
from tools.procs import free_udp_port, gsq_command, start_ready, stop_process

LAT0, LON0, ALT0 = 47.397742, 8.545594, 488.0
R = 6378137.0


def _write(path, *, error, duration=120.0, rate=50.0, ground=5.0, truth="hil"):
    """A vehicle that climbs to 5 m at ``ground`` s and holds (0, 0, 5) m ENU, whose estimate
    (LOCAL_POSITION_NED) is the truth + error(t) (ENU, m); the truth as HIL_STATE_QUATERNION
    with time_usec 0, as PX4 SIH sends it ("hil"), as SIM_STATE as ArduPilot's SITL sends it
    ("sim"), or none (None); tlog stamps = t."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out = bytearray()
    for k in range(int(duration * rate)):
        t = k / rate
        h = 5.0 if t >= ground else 0.0
        ex, ey, ez = error(t)
        msgs = [mavlink.MAVLink_local_position_ned_message(int(round(t * 1000)), ey, ex, -(h + ez), 0, 0, 0)]
        if truth == "sim":
            msgs.append(mavlink.MAVLink_sim_state_message(
                1, 0, 0, 0, 0, 0, 0, 0, 0, -9.8, 0, 0, 0, LAT0, LON0, ALT0 + h, 0, 0, 0, 0, 0,
                int(round(LAT0 * 1e7)), int(round(LON0 * 1e7))))
        elif truth == "hil":
            msgs.append(mavlink.MAVLink_hil_state_quaternion_message(
                0, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, int(round(LAT0 * 1e7)), int(round(LON0 * 1e7)),
                int(round((ALT0 + h) * 1000)), 0, 0, 0, 0, 0, 0, 0, 0))
        for m in msgs:
            out += int(1.7e15 + t * 1e6).to_bytes(8, "big") + m.pack(mav)
    path.write_bytes(bytes(out))
    return path


def _sines(t):
    return (0.03 * math.sin(2 * math.pi * 0.2 * t),           # band 0.16-0.32 Hz
            0.02 * math.sin(2 * math.pi * 0.9 * t + 1.0),     # band 0.64-1.28 Hz
            0.05 * math.sin(2 * math.pi * 0.11 * t + 2.0))    # band 0.08-0.16 Hz


@pytest.mark.parametrize("truth", ["hil", "sim"])
def test_each_axis_error_lands_in_its_band_with_its_rms(tmp_path, truth):
    r = estimate_error(_write(tmp_path / "f.tlog", error=_sines, truth=truth))
    assert r["seconds"] == pytest.approx(115.0, abs=0.5)
    band = {a: {lo: rms for lo, _, rms in r["axes"][a]["bands"]} for a in "xyz"}
    for axis, lo, amp in (("x", 0.16, 0.03), ("y", 0.64, 0.02), ("z", 0.08, 0.05)):
        assert r["axes"][axis]["std_m"] == pytest.approx(amp / math.sqrt(2), rel=0.03)
        assert band[axis][lo] == pytest.approx(amp / math.sqrt(2), rel=0.1)
        others = [v for k, v in band[axis].items() if k not in (lo / 2, lo, 2 * lo)]
        assert max(others) < 0.1 * amp  # nothing far from its frequency
    # a sine's autocorrelation is cos(2 pi f lag): 1/e first at acos(1/e) / (2 pi f)
    assert r["axes"]["x"]["tau_s"] == pytest.approx(math.acos(math.exp(-1)) / (2 * math.pi * 0.2), abs=0.03)
    # the error's change per 0.1 s: a sine's is 2 A sin(pi f 0.1) in amplitude
    assert r["axes"]["y"]["step_std_m"] == pytest.approx(
        2 * 0.02 * math.sin(math.pi * 0.9 * 0.1) / math.sqrt(2), rel=0.05)


def test_a_log_without_the_truth_or_airborne_time_is_a_clear_error(tmp_path, capsys):
    bad = _write(tmp_path / "no-truth.tlog", error=_sines, duration=20.0, truth=None)
    with pytest.raises(ValueError, match="0 samples of HIL_STATE_QUATERNION or SIM_STATE"):
        estimate_error(bad)
    low = _write(tmp_path / "low.tlog", error=_sines, duration=12.0, ground=6.0)
    with pytest.raises(ValueError, match=r"at least 0.5 m up; at least 10 s needed"):
        estimate_error(low)
    assert main([str(bad)]) == 2
    assert "HIL_STATE_QUATERNION" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--record", str(tmp_path / "x.tlog"), str(bad)])


def test_the_vehicles_truth_stream_shows_its_configured_estimate_error(tmp_path):
    """A real ``gsq vehicle`` on the ground with a horizontal and a height error: recorded over
    UDP, estimate - truth is the error the vehicle was configured with (the Airframe's own
    functions at the same simulated times), within the 1e-7 deg of lat/lon (1.1 cm)."""
    from sim.vehicle.dynamics import Airframe

    port = free_udp_port()
    ready = tmp_path / "v.ready"
    args = ("--connect", f"udpin:127.0.0.1:{port}", "--horizontal-error", "0.1,1",
            "--height-error", "0.2,1", "--estimate-bands", "none", "--seed", "3",
            "--duration", "60", "--ready-file", str(ready))
    veh = start_ready(gsq_command("vehicle", *args), ready)
    try:
        out = tmp_path / "rec.tlog"
        assert record(f"udpout:127.0.0.1:{port}", out, 6.0, wait=10.0) > 300
    finally:
        stop_process(veh)
    t, e, h = error_series(out)
    assert t.size > 200 and np.all(h == 0.0)
    af = Airframe(horizontal_error=(0.1, 1.0), height_error=(0.2, 1.0), seed=3)
    want = np.array([(*af.horizontal_error(s), af.height_error(s)) for s in t])
    assert np.max(np.abs(e[:, :2] - want[:, :2])) < 0.015
    assert np.max(np.abs(e[:, 2] - want[:, 2])) < 0.003  # alt in mm
    assert np.std(want, axis=0).min() > 0.03  # the comparison is not between zeros
