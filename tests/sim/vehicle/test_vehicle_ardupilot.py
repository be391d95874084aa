"""Integration: the ArduPilot personality behaves as ArduCopter does on the wire."""
from __future__ import annotations


import pytest
from pymavlink.dialects.v20 import common as M

pytestmark = pytest.mark.integration

GUIDED_NOGPS = 20


def test_ardupilot_personality(vehicle, quat):
    v = vehicle("--autopilot", "ardupilot")
    c = v.client(sysid=255, compid=190)
    hb = c.recv("HEARTBEAT", 3.0)
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.custom_mode == 0 and hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED  # STABILIZE
    # no telemetry streams until asked
    msgs = c.collect(1.2)
    assert {m.get_type() for m in msgs} <= {"HEARTBEAT", "STATUSTEXT"}
    for mid, us in ((M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000), (M.MAVLINK_MSG_ID_ATTITUDE, 20000)):
        assert c.set_interval(mid, us).result == M.MAV_RESULT_ACCEPTED
    assert c.recv("LOCAL_POSITION_NED", 1.0) is not None
    # parameters as ArduCopter names them (C-cast encoding)
    c.send(c.mav.param_request_read_encode(1, 1, b"MOT_THST_HOVER", -1))
    assert c.recv("PARAM_VALUE", 2.0).param_value == pytest.approx(0.39)
    # GUIDED_NOGPS by number, arm, thrust is a climb rate
    assert c.command(176, 1.0, GUIDED_NOGPS).result == M.MAV_RESULT_ACCEPTED
    assert c.recv("HEARTBEAT", 2.0, cond=lambda m: m.custom_mode == GUIDED_NOGPS) is not None
    assert c.arm().result == M.MAV_RESULT_ACCEPTED
    state = {"thrust": 0.7, "q": (1.0, 0.0, 0.0, 0.0), "mask": 7}

    def stream():
        c.setpoint(state["thrust"], state["q"], mask=state["mask"])

    c.collect(1.5, every=stream)                      # (0.7 - 0.5) * 2 * 2.5 m/s = 1 m/s up
    lpn = c.collect(0.5, "LOCAL_POSITION_NED", every=stream)
    assert all(abs(m.vz + 1.0) < 0.1 for m in lpn), [m.vz for m in lpn]
    state["thrust"] = 0.5                             # 0.5 holds altitude
    c.collect(1.0, every=stream)
    lpn = c.collect(0.5, "LOCAL_POSITION_NED", every=stream)
    assert all(abs(m.vz) < 0.1 for m in lpn)
    # non-unit quaternion and partial body rates are rejected (vehicle keeps holding)
    state["q"] = (0.9, 0.0, 0.0, 0.0)
    state["thrust"] = 1.0
    lpn = c.collect(0.5, "LOCAL_POSITION_NED", every=stream)
    state["q"] = quat(0.0, 0.0, 0.0)
    state["mask"] = 1                                 # roll rate ignored, pitch/yaw given
    lpn += c.collect(0.5, "LOCAL_POSITION_NED", every=stream)
    assert all(abs(m.vz) < 0.15 for m in lpn)
    # GUID_OPTIONS = 8: thrust is raw thrust, MOT_THST_HOVER hovers
    state["mask"] = 7
    state["thrust"] = 0.39
    c.send(c.mav.param_set_encode(1, 1, b"GUID_OPTIONS", 8.0, M.MAV_PARAM_TYPE_INT32))
    pv = c.recv("PARAM_VALUE", 2.0, cond=lambda m: m.param_id == "GUID_OPTIONS")
    assert pv.param_value == 8.0
    lpn = c.collect(1.0, "LOCAL_POSITION_NED", every=stream)
    assert all(abs(m.vz) < 0.15 for m in lpn[10:])
    state["thrust"] = 0.45                            # raw: above hover accelerates upwards
    lpn = c.collect(0.6, "LOCAL_POSITION_NED", every=stream)
    assert lpn[-1].vz < lpn[0].vz - 0.3
    # GUID_TIMEOUT (3 s): level and hold altitude, stay in GUIDED_NOGPS
    c.drain()
    st = c.recv("STATUSTEXT", 4.5, cond=lambda m: "timeout" in m.text.lower())
    assert st is not None
    lpn = c.collect(1.5, "LOCAL_POSITION_NED")
    assert abs(lpn[-1].vz) < 0.05
    hb = c.recv("HEARTBEAT", 2.0)
    assert hb.custom_mode == GUIDED_NOGPS and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    # LAND: descends and disarms
    assert c.command(176, 1.0, 9).result == M.MAV_RESULT_ACCEPTED
    assert v.stop() == 0
    out = v.stdout
    assert "non_unit_quaternion" in out and "partial_rates" in out


