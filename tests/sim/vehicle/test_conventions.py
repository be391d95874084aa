"""The simulated vehicle's own check of the wire conventions: known states out as real
MAVLink bytes, known setpoints in, mode numbers, all against literal values from MAVLink's
and the autopilots' definitions (never against :mod:`mavwire.frames`, which the vehicle
and the bridge share, so that an error there cannot cancel out between the two).

Sources: MAVLink ``message_definitions/v1.0/common.xml`` (LOCAL_POSITION_NED: x north, y
east, z down; ATTITUDE: roll, pitch, yaw of the FRD body; ATTITUDE_QUATERNION and
SET_ATTITUDE_TARGET.q: w, x, y, z, from MAV_FRAME_LOCAL_NED to MAV_FRAME_BODY_FRD;
GLOBAL_POSITION_INT.hdg: cdeg from north; ODOMETRY velocity in the child frame, body FRD);
PX4-Autopilot ``src/modules/commander/px4_custom_mode.h`` (main mode in bits 16-23, sub mode
in 24-31; AUTO 4, OFFBOARD 6, AUTO sub LOITER 3, LAND 6); ArduPilot ``ArduCopter/mode.h``
(GUIDED 4, LAND 9). The model state (thesis, world ENU, body FLU, psi = 0 nose east):
``x = (x, y, z, theta, phi, psi, xdot, ydot, zdot, theta_dot, phi_dot, psi_dot)``.
"""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from sim.vehicle.config import VehicleConfig
from sim.vehicle.core import Vehicle
from sim.vehicle.personality import ARDUPILOT, PX4
from sim.vehicle.setpoints import decode_setpoint
from sim.vehicle.telemetry import Snapshot

H = 0.7071067811865476                               # cos 45 deg = sin 45 deg
C15, S15 = 0.9659258262890683, 0.25881904510252074   # half of 30 deg
C5, S5 = 0.9961946980917455, 0.08715574274765817     # half of 10 deg
DEG = math.pi / 180


def _on_the_wire(msg):
    """Pack with a real encoder and parse the bytes back (what a peer receives)."""
    buf = msg.pack(M.MAVLink(None, 1, 1))
    assert buf[0] == 0xFD  # MAVLink 2
    parser = M.MAVLink(None, 255, 190)
    out = parser.parse_buffer(buf)
    assert out is not None and len(out) == 1
    return out[0]


def _state(pos=(0.0, 0.0, 0.0), theta=0.0, phi=0.0, psi=0.0, vel=(0.0, 0.0, 0.0),
           rates=(0.0, 0.0, 0.0)):
    x = [*pos, theta, phi, psi, *vel, *rates]
    return Snapshot(0, 1.0, x, [*pos, psi])


@pytest.fixture(scope="module")
def telemetry():
    return Vehicle(VehicleConfig()).telemetry


def test_position_and_velocity_are_ned(telemetry):
    # 1 m east, 2 m north, 3 m up, moving 0.5 m/s east and 0.25 m/s up
    s = _state(pos=(1.0, 2.0, 3.0), vel=(0.5, 0.0, 0.25))
    m = _on_the_wire(telemetry.build("LOCAL_POSITION_NED", s))
    assert (m.x, m.y, m.z) == pytest.approx((2.0, 1.0, -3.0))
    assert (m.vx, m.vy, m.vz) == pytest.approx((0.0, 0.5, -0.25))


@pytest.mark.parametrize("model,euler,q,hdg", [
    ((0.0, 0.0, math.pi / 2), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), 0),            # nose north
    ((0.0, 0.0, 0.0), (0.0, 0.0, math.pi / 2), (H, 0.0, 0.0, H), 9000),              # nose east
    ((0.0, 0.0, -math.pi / 2), (0.0, 0.0, math.pi), (0.0, 0.0, 0.0, 1.0), 18000),   # nose south
    ((0.0, 30 * DEG, math.pi / 2), (30 * DEG, 0.0, 0.0), (C15, S15, 0.0, 0.0), 0),  # right side down
    ((-10 * DEG, 0.0, math.pi / 2), (0.0, 10 * DEG, 0.0), (C5, 0.0, S5, 0.0), 0),   # nose up
])
def test_attitude_messages_of_known_attitudes(telemetry, model, euler, q, hdg):
    theta, phi, psi = model
    s = _state(theta=theta, phi=phi, psi=psi)
    a = _on_the_wire(telemetry.build("ATTITUDE", s))
    assert (a.roll, a.pitch) == pytest.approx(euler[:2], abs=1e-6)
    assert math.cos(a.yaw - euler[2]) == pytest.approx(1.0)   # +-pi are the same heading
    aq = _on_the_wire(telemetry.build("ATTITUDE_QUATERNION", s))
    got = (aq.q1, aq.q2, aq.q3, aq.q4)
    sign = 1.0 if sum(g * e for g, e in zip(got, q)) >= 0 else -1.0   # q and -q: one attitude
    assert tuple(sign * g for g in got) == pytest.approx(q, abs=1e-6)
    assert _on_the_wire(telemetry.build("GLOBAL_POSITION_INT", s)).hdg == hdg


