"""Known values of the wire conventions, as MAVLink and the autopilots define them.

Every expected number below is a literal taken from the definitions, never the output of
another function of :mod:`mavwire`, so that a convention error in the shared module cannot
cancel out between the bridge and the simulated vehicle (which both use it).

Sources:

- MAVLink ``message_definitions/v1.0/common.xml``: ``LOCAL_POSITION_NED`` (x north, y east,
  z down), ``ATTITUDE`` (roll, pitch, yaw; "right-handed, Z-down, X-front, Y-right"),
  ``ATTITUDE_QUATERNION`` / ``SET_ATTITUDE_TARGET.q`` ("Attitude quaternion (w, x, y, z order,
  zero-rotation is 1, 0, 0, 0) from MAV_FRAME_LOCAL_NED to MAV_FRAME_BODY_FRD", i.e. the
  rotation taking body FRD vectors into NED), ``MAV_FRAME_BODY_FRD``.
- MAVLink ``message_definitions/v1.0/minimal.xml``: ``MAV_TYPE`` (GCS 6, ONBOARD_CONTROLLER
  18, GIMBAL 26, ADSB 27, CAMERA 30), ``MAV_AUTOPILOT_INVALID`` 8.
- PX4-Autopilot ``src/modules/commander/px4_custom_mode.h``: ``PX4_CUSTOM_MAIN_MODE``
  MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7;
  ``PX4_CUSTOM_SUB_MODE_AUTO`` READY 1 ... LOITER 3, RTL 5, LAND 6; ``union px4_custom_mode
  { struct { uint16_t reserved; uint8_t main_mode; uint8_t sub_mode; }; uint32_t data; }``
  (little-endian: main_mode is bits 16-23, sub_mode bits 24-31).
- ArduPilot ``ArduCopter/mode.h``: ``enum class Mode::Number`` STABILIZE 0, ALT_HOLD 2,
  GUIDED 4, LOITER 5, RTL 6, LAND 9, BRAKE 17, GUIDED_NOGPS 20.
- The model frame (thesis eq. (4.1)): world ENU, body FLU, Gamma = Rz(psi) Ry(theta) Rx(phi);
  psi = 0 is nose east, psi = pi/2 nose north.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mavwire import frames, modes

C15, S15 = 0.9659258262890683, 0.25881904510252074   # cos, sin of 15 deg (half of 30 deg)
C5, S5 = 0.9961946980917455, 0.08715574274765817     # cos, sin of 5 deg (half of 10 deg)
H = 0.7071067811865476                               # cos 45 deg = sin 45 deg
DEG = math.pi / 180


def rotate(q, v):
    """v rotated by the unit quaternion q = (w, x, y, z) (Hamilton, q v q*): written out here,
    not taken from mavwire."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 (q_vec x v); v' = v + w t + q_vec x t
    tx, ty, tz = 2 * (y * vz - z * vy), 2 * (z * vx - x * vz), 2 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx))


# -- vectors ----------------------------------------------------------------------
def test_a_known_position_enu_to_ned_and_back():
    # 1 m east, 2 m north, 3 m up = 2 m north, 1 m east, 3 m below zero (z down)
    assert frames.enu_to_ned([1.0, 2.0, 3.0]).tolist() == [2.0, 1.0, -3.0]
    assert frames.ned_to_enu([2.0, 1.0, -3.0]).tolist() == [1.0, 2.0, 3.0]


def test_a_known_body_vector_flu_to_frd():
    # 1 forward, 2 to the left, 3 up = 1 forward, -2 to the right, -3 down
    assert frames.flu_to_frd([1.0, 2.0, 3.0]).tolist() == [1.0, -2.0, -3.0]
    assert frames.frd_to_flu([1.0, -2.0, -3.0]).tolist() == [1.0, 2.0, 3.0]


# -- attitude ---------------------------------------------------------------------
# (model theta, phi, psi) -> MAVLink (roll, pitch, yaw) and SET_ATTITUDE_TARGET q (w, x, y, z)
KNOWN_ATTITUDES = [
    # level, nose north: MAVLink's zero rotation (1, 0, 0, 0)
    ((0.0, 0.0, math.pi / 2), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)),
    # level, nose east: yaw +90 deg (clockwise from north, seen from above), q about +z(down)
    ((0.0, 0.0, 0.0), (0.0, 0.0, math.pi / 2), (H, 0.0, 0.0, H)),
    # level, nose west: yaw -90 deg
    ((0.0, 0.0, math.pi), (0.0, 0.0, -math.pi / 2), (H, 0.0, 0.0, -H)),
    # nose north, right side down 30 deg: the model's phi > 0 turns body left (+y) up
    ((0.0, 30 * DEG, math.pi / 2), (30 * DEG, 0.0, 0.0), (C15, S15, 0.0, 0.0)),
    # nose north, nose up 10 deg: the model's theta > 0 is nose down, so theta = -10 deg
    ((-10 * DEG, 0.0, math.pi / 2), (0.0, 10 * DEG, 0.0), (C5, 0.0, S5, 0.0)),
]


