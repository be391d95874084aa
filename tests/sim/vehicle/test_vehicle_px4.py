"""Integration: ``gsq vehicle`` (PX4 personality) over real UDP with pymavlink."""
from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import common as M

pytestmark = pytest.mark.integration

HOLD = 0x03040000
OFFBOARD = 6 << 16
LAND = (4 << 16) | (6 << 24)


def rate_of(msgs, duration):
    return len(msgs) / duration


def test_identity_heartbeat_and_second_endpoint(vehicle):
    v = vehicle("--gcs", "udpin:127.0.0.1:0")
    c = v.client()
    hb = c.recv("HEARTBEAT", 3.0)
    assert hb is not None
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == HOLD and hb.system_status == M.MAV_STATE_STANDBY
    assert hb.get_msgbuf()[0] == M.PROTOCOL_MARKER_V2   # MAVLink 2 on the wire
    from pymavlink import mavutil  # a second, independent peer on the GCS endpoint
    g = mavutil.mavlink_connection(f"udpout:127.0.0.1:{v.info['gcs_port']}", source_system=254,
                                   source_component=190, dialect="common")
    try:
        g.mav.heartbeat_send(6, 8, 0, 0, 0)
        assert g.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0) is not None
        assert g.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=2.0) is not None
    finally:
        g.close()
    home = c.recv("HOME_POSITION", 3.0)
    assert home.latitude == 473977420 and home.longitude == 85455940 and home.altitude == 488000
    gpi = c.recv("GLOBAL_POSITION_INT", 2.0)
    assert abs(gpi.lat - 473977420) < 2 and gpi.relative_alt == 0


def test_message_intervals_and_requests(vehicle):
    v = vehicle()
    c = v.client()
    c.recv("HEARTBEAT", 3.0)
    att = c.collect(1.0, "ATTITUDE")
    assert 40 <= rate_of(att, 1.0) <= 60
    ack = c.set_interval(M.MAVLINK_MSG_ID_ATTITUDE, 100000)   # 10 Hz
    assert ack.result == M.MAV_RESULT_ACCEPTED
    c.drain()
    att = c.collect(2.0, "ATTITUDE")
    assert 8 <= rate_of(att, 2.0) <= 12
    ack = c.command(510, float(M.MAVLINK_MSG_ID_ATTITUDE))
    assert ack.result == M.MAV_RESULT_ACCEPTED
    mi = c.recv("MESSAGE_INTERVAL", 2.0)
    assert mi.message_id == M.MAVLINK_MSG_ID_ATTITUDE and mi.interval_us == 100000
    assert c.set_interval(M.MAVLINK_MSG_ID_ATTITUDE, -1).result == M.MAV_RESULT_ACCEPTED
    c.drain()
    assert c.collect(0.5, "ATTITUDE") == []
    assert c.set_interval(M.MAVLINK_MSG_ID_ATTITUDE, 0).result == M.MAV_RESULT_ACCEPTED
    c.drain()
    assert 40 <= rate_of(c.collect(1.0, "ATTITUDE"), 1.0) <= 60
    assert c.set_interval(M.MAVLINK_MSG_ID_VFR_HUD, 1e5).result == M.MAV_RESULT_DENIED
    # REQUEST_MESSAGE(AUTOPILOT_VERSION), as MAVSDK and QGC send on connect
    ack = c.command(512, float(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
    assert ack.result == M.MAV_RESULT_ACCEPTED
    av = c.recv("AUTOPILOT_VERSION", 2.0)
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    assert c.command(512, float(M.MAVLINK_MSG_ID_HOME_POSITION)).result == M.MAV_RESULT_ACCEPTED
    assert c.recv("HOME_POSITION", 2.0) is not None
    # every command is acknowledged; unsupported ones say so
    assert c.command(M.MAV_CMD_DO_FLIGHTTERMINATION, 1.0).result == M.MAV_RESULT_UNSUPPORTED
    assert c.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0).result == M.MAV_RESULT_UNSUPPORTED
    # commands to another system are not ours: no ACK
    assert c.command(400, 1.0, target=(7, 1), timeout=0.5) is None


def test_parameters(vehicle):
    v = vehicle()
    c = v.client()
    c.recv("HEARTBEAT", 3.0)
    c.send(c.mav.param_request_list_encode(1, 1))
    got = {}
    end = time.monotonic() + 3.0
    while time.monotonic() < end:
        m = c.recv("PARAM_VALUE", 0.5)
        if m is None:
            break
        got[m.param_id] = m
        if len(got) == m.param_count:
            break
    assert {"MPC_THR_HOVER", "COM_OF_LOSS_T", "COM_DISARM_LAND", "MAV_SYS_ID"} <= set(got)
    assert len(got) == next(iter(got.values())).param_count
    assert got["MPC_THR_HOVER"].param_value == pytest.approx(0.5)
    assert sorted(m.param_index for m in got.values()) == list(range(len(got)))
    c.send(c.mav.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1))
    m = c.recv("PARAM_VALUE", 2.0, cond=lambda m: m.param_id == "COM_OF_LOSS_T")
    assert m.param_value == pytest.approx(1.0) and m.param_type == M.MAV_PARAM_TYPE_REAL32
    c.send(c.mav.param_set_encode(1, 1, b"MPC_THR_HOVER", 0.45, M.MAV_PARAM_TYPE_REAL32))
    m = c.recv("PARAM_VALUE", 2.0, cond=lambda m: m.param_id == "MPC_THR_HOVER")
    assert m.param_value == pytest.approx(0.45)
    c.send(c.mav.param_request_read_encode(1, 1, b"", got["MPC_THR_HOVER"].param_index))
    m = c.recv("PARAM_VALUE", 2.0, cond=lambda m: m.param_id == "MPC_THR_HOVER")
    assert m.param_value == pytest.approx(0.45)
    c.send(c.mav.param_set_encode(1, 1, b"MPC_THR_HOVER", 7.0, M.MAV_PARAM_TYPE_REAL32))
    m = c.recv("PARAM_VALUE", 2.0, cond=lambda m: m.param_id == "MPC_THR_HOVER")
    assert m.param_value == pytest.approx(0.45)   # refused, value unchanged