def test_body_rates_are_frd(telemetry):
    # level, nose east: roll rate phi_dot 0.2 (right side going down), nose going down at
    # theta_dot 0.1 (MAVLink pitchspeed -0.1), turning left (counter-clockwise) at 0.5 rad/s
    # (MAVLink yawspeed, clockwise from above, -0.5)
    s = _state(rates=(0.1, 0.2, 0.5))
    a = _on_the_wire(telemetry.build("ATTITUDE", s))
    assert (a.rollspeed, a.pitchspeed, a.yawspeed) == pytest.approx((0.2, -0.1, -0.5))


def test_odometry_velocity_is_in_body_frd(telemetry):
    # nose east, flying east at 0.5 m/s and climbing 0.25 m/s: forward +0.5, down -0.25
    s = _state(vel=(0.5, 0.0, 0.25))
    o = _on_the_wire(telemetry.build("ODOMETRY", s))
    assert (o.frame_id, o.child_frame_id) == (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD)
    assert (o.vx, o.vy, o.vz) == pytest.approx((0.5, 0.0, -0.25), abs=1e-6)


def _sat(q, rates=(0.0, 0.0, 0.0), mask=0):
    enc = M.MAVLink(None, 255, 190)
    return _on_the_wire(enc.set_attitude_target_encode(0, 1, 1, mask, list(q), *rates, 0.5))


@pytest.mark.parametrize("q,model", [
    ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, math.pi / 2)),          # zero rotation = level, nose north
    ((H, 0.0, 0.0, H), (0.0, 0.0, 0.0)),                      # yaw 90 deg = nose east
    ((C15, S15, 0.0, 0.0), (0.0, 30 * DEG, math.pi / 2)),     # roll right 30 deg
    ((C5, 0.0, S5, 0.0), (-10 * DEG, 0.0, math.pi / 2)),      # nose up 10 deg
])
def test_set_attitude_target_of_known_quaternions(q, model):
    for p in (PX4, ARDUPILOT):
        t, why = decode_setpoint(_sat(q), p, max_body_rate=20)
        assert why is None
        assert t.angles == pytest.approx(model, abs=1e-6)


def test_set_attitude_target_body_rates_become_model_euler_rates():
    # level, nose north: body FRD (p, q, r) = (0.2, -0.1, -0.5) is phi_dot 0.2, theta_dot 0.1,
    # psi_dot 0.5
    t, why = decode_setpoint(_sat((1.0, 0.0, 0.0, 0.0), rates=(0.2, -0.1, -0.5)), PX4,
                             max_body_rate=20)
    assert why is None
    assert t.euler_rates == pytest.approx((0.1, 0.2, 0.5), abs=1e-6)


def test_mode_numbers_as_the_autopilots_define_them():
    # PX4: DO_SET_MODE param2 = main mode, param3 = sub mode; HEARTBEAT.custom_mode packs them
    assert PX4.mode_from_do_set_mode(1, 4, 6).custom_mode == 0x06040000   # AUTO.LAND
    assert PX4.mode_from_do_set_mode(1, 4, 6).name == "AUTO.LAND"
    assert PX4.mode_from_do_set_mode(1, 6, 0).custom_mode == 0x00060000   # OFFBOARD
    assert PX4.mode_by_custom(0x03040000).name == "AUTO.LOITER"
    # ArduCopter: DO_SET_MODE param2 = HEARTBEAT.custom_mode = Mode::Number
    assert ARDUPILOT.mode_from_do_set_mode(1, 4, 0).name == "GUIDED"
    assert ARDUPILOT.mode_from_do_set_mode(1, 9, 0).name == "LAND"
    assert ARDUPILOT.mode_by_custom(20).name == "GUIDED_NOGPS"
