"""Telemetry -> measurement with real MAVLink bytes (encoded and parsed by pymavlink)."""
import math

import numpy as np
import pytest

import mavbridge  # noqa: F401  (MAVLink 2)
from mavbridge.link import Received, mavlink
from mavbridge.telemetry import Telemetry

_TX = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
_RX = mavlink.MAVLink(None)


def _wire(msg):
    """Encode to bytes and parse back, as they would arrive."""
    buf = msg.pack(_TX)
    return _RX.parse_buffer(buf)[0]


def _feed(t: Telemetry, msg):
    return t.update(Received(_wire(msg), 0.0))


def test_local_position_ned_becomes_enu():
    t = Telemetry()
    kind = _feed(t, _TX.local_position_ned_encode(1000, 1.0, 2.0, -3.0, 0.1, 0.2, -0.3))
    assert kind == "position" and t.pos_time == 1.0
    assert np.allclose(t.pos, [2.0, 1.0, 3.0]) and np.allclose(t.vel, [0.2, 0.1, 0.3])


def test_attitude_yaw_becomes_model_yaw():
    t = Telemetry()
    _feed(t, _TX.attitude_encode(500, 0.0, 0.0, 0.0, 0, 0, 0))  # facing north
    assert t.euler[2] == pytest.approx(math.pi / 2)
    _feed(t, _TX.attitude_encode(600, 0.1, -0.2, math.pi / 2, 0, 0, 0))  # facing east
    th, ph, ps = t.euler
    assert ps == pytest.approx(0.0, abs=1e-6) and th == pytest.approx(0.2, abs=1e-6)
    assert ph == pytest.approx(0.1, abs=1e-6)


def test_out_of_order_and_duplicates_are_dropped_and_counted():
    t = Telemetry()
    _feed(t, _TX.local_position_ned_encode(2000, 1, 1, -1, 0, 0, 0))
    assert _feed(t, _TX.local_position_ned_encode(2000, 5, 5, -5, 0, 0, 0)) is None
    assert _feed(t, _TX.local_position_ned_encode(1500, 5, 5, -5, 0, 0, 0)) is None
    assert np.allclose(t.pos, [1, 1, 1])
    assert t.stats["local_position_ned_duplicate"] == 1
    assert t.stats["local_position_ned_out_of_order"] == 1
    assert t.fault == ""


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_telemetry_is_a_fault(bad):
    t = Telemetry()
    _feed(t, _TX.local_position_ned_encode(1000, 1, 1, -1, 0, 0, 0))
    assert _feed(t, _TX.local_position_ned_encode(1100, bad, 1, -1, 0, 0, 0)) is None
    assert np.allclose(t.pos, [1, 1, 1])
    assert "non-finite LOCAL_POSITION_NED" == t.fault
    t2 = Telemetry()
    assert _feed(t2, _TX.attitude_encode(10, 0, bad, 0, 0, 0, 0)) is None
    assert t2.fault == "non-finite ATTITUDE"


def test_odometry_position_velocity_and_attitude():
    t = Telemetry()
    q = [math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)]  # yaw 90 deg NED: facing east
    msg = _TX.odometry_encode(3_000_000, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
                              1.0, 2.0, -3.0, q, 1.0, 0.0, 0.0, 0, 0, 0, [math.nan] * 21,
                              [math.nan] * 21, 0, 0, 0)
    assert _feed(t, msg) == "position"
    assert np.allclose(t.pos, [2.0, 1.0, 3.0])
    assert np.allclose(t.vel, [1.0, 0.0, 0.0], atol=1e-6)  # 1 m/s forward = east
    assert t.euler[2] == pytest.approx(0.0, abs=1e-6)


def test_heartbeat_state():
    t = Telemetry()
    _feed(t, _TX.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                  mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                                  6 << 16, mavlink.MAV_STATE_ACTIVE))
    assert t.armed and t.custom_mode == 6 << 16
