import math

import numpy as np
import pytest
from pymavlink import mavutil

from mavwire import frames
from mavbridge.setpoint import TYPE_MASK_NO_RATES, SetpointMapping, attitude_setpoint
from mavwire.tlog import TlogWriter

G = 9.8


def _x(theta=0.0, phi=0.0, psi=0.0, rates=(0.0, 0.0, 0.0)):
    x = np.zeros(12)
    x[3:6] = theta, phi, psi
    x[9:12] = rates
    return x


def test_hover_thrust_mapping():
    m = SetpointMapping(hover_thrust=0.39, g=G)
    assert attitude_setpoint(np.array([G, 0, 0, 0]), _x(), m).thrust == pytest.approx(0.39)
    assert attitude_setpoint(np.array([2 * G, 0, 0, 0]), _x(), m).thrust == pytest.approx(0.78)
    assert attitude_setpoint(np.array([10 * G, 0, 0, 0]), _x(), m).thrust == 1.0
    assert attitude_setpoint(np.array([-1.0, 0, 0, 0]), _x(), m).thrust == 0.0


def test_model_pitch_forward_is_mavlink_nose_down_facing_east():
    sp = attitude_setpoint(np.array([G, 0, 0, 0]), _x(theta=0.2), SetpointMapping())
    roll, pitch, yaw = sp.euler
    assert pitch == pytest.approx(-0.2) and roll == pytest.approx(0.0, abs=1e-12)
    assert yaw == pytest.approx(math.pi / 2)  # model yaw 0 = east = NED yaw +90 deg
    assert np.linalg.norm(sp.q) == pytest.approx(1.0, abs=1e-12)
    # the thrust axis (body -z FRD) points north-east-down with an east component
    R = frames.R_ned_frd_from_quat(np.array(sp.q))
    up_body = R @ np.array([0.0, 0.0, -1.0])
    assert up_body[1] > 0.15  # tilted towards east


def test_tilt_and_rate_limits():
    m = SetpointMapping(max_tilt=0.3, max_rate=1.0)
    sp = attitude_setpoint(np.array([G, 0, 0, 0]), _x(theta=0.8, phi=-0.9, rates=(5.0, -5.0, 3.0)), m)
    roll, pitch, _ = sp.euler
    assert abs(pitch) == pytest.approx(0.3) and abs(roll) == pytest.approx(0.3)
    assert all(abs(v) <= 1.0 for v in sp.body_rates)


def test_attitude_only_mode_and_bad_input():
    sp = attitude_setpoint(np.array([G, 0, 0, 0]), _x(rates=(1, 1, 1)), SetpointMapping(send_rates=False))
    assert sp.type_mask == TYPE_MASK_NO_RATES and sp.body_rates == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="non-finite"):
        attitude_setpoint(np.array([np.nan, 0, 0, 0]), _x(), SetpointMapping())
    with pytest.raises(ValueError, match="shape"):
        attitude_setpoint(np.zeros(3), _x(), SetpointMapping())
    with pytest.raises(ValueError, match="hover_thrust"):
        SetpointMapping(hover_thrust=1.5)


def test_tlog_is_read_back_by_pymavlink(tmp_path):
    path = tmp_path / "f.tlog"
    mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.robust_parsing = True
    with TlogWriter(path) as w:
        for k in range(5):
            msg = mav.attitude_encode(k * 10, 0.1 * k, 0.0, 0.0, 0.0, 0.0, 0.0)
            w.write(msg.pack(mav), t=1_700_000_000.0 + k)
    log = mavutil.mavlink_connection(str(path))
    got = []
    while (m := log.recv_match(type="ATTITUDE")) is not None:
        got.append((m.time_boot_ms, round(m.roll, 6), m._timestamp))
    assert [g[0] for g in got] == [0, 10, 20, 30, 40]
    assert got[2][2] == pytest.approx(1_700_000_002.0)


# -- the profile model's command (mavbridge.setpoint.profile_setpoint) ---------------------

def _profile(boost=False):
    from gs_core.vehicle_profile import AxisResponse, VehicleProfile

    return VehicleProfile(name="p", hover_thrust=0.39, angle_boost=boost,
                          roll=AxisResponse(8.0), pitch=AxisResponse(8.0), yaw=AxisResponse(5.0))


def test_profile_setpoint_sends_the_commanded_attitude_without_rates():
    from mavbridge.setpoint import profile_setpoint

    sp = profile_setpoint(np.array([G, 0.2, -0.1, 1.0 + 4 * math.pi]), _profile())
    assert sp.type_mask == TYPE_MASK_NO_RATES == 7 and sp.body_rates == (0.0, 0.0, 0.0)
    assert np.linalg.norm(sp.q) == pytest.approx(1.0, abs=1e-12)
    th, ph, ps = frames.model_euler_from_quat_ned_frd(np.array(sp.q))
    assert (th, ph) == (pytest.approx(0.2), pytest.approx(-0.1))
    assert ps == pytest.approx(1.0)  # any number of turns: the same heading
    assert sp.thrust == pytest.approx(0.39)


def test_profile_setpoint_thrust_with_angle_boost_and_tilt_clip():
    from mavbridge.setpoint import profile_setpoint

    u = np.array([G, 0.3, 0.2, 0.0])
    plain = profile_setpoint(u, _profile(False))
    boost = profile_setpoint(u, _profile(True))
    assert plain.thrust == pytest.approx(0.39)
    assert boost.thrust == pytest.approx(0.39 * math.cos(0.3) * math.cos(0.2))
    sp = profile_setpoint(np.array([2 * G, 0.8, 0.6, 0.0]), _profile(), SetpointMapping(max_tilt=0.5))
    th, ph, _ = frames.model_euler_from_quat_ned_frd(np.array(sp.q))
    assert math.hypot(th, ph) == pytest.approx(0.5)
    assert th / ph == pytest.approx(0.8 / 0.6)
    assert sp.thrust == pytest.approx(0.78)
    assert profile_setpoint(np.array([10 * G, 0, 0, 0]), _profile()).thrust == 1.0


def test_profile_setpoint_bad_input():
    from mavbridge.setpoint import profile_setpoint

    with pytest.raises(ValueError, match="non-finite"):
        profile_setpoint(np.array([G, np.inf, 0, 0]), _profile())
    with pytest.raises(ValueError, match="shape"):
        profile_setpoint(np.zeros(3), _profile())
    with pytest.raises(ValueError, match="VehicleProfile"):
        profile_setpoint(np.array([G, 0, 0, 0]), SetpointMapping())
