"""The vehicle's HIL motor-command input: RawCommand frames -> rotor forces -> u, the motor
timeout, and the vehicle flying motor commands (docs/hil.md)."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from gs_core.params import Params
from mavwire.can_bus import MotorCommandReader, MotorCommandSender, encode_raw_command, open_bus
from sim.vehicle.config import VehicleConfig
from sim.vehicle.core import Vehicle
from sim.vehicle.motor_input import MotorInput, hil_mixer

P = Params()


def _frames_to_u(u, mixer):
    c = mixer.throttle(mixer.forces(u))
    reader = MotorCommandReader()
    cmd = None
    for m in encode_raw_command(c, node_id=10, transfer_id=3):
        cmd = reader.feed(m, t=0.0)
    assert cmd is not None and reader.counters["ok"] == 1
    mi = MotorInput(mixer)
    mi.accept(cmd.throttles, 0.0)
    return mi


@pytest.mark.parametrize("u", [(9.8, 0.0, 0.0, 0.0), (11.0, 1.5, -2.0, 0.2), (8.0, -2.5, 1.0, -0.3)])
def test_frames_to_forces_to_u(u):
    mx = hil_mixer(P)
    mi = _frames_to_u(np.array(u), mx)
    F_expected = mx.forces(np.array(u))
    # one 14-bit step of the command: dF = 2 c f_max / 8191 at most
    assert np.allclose(mi.forces, F_expected, atol=2 * mx.f_max / 8191)
    # the u the rotors deliver (the mixer's priority gives up yaw first) comes back up to the
    # 14-bit quantisation of the command
    du = np.abs(np.array(mi.u) - mx.mix(np.array(u)).u)
    assert du[0] < 0.01 and du[1] < 0.01 and du[2] < 0.01 and du[3] < 0.002, du


def test_inside_the_authority_u_round_trips():
    mx = hil_mixer(P)
    a = mx.authority()
    u = np.array([P.g, 0.5 * a[0], 0.0, 0.0])
    mi = _frames_to_u(u, mx)
    assert np.allclose(mi.u, u, atol=0.01)
    u = np.array([P.g, 0.0, 0.0, 0.8 * a[2]])
    mi = _frames_to_u(u, mx)
    assert np.allclose(mi.u, u, atol=0.01)


def test_hover_throttles_give_g():
    mx = hil_mixer(P)
    mi = MotorInput(mx)
    mi.accept(mx.throttle(mx.hover_forces), 1.0)
    assert mi.u[0] == pytest.approx(P.g, rel=1e-3)
    assert max(abs(v) for v in mi.u[1:]) < 1e-3
    assert mi.active(1.0)


def test_motor_timeout_stops_motors():
    mi = MotorInput(hil_mixer(P), timeout=0.1)
    assert mi.command(0.0) is None and not mi.active(0.0)
    mi.accept([0.8] * 4, 1.0)
    assert mi.command(1.05) == mi.u
    assert mi.command(1.09) == mi.u
    assert mi.command(1.11) is None            # older than the timeout: motors off
    assert mi.timeouts == 1 and not mi.active(1.11)
    mi.accept([0.0] * 4, 2.0)                  # a zero command: fresh but not armed
    assert mi.command(2.0) == (0.0, 0.0, 0.0, 0.0) and not mi.active(2.0)


def test_bad_commands_refused():
    mi = MotorInput(hil_mixer(P))
    with pytest.raises(ValueError):
        mi.accept([0.5, 0.5], 0.0)
    with pytest.raises(ValueError):
        MotorInput(hil_mixer(P), timeout=0.0)


def test_config_motor_input_keys():
    cfg = VehicleConfig(motor_input="virtual", motor_timeout=0.2, motor_f_max=30.0)
    assert cfg.motor_input == "virtual"
    with pytest.raises(ValueError):
        VehicleConfig(motor_input="virtual", lockstep=True)
    with pytest.raises(ValueError):
        VehicleConfig(motor_timeout=0.0)
    with pytest.raises(ValueError):
        VehicleConfig(motor_thrust_model=2.0)


def test_vehicle_flies_motor_commands_then_failsafe_stops_them():
    v = Vehicle(VehicleConfig(motor_input="virtual"))
    mx = v.motor.mixer
    climb = mx.throttle(mx.forces(np.array([P.g * 1.2, 0.0, 0.0, 0.0])))
    for _ in range(100):                        # 1 s of 100 Hz commands, 20 % above hover
        v.motor.accept(climb, v.t)
        v.advance(10)
    assert v.commander.armed
    z_top = v.airframe.x[2]
    assert 0.5 < z_top < 2.0                    # 0.5 * 0.2 g * ~0.97 s^2 (motor lag) ~ 0.9 m
    v.advance(250)                              # commands stop: motors off after 0.1 s
    assert not v.commander.armed and v.motor.timeouts == 1
    assert v.airframe.u[0] < 0.5
    v.advance(3000)
    assert v.airframe.on_ground and v.airframe.x[2] == 0.0


def test_vehicle_yaw_from_motor_commands():
    v = Vehicle(VehicleConfig(motor_input="virtual"))
    mx = v.motor.mixer
    c = mx.throttle(mx.forces(np.array([P.g * 1.05, 0.0, 0.0, 0.3])))
    for _ in range(100):
        v.motor.accept(c, v.t)
        v.advance(10)
    x = v.airframe.x
    assert x[5] > 0.05                          # +u4 turns +psi (rotors 1 and 3 spin CW)
    assert abs(x[3]) < 1e-6 and abs(x[4]) < 1e-6  # no roll / pitch


@pytest.mark.integration
def test_server_reads_can_frames_on_a_virtual_bus(tmp_path):
    from sim.vehicle.server import VehicleServer

    chan = f"virtual:hil-test-{time.monotonic_ns()}"
    cfg = VehicleConfig(connect="udpin:127.0.0.1:0", motor_input=chan, duration=3.0)
    out = open(tmp_path / "out.txt", "w")
    srv = VehicleServer(cfg, out=out)
    th = threading.Thread(target=srv.run, kwargs={"install_signals": False})
    th.start()
    bus = open_bus(chan)
    try:
        snd = MotorCommandSender(bus)
        mx = srv.vehicle.motor.mixer
        c = mx.throttle(mx.forces(np.array([P.g * 1.2, 0.0, 0.0, 0.0])))
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0:
            snd.send(c)
            time.sleep(0.01)
        z = srv.vehicle.airframe.x[2]
        armed = srv.vehicle.commander.armed
    finally:
        srv.stop_requested = True
        th.join(10)
        bus.shutdown()
        out.close()
    assert armed and z > 0.3
    assert srv.motor_reader.counters["ok"] > 50
    text = (tmp_path / "out.txt").read_text()
    assert "motor input on CAN" in text and "motor commands" in text
