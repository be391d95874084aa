"""HIL over loopback (issue 7, docs/hil.md): ``gsq vehicle --motor-input`` and ``gsq hil`` as two
processes, motor commands as DroneCAN RawCommand on the loopback-only multicast CAN bus,
telemetry over MAVLink on 127.0.0.1.

The mission: the thesis' helix shortened to 20 s, one turn of the circle (radius 5 m) climbing
1 -> 4 m while the yaw turns twice (4 pi, through every sector of the table, twice), under PI
output feedback with the sector scheduler. Centred at (0, 5) so that it starts above the
take-off point (a 2 s take-off), landing at 1 m/s: a 34 s plan.
"""
from __future__ import annotations

import json
import subprocess

import pytest

from tools.procs import free_udp_port, gsq_command, start_ready, stop_process

HELIX = ["--scenario", "helix", "--set", "duration=20", "--set", "turns=1", "--set", "yaw_turns=2",
         "--set", "z1=4", "--set", "cy=5", "--control", "pi", "--scheduler", "sector",
         "--descent-rate", "1.0"]

#: stated bounds on the mission leg (telemetry against the reference). Offline, the same
#: mission through the mixer gives rmse 0.95 m, max 1.24 m (most of it the known ~1.2 m lag of
#: the zero-velocity reference x_ss = C^T r on a circle, docs/design.md §Measured before the design).
NOMINAL_RMSE, NOMINAL_MAX = 1.3, 1.8
FAULT_RMSE, FAULT_MAX = 1.8, 2.6


def _fly(tmp_path, vehicle_args=(), hil_args=(), name="run", rc=0):
    port, can_port = free_udp_port(), free_udp_port()
    can = f"udp_multicast:239.74.163.2:{can_port}"
    ready = tmp_path / f"{name}-vehicle.json"
    vlog = open(tmp_path / f"{name}-vehicle.log", "w")
    veh = start_ready(gsq_command("vehicle", "--motor-input", can, "--connect",
                                  f"udpin:127.0.0.1:{port}", "--ready-file", str(ready),
                                  *vehicle_args), ready, log=vlog)
    out = tmp_path / f"{name}.json"
    try:
        hil = subprocess.run(gsq_command("hil", "--can", can, "--connect",
                                         f"udpout:127.0.0.1:{port}", *HELIX, "--report",
                                         "--json", str(out), *hil_args),
                             capture_output=True, text=True, timeout=150)
    finally:
        stop_process(veh)
        vlog.close()
    vtext = (tmp_path / f"{name}-vehicle.log").read_text()
    print(hil.stdout, hil.stderr, vtext, sep="\n")
    assert hil.returncode == rc, hil.stderr
    return json.loads(out.read_text()), hil.stdout, vtext


@pytest.mark.integration
def test_helix_pi_output_feedback_through_can(tmp_path):
    m, text, vtext = _fly(tmp_path, name="nominal")
    assert m["outcome"] == "flown"
    assert m["mission_rmse_m"] < NOMINAL_RMSE and m["mission_max_err_m"] < NOMINAL_MAX, m
    assert m["switches"] >= 8                      # the yaw went through every sector, twice
    assert m["mission_samples"] > 1000
    assert abs(m["rate_hz_achieved"] - 100.0) < 1.0
    assert m["motor_frames"]["sent"] == m["steps"] and m["motor_frames"]["dropped"] == 0
    # --report: rate, jitter, latency
    assert "loop rate" in text and "jitter" in text and "latency telemetry arrival -> CAN" in text
    for k in ("start_jitter_us_p99", "period_jitter_us_p99", "latency_us_median", "latency_us_p99"):
        assert m[k] == m[k] and m[k] >= 0            # measured (not NaN)
    assert m["latency_us_median"] < 10_000            # within one control period
    # the vehicle flew CAN motor commands and saw no late/garbled frames
    assert "motor commands" in vtext and "stale 0, malformed 0" in vtext