def test_offboard_flight_failsafe_land_disarm(vehicle, quat):
    v = vehicle()
    c = v.client()
    assert c.recv("HEARTBEAT", 3.0) is not None
    # OFFBOARD without a setpoint stream is refused, as on PX4
    ack = c.set_px4_mode(6)
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    state = {"thrust": 0.5, "q": (1.0, 0.0, 0.0, 0.0)}

    def stream():
        c.setpoint(state["thrust"], state["q"])

    c.collect(0.3, every=stream)
    assert c.arm().result == M.MAV_RESULT_ACCEPTED
    assert c.set_px4_mode(6).result == M.MAV_RESULT_ACCEPTED
    hb = c.recv("HEARTBEAT", 2.0, cond=lambda m: m.custom_mode == OFFBOARD)
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == M.MAV_STATE_ACTIVE
    # climb: 1 s at thrust 0.6 (+0.2 g), 1 s at 0.4 (-0.2 g), then hold at hover thrust
    state["thrust"] = 0.6
    c.collect(1.0, every=stream)
    state["thrust"] = 0.4
    c.collect(1.0, every=stream)
    state["thrust"] = 0.5
    state["q"] = quat(math.radians(5.0), 0.0, 0.0)   # roll 5 deg right
    c.drain()
    msgs = c.collect(1.5, ("LOCAL_POSITION_NED", "ATTITUDE"), every=stream)
    lpn = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    att = [m for m in msgs if m.get_type() == "ATTITUDE"]
    alt = [-m.z for m in lpn]
    assert min(alt) > 0.7, alt[:3]
    assert max(alt) - min(alt) < 0.4           # holding with hover thrust
    assert all(abs(m.vz) < 0.4 for m in lpn[10:])
    late = att[len(att) // 2:]
    assert all(abs(math.degrees(m.roll) - 5.0) < 1.0 for m in late)  # follows the command
    assert all(abs(m.yaw) < math.radians(2.0) for m in late)          # yaw north as commanded
    assert c.recv("ATTITUDE_TARGET", 1.0) is not None
    # the stream stops: failsafe within COM_OF_LOSS_T, then land, then disarm
    t_stop = time.monotonic()
    hb = c.recv("HEARTBEAT", 3.0, cond=lambda m: m.system_status == M.MAV_STATE_CRITICAL)
    assert hb is not None and hb.custom_mode == HOLD
    assert 0.8 < time.monotonic() - t_stop < 2.2
    st = c.recv("STATUSTEXT", 1.0, cond=lambda m: "offboard" in m.text.lower())
    assert st is not None and st.severity <= M.MAV_SEVERITY_CRITICAL
    assert c.recv("HEARTBEAT", 3.0, cond=lambda m: m.custom_mode == LAND) is not None
    hb = c.recv("HEARTBEAT", 12.0,
                cond=lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb is not None, "did not land and disarm"
    lpn = c.recv("LOCAL_POSITION_NED", 1.0)
    assert lpn.z == 0.0
    es = c.recv("EXTENDED_SYS_STATE", 2.0)
    assert es.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    assert v.stop() == 0
    assert "gsq vehicle: stats: rx" in v.stdout


def test_sigterm_exits_cleanly_and_writes_a_tlog(vehicle, tmp_path):
    log = tmp_path / "flight.tlog"
    v = vehicle("--log", log)
    c = v.client()
    assert c.recv("HEARTBEAT", 3.0) is not None
    c.collect(0.5)
    assert v.stop() == 0
    assert "stats:" in v.stdout
    from pymavlink import mavutil
    m = mavutil.mavlink_connection(str(log), dialect="common")
    types = set()
    while True:
        msg = m.recv_match()
        if msg is None:
            break
        types.add(msg.get_type())
    assert {"HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED"} <= types


def test_sysid_command_int_and_set_mode(vehicle):
    v = vehicle("--sysid", "7")
    c = v.client()
    hb = c.recv("HEARTBEAT", 3.0)
    assert hb.get_srcSystem() == 7 and hb.get_srcComponent() == 1
    assert c.command(400, 1.0, target=(1, 1), timeout=0.5) is None     # not us
    ack = c.command(512, float(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION), target=(7, 1))
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert ack.target_system == 255 and ack.target_component == 190
    assert c.command(512, float(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION), target=(0, 0)).result == 0
    # COMMAND_INT works like COMMAND_LONG: DO_SET_MODE POSCTL
    c.send(c.mav.command_int_encode(7, 1, 0, 176, 0, 0, 1.0, 3.0, 0.0, 0.0, 0, 0, 0.0))
    ack = c.recv("COMMAND_ACK", 2.0, cond=lambda m: m.command == 176)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert c.recv("HEARTBEAT", 2.0, cond=lambda m: m.custom_mode == 3 << 16) is not None
    # SET_MODE (legacy message): AUTO.LOITER
    c.send(c.mav.set_mode_encode(7, 1, HOLD))
    assert c.recv("COMMAND_ACK", 2.0, cond=lambda m: m.command == 176).result == 0
    assert c.recv("HEARTBEAT", 2.0, cond=lambda m: m.custom_mode == HOLD) is not None
    # an unknown mode is denied, the mode stays
    ack = c.command(176, 1.0, 9.0, 9.0, target=(7, 1))
    assert ack.result == M.MAV_RESULT_DENIED
