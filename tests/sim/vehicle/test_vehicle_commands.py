"""Integration: every COMMAND_LONG / COMMAND_INT the vehicle handles, fuzzed over real UDP."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

pytestmark = pytest.mark.integration

#: the commands the vehicle handles (sim/vehicle/server.py) and one it does not
COMMANDS = (M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_NAV_LAND,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_SET_MESSAGE_INTERVAL,
            M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_GET_HOME_POSITION,
            M.MAV_CMD_DO_REPOSITION)
BAD = (math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e30, -1.0, 2.0 ** 31, 65536.0, 0.5)
RESULTS = {M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED,
           M.MAV_RESULT_FAILED, M.MAV_RESULT_TEMPORARILY_REJECTED}


def _base(cmd: int) -> list[float]:
    """Valid-looking params, so that each fuzzed value reaches the code behind the first one."""
    if cmd in (M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_GET_MESSAGE_INTERVAL,
               M.MAV_CMD_REQUEST_MESSAGE):
        return [float(M.MAVLINK_MSG_ID_ATTITUDE), 20000.0, 0, 0, 0, 0, 0]
    if cmd == M.MAV_CMD_DO_SET_MODE:
        return [float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), 4.0, 3.0, 0, 0, 0, 0]
    return [0.0] * 7


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
@pytest.mark.parametrize("kind", ["COMMAND_LONG", "COMMAND_INT"])
def test_fuzzed_command_params_always_get_a_proper_ack(vehicle, kind, autopilot):
    veh = vehicle("--autopilot", autopilot)
    c = veh.client()
    missing, bad_result = [], []
    for cmd in COMMANDS:
        for i in range(7):
            for value in BAD:
                p = _base(cmd)
                p[i] = value
                c.drain()
                if kind == "COMMAND_LONG":
                    c.send(c.mav.command_long_encode(1, 1, cmd, 0, *p))
                else:
                    if i in (4, 5):  # x, y are int32 on the wire: fuzz them with the extremes
                        p[i] = 0.0
                        xy = [0, 0]
                        xy[i - 4] = -2 ** 31 if value < 0 else 2 ** 31 - 1
                    else:
                        xy = [0, 0]
                    c.send(c.mav.command_int_encode(1, 1, M.MAV_FRAME_GLOBAL, cmd, 0, 0,
                                                    p[0], p[1], p[2], p[3], xy[0], xy[1], p[6]))
                ack = c.recv("COMMAND_ACK", 2.0, cond=lambda m: m.command == cmd)
                if ack is None:
                    missing.append((cmd, i, value))
                elif ack.result not in RESULTS:
                    bad_result.append((cmd, i, value, ack.result))
    c.arm(False, force=True)
    assert c.recv("HEARTBEAT", 3.0) is not None  # still alive
    assert veh.stop() == 0
    assert not missing, missing[:10]
    assert not bad_result, bad_result[:10]
    assert "internal error" not in veh.stderr, veh.stderr[-2000:]


@pytest.mark.parametrize("autopilot, min_us, quantised_us", [("px4", 1500, 2000),
                                                             ("ardupilot", 3125, 3000)])
def test_message_interval_below_the_minimum_is_clamped_and_the_ack_says_so(
        vehicle, autopilot, min_us, quantised_us):
    veh = vehicle("--autopilot", autopilot)
    c = veh.client()
    att = M.MAVLINK_MSG_ID_ATTITUDE
    c.drain()
    ack = c.set_interval(att, 1.0)  # 1 us: a 1 MHz request
    assert ack.result == M.MAV_RESULT_ACCEPTED and ack.result_param2 == min_us
    text = c.recv("STATUSTEXT", 2.0, cond=lambda m: "clamped" in m.text)
    assert text is not None and f"clamped to {min_us} us" in text.text
    c.send(c.mav.command_long_encode(1, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, att, 0, 0, 0, 0, 0, 0))
    iv = c.recv("MESSAGE_INTERVAL", 2.0, cond=lambda m: m.message_id == att)
    assert iv.interval_us == quantised_us  # the applied interval in whole plant steps (1 kHz)
    ack = c.set_interval(att, 1e30)  # clamped to 60 s, not an int32 overflow later
    assert ack.result == M.MAV_RESULT_ACCEPTED and ack.result_param2 == 60_000_000
    ack = c.set_interval(att, 20000.0)  # in range: no clamp, nothing to say
    assert ack.result == M.MAV_RESULT_ACCEPTED and ack.result_param2 == 0
    for bad in (math.nan, math.inf, -2.0):
        assert c.set_interval(att, bad).result == M.MAV_RESULT_DENIED
    assert veh.stop() == 0


@pytest.mark.parametrize("tau", [0.0, 1e-30])
def test_motor_tau_zero_means_no_lag_and_flies_finite(vehicle, tau):
    """SIM_MOT_TAU = 0 is accepted on purpose: 0 = no motor lag (the exact ZOH factor is 1),
    and tiny values give the same without dividing by zero."""
    veh = vehicle("--lockstep")
    c = veh.client()
    c.tick(0.5)
    c.send(c.mav.param_set_encode(1, 1, b"SIM_MOT_TAU", tau, M.MAV_PARAM_TYPE_REAL32))
    pv = c.recv("PARAM_VALUE", 2.0, cond=lambda m: m.param_id == "SIM_MOT_TAU")
    assert pv is not None and pv.param_value == pytest.approx(tau, rel=1e-6, abs=0.0)
    c.send(c.mav.param_set_encode(1, 1, b"SIM_MOT_TAU", -0.01, M.MAV_PARAM_TYPE_REAL32))
    pv = c.recv("PARAM_VALUE", 2.0, cond=lambda m: m.param_id == "SIM_MOT_TAU")
    assert pv.param_value == pytest.approx(tau, rel=1e-6, abs=0.0)  # refused: the old value is shown
    assert c.arm().result == M.MAV_RESULT_ACCEPTED
    assert c.set_px4_mode(6).result == M.MAV_RESULT_ACCEPTED
    z, vals = [], []
    for _ in range(200):
        for m in c.tick(0.65):
            if m.get_type() == "LOCAL_POSITION_NED":
                z.append(-m.z)
                vals += [m.x, m.y, m.z, m.vx, m.vy, m.vz]
            elif m.get_type() == "ATTITUDE":
                vals += [m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed]
    assert vals and all(math.isfinite(v) for v in vals)
    assert z[-1] > 0.5  # climbed on 0.65 thrust
    assert veh.stop() == 0