@pytest.mark.integration
def test_helix_with_lost_and_late_motor_frames_and_telemetry_delay(tmp_path):
    """10 % of the motor frames lost, the others 5 ms late, telemetry 20 ms late."""
    m, text, vtext = _fly(tmp_path, vehicle_args=("--latency", "0.02"),
                          hil_args=("--drop-motor", "0.1", "--late-motor", "0.005", "--seed", "7"),
                          name="faults")
    assert m["outcome"] == "flown"
    f = m["motor_frames"]
    assert 0.07 < f["dropped"] / (f["dropped"] + f["sent"]) < 0.13
    assert f["delayed"] == f["sent"]               # every frame sent 5 ms late
    assert m["latency_us_median"] > 5000            # ... which the end-to-end latency shows
    assert m["mission_rmse_m"] < FAULT_RMSE and m["mission_max_err_m"] < FAULT_MAX, m
    print(f"faults: rmse {m['mission_rmse_m']:.3f} m, max {m['mission_max_err_m']:.3f} m, "
          f"dropped {f['dropped']} of {f['dropped'] + f['sent']}, latency median "
          f"{m['latency_us_median']:.0f} us p99 {m['latency_us_p99']:.0f} us")


@pytest.mark.integration
def test_100ms_telemetry_delay_diverges_and_the_firmware_stops(tmp_path):
    """Where it breaks: 50 ms of telemetry delay still tracks (docs/hil.md), 100 ms does not;
    the firmware notices (telemetry > --max-error from the reference), stops the motors, exit 1."""
    m, text, vtext = _fly(tmp_path, vehicle_args=("--latency", "0.1"), name="diverge", rc=1)
    assert m["outcome"].startswith("diverged"), m["outcome"]
    assert m["steps"] < 3300                          # ended before the plan did
    assert "timeouts 1" in vtext                      # the motors stopped on the vehicle


@pytest.mark.integration
def test_lost_motor_stream_stops_the_motors(tmp_path):
    """A vehicle whose commands stop (the firmware is killed) cuts its motors after 0.1 s."""
    port, can_port = free_udp_port(), free_udp_port()
    can = f"udp_multicast:239.74.163.2:{can_port}"
    ready = tmp_path / "v.json"
    vlog = open(tmp_path / "v.log", "w")
    veh = start_ready(gsq_command("vehicle", "--motor-input", can, "--connect",
                                  f"udpin:127.0.0.1:{port}", "--ready-file", str(ready)),
                      ready, log=vlog)
    try:
        from mavwire.can_bus import MotorCommandSender, open_bus
        import time

        bus = open_bus(can)
        try:
            snd = MotorCommandSender(bus)
            t0 = time.monotonic()
            while time.monotonic() - t0 < 0.5:
                snd.send([0.6] * 4)     # above hover (0.5 with f_max = m g): lift-off
                time.sleep(0.01)
        finally:
            bus.shutdown()
        time.sleep(0.3)
    finally:
        stop_process(veh)
        vlog.close()
    vtext = (tmp_path / "v.log").read_text()
    assert "timeouts 1" in vtext, vtext


def test_core_limits_inside_the_mixer_authority():
    from gs_core.config import Limits
    from gs_core.params import Params
    from sim.vehicle.motor_input import hil_mixer
    from tools.cmd_hil import core_limits

    mx = hil_mixer(Params())
    lim = core_limits(Limits(), mx)
    a = mx.authority()
    assert lim.u_ang_max == pytest.approx(a)
    assert lim.u1_max == pytest.approx(19.6)
    assert a[2] == pytest.approx(0.392, abs=1e-3) and a[0] == pytest.approx(3.136, abs=1e-3)


def test_bad_fault_options_are_user_errors():
    from tools.cli import main

    assert main(["hil", "--drop-motor", "1.5"]) == 2
    assert main(["hil", "--late-motor", "-1"]) == 2