@pytest.mark.parametrize("model,euler,q", KNOWN_ATTITUDES)
def test_known_attitudes_as_mavlink_defines_them(model, euler, q):
    assert np.allclose(frames.mavlink_euler_from_model(*model), euler, atol=1e-12)
    assert np.allclose(frames.quat_ned_frd_from_model(*model), q, atol=1e-12)
    assert np.allclose(frames.model_euler_from_quat_ned_frd(q), model, atol=1e-9)
    assert np.allclose(frames.model_euler_from_mavlink(*euler), model, atol=1e-12)


def test_the_quaternions_rotate_body_frd_into_ned():
    """The physical meaning of q, checked with a rotation written out in this test."""
    fwd, right, down = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
    q_east = frames.quat_ned_frd_from_model(0.0, 0.0, 0.0)          # level, nose east
    assert np.allclose(rotate(q_east, fwd), (0.0, 1.0, 0.0))          # forward = east
    assert np.allclose(rotate(q_east, right), (-1.0, 0.0, 0.0))       # right = south
    q_roll = frames.quat_ned_frd_from_model(0.0, 30 * DEG, math.pi / 2)
    assert np.allclose(rotate(q_roll, right), (0.0, C15**2 - S15**2, 2 * C15 * S15))  # right wing down
    q_pitch = frames.quat_ned_frd_from_model(-10 * DEG, 0.0, math.pi / 2)
    assert rotate(q_pitch, fwd)[2] == pytest.approx(-math.sin(10 * DEG))  # nose up: forward has -down
    assert np.allclose(rotate(q_pitch, down), (math.sin(10 * DEG), 0.0, math.cos(10 * DEG)))


def test_known_body_rates():
    # level: the model's Euler rates (theta_dot, phi_dot, psi_dot) are FLU body rates; MAVLink's
    # rollspeed, pitchspeed, yawspeed are about FRD x, y, z: p = phi_dot, q = -theta_dot (theta > 0
    # is nose down, pitchspeed > 0 nose up), r = -psi_dot (psi counter-clockwise from above,
    # yawspeed clockwise)
    assert np.allclose(frames.body_rates_frd_from_model_euler_rates(0, 0, 0, 0.1, 0.2, 0.5),
                       (0.2, -0.1, -0.5), atol=1e-12)
    assert np.allclose(frames.model_euler_rates_from_body_rates_frd(0, 0, 0, 0.2, -0.1, -0.5),
                       (0.1, 0.2, 0.5), atol=1e-12)
    assert frames.mavlink_yaw_rate_from_model(0.5) == -0.5


def test_wrap_is_minus_pi_exclusive_to_pi_inclusive():
    assert frames.wrap_pi(math.pi) == pytest.approx(math.pi)
    assert frames.wrap_pi(-math.pi) == pytest.approx(math.pi)
    assert frames.wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


# -- modes ------------------------------------------------------------------------
def test_px4_custom_modes_as_px4_custom_mode_h_packs_them():
    assert modes.px4_mode("OFFBOARD") == 0x00060000 == 393216
    assert modes.px4_mode("POSCTL") == 0x00030000
    assert modes.px4_mode("AUTO", "LOITER") == 0x03040000 == 50593792
    assert modes.px4_mode("AUTO", "LAND") == 0x06040000 == 100925440
    assert modes.px4_mode("AUTO", "RTL") == 0x05040000
    assert modes.px4_custom_mode(6) == 393216 and modes.px4_custom_mode(4, 6) == 100925440
    assert modes.px4_mode_name(0x06040000) == "AUTO.LAND"
    assert modes.px4_mode_name(0x00060000) == "OFFBOARD"
    assert (modes.PX4_MAIN["OFFBOARD"], modes.PX4_MAIN["AUTO"], modes.PX4_MAIN["STABILIZED"]) == (6, 4, 7)
    assert (modes.PX4_AUTO_SUB["LOITER"], modes.PX4_AUTO_SUB["LAND"]) == (3, 6)


def test_arducopter_mode_numbers_as_mode_h_numbers_them():
    a = modes.ARDUCOPTER
    assert (a["STABILIZE"], a["ALT_HOLD"], a["GUIDED"], a["LOITER"], a["RTL"], a["LAND"]) == (0, 2, 4, 5, 6, 9)
    assert (a["BRAKE"], a["GUIDED_NOGPS"]) == (17, 20)
    assert modes.arducopter_mode_name(4) == "GUIDED" and modes.arducopter_mode_name(9) == "LAND"


def test_heartbeat_types_that_are_no_vehicle():
    assert modes.NOT_VEHICLE_TYPES == {6, 18, 26, 27, 30}
    assert modes.MAV_AUTOPILOT_INVALID == 8


def test_the_non_vehicle_heartbeat_types_are_mavlinks():
    """mavwire.modes' numeric constants are MAVLink's own enum values (checked against the
    dialect, not against another copy of the numbers)."""
    from pymavlink.dialects.v20 import common as m

    from mavwire.modes import MAV_AUTOPILOT_INVALID, NOT_VEHICLE_TYPES

    assert NOT_VEHICLE_TYPES == {m.MAV_TYPE_GCS, m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_TYPE_GIMBAL,
                                 m.MAV_TYPE_ADSB, m.MAV_TYPE_CAMERA}
    assert MAV_AUTOPILOT_INVALID == m.MAV_AUTOPILOT_INVALID