def test_ardupilot_setpoints_outside_guided_are_ignored(vehicle):
    v = vehicle("--autopilot", "ardupilot")
    c = v.client()
    c.recv("HEARTBEAT", 3.0)
    c.set_interval(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50000)
    assert c.arm().result == M.MAV_RESULT_ACCEPTED           # STABILIZE
    lpn = c.collect(1.0, "LOCAL_POSITION_NED", every=lambda: c.setpoint(0.9))
    assert all(m.z == 0.0 for m in lpn)                      # not in GUIDED: not flown
    assert c.command(176, 1.0, 9).result == M.MAV_RESULT_ACCEPTED   # LAND
    assert c.arm(False).result == M.MAV_RESULT_ACCEPTED
    assert c.command(176, 1.0, 9).result == M.MAV_RESULT_ACCEPTED
    assert c.arm().result == M.MAV_RESULT_FAILED             # not armable in LAND
    c.send(c.mav.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4))   # SET_MODE GUIDED
    assert c.recv("COMMAND_ACK", 2.0, cond=lambda m: m.command == 11).result == 0
    assert c.recv("HEARTBEAT", 2.0, cond=lambda m: m.custom_mode == 4) is not None
    v.stop()
    assert "setpoint_not_guided" in v.stdout


def test_the_landed_state_follows_the_disarm_in_lockstep(vehicle):
    """Lockstep: time stands still once the client stops ticking, so a 1 Hz EXTENDED_SYS_STATE
    stream left the last landed state from before the landing (gsq autopilot check then said
    "landed_state 2"). It now goes out with the HEARTBEAT of every arming or mode change: after
    LAND disarms on the ground, ON_GROUND arrives without another tick."""
    v = vehicle("--autopilot", "ardupilot", "--guid-options", "8", "--lockstep",
                "--inner-loop", "ardupilot")
    c = v.client(sysid=255, compid=190)
    for mid in (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                M.MAVLINK_MSG_ID_ATTITUDE):
        assert c.set_interval(mid, 1e6 if mid == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE else 20000
                              ).result == M.MAV_RESULT_ACCEPTED
    c.tick(0.0)
    assert c.command(176, 1.0, GUIDED_NOGPS).result == M.MAV_RESULT_ACCEPTED
    assert c.arm().result == M.MAV_RESULT_ACCEPTED
    for _ in range(150):                               # up about a metre, then back down
        c.tick(0.7)
    for _ in range(1500):
        msgs = c.tick(0.2)
        if any(m.get_type() == "LOCAL_POSITION_NED" and m.z > -0.001 for m in msgs):
            break
    assert c.arm(False).result == M.MAV_RESULT_FAILED  # ArduCopter: blind in GUIDED_NOGPS
    assert c.command(176, 1.0, 9.0).result == M.MAV_RESULT_ACCEPTED    # LAND
    disarmed = None
    for _ in range(300):
        msgs = c.tick(0.0)
        for k, m in enumerate(msgs):
            if m.get_type() == "HEARTBEAT" and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED:
                disarmed = msgs[k:]
                break
        if disarmed is not None:
            break
    assert disarmed is not None, "LAND did not disarm"
    after = disarmed + c.collect(0.5)                  # no tick: simulated time stands still
    ess = [m.landed_state for m in after if m.get_type() == "EXTENDED_SYS_STATE"]
    assert ess and ess[-1] == M.MAV_LANDED_STATE_ON_GROUND, ess
