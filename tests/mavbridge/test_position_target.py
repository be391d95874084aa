"""The targets the autopilot's own position controller is given (SET_POSITION_TARGET_LOCAL_NED)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink import mavutil

from gs_core.reference import FlatSample, make_scenario
from mavwire import frames
from mavwire.modes import ARDUCOPTER, px4_mode
from mavbridge.position_target import (CSV_COLUMNS, TYPE_MASK_FULL, TYPE_MASK_POS_YAW, FlyConfig,
                                       land_mode, position_target)

M = mavutil.mavlink


def _sample(**kw):
    d = dict(p=(1.0, 2.0, 3.0), v=(0.5, -0.25, 0.1), a=(0.2, 0.3, -0.4), psi=0.0, psi_dot=0.3, psi_ddot=0.0)
    d.update(kw)
    return FlatSample(**d)


def test_feedforward_target_is_the_reference_in_ned():
    pt = position_target(_sample(), feedforward=True)
    assert pt.type_mask == TYPE_MASK_FULL == 0
    assert pt.pos == (2.0, 1.0, -3.0)          # north = y, east = x, down = -z
    assert pt.vel == (-0.25, 0.5, -0.1)
    assert pt.acc == (0.3, 0.2, 0.4)
    assert pt.yaw == pytest.approx(math.pi / 2)  # model yaw 0 faces east: NED yaw +90 deg
    assert pt.yaw_rate == pytest.approx(-0.3)    # counter-clockwise about up is negative about down


def test_position_and_yaw_only_target_ignores_the_rest():
    pt = position_target(_sample(psi=math.pi / 2), feedforward=False)
    assert pt.type_mask == TYPE_MASK_POS_YAW
    ignored = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
               | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
               | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
               | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
    assert pt.type_mask == ignored
    assert not pt.type_mask & (M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE)
    assert pt.pos == (2.0, 1.0, -3.0) and pt.vel == (0.0, 0.0, 0.0) and pt.acc == (0.0, 0.0, 0.0)
    assert pt.yaw == pytest.approx(0.0, abs=1e-12)  # facing north


def test_unwrapped_yaw_is_sent_wrapped():
    pt = position_target(_sample(psi=6 * math.pi + 0.1), feedforward=True)
    assert -math.pi < pt.yaw <= math.pi
    assert pt.yaw == pytest.approx(float(frames.wrap_pi(math.pi / 2 - 0.1)))


def test_a_circle_target_round_trips_through_the_frames_module():
    tr = make_scenario("circle-tangent")
    for t in np.linspace(0.0, tr.duration, 7):
        s = tr.flat(t)
        pt = position_target(s, feedforward=True)
        np.testing.assert_allclose(frames.ned_to_enu(pt.pos), s.p, atol=1e-12)
        np.testing.assert_allclose(frames.ned_to_enu(pt.vel), s.v, atol=1e-12)
        np.testing.assert_allclose(frames.ned_to_enu(pt.acc), s.a, atol=1e-12)
        _, _, psi = frames.model_euler_from_mavlink(0.0, 0.0, pt.yaw)
        assert float(frames.shortest_angle(psi, s.psi)) == pytest.approx(0.0, abs=1e-12)


def test_the_target_encodes_as_set_position_target_local_ned():
    mav = M.MAVLink(None, srcSystem=1, srcComponent=191)
    pt = position_target(_sample(), feedforward=True)
    msg = mav.set_position_target_local_ned_encode(1000, 1, 1, M.MAV_FRAME_LOCAL_NED, pt.type_mask,
                                                   *pt.pos, *pt.vel, *pt.acc, pt.yaw, pt.yaw_rate)
    back = M.MAVLink(None).decode(bytearray(msg.pack(mav)))
    assert back.coordinate_frame == M.MAV_FRAME_LOCAL_NED and back.type_mask == 0
    assert (back.x, back.y, back.z) == pytest.approx(pt.pos)
    assert back.yaw_rate == pytest.approx(-0.3)


def test_landing_modes_and_config_validation():
    assert land_mode("px4") == (px4_mode("AUTO", "LAND"), (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 6))
    assert land_mode("ardupilot") == (ARDUCOPTER["LAND"], (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9))
    with pytest.raises(ValueError, match="profile"):
        FlyConfig(profile="none")
    with pytest.raises(ValueError, match="rate_hz"):
        FlyConfig(rate_hz=0)
    with pytest.raises(ValueError, match="silence"):
        FlyConfig(silence=(1.0,))
    # the CSV shares its first columns with the bridge's, so one checker reads both
    from mavbridge.flightlog import COLUMNS

    assert CSV_COLUMNS[:13] == COLUMNS[:13]
