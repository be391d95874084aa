"""Unit tests of the vehicle's logic without sockets: setpoint checks, commander, parameters,
streams, telemetry, config, statistics."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from mavwire import frames
from sim.vehicle.config import VehicleConfig, load_config
from sim.vehicle.core import Vehicle
from sim.vehicle.personality import ARDUPILOT, PX4, px4_custom_mode
from sim.vehicle.setpoints import decode_setpoint
from sim.vehicle.stats import Stats
from sim.vehicle.streams import ORDER, StreamScheduler

ENC = M.MAVLink(None, 255, 190)


def sat(q=(1.0, 0.0, 0.0, 0.0), thrust=0.5, rates=(0.0, 0.0, 0.0), mask=7):
    return ENC.set_attitude_target_encode(0, 1, 1, mask, list(q), *rates, thrust)


# -- identity -------------------------------------------------------------------
def test_px4_mode_encoding_matches_the_contract():
    assert PX4.mode("OFFBOARD").custom_mode == 6 << 16
    assert PX4.mode("POSCTL").custom_mode == 3 << 16
    assert PX4.mode("AUTO.LOITER").custom_mode == 0x03040000
    assert PX4.mode("AUTO.LAND").custom_mode == (4 << 16) | (6 << 24)
    assert PX4.mode_from_do_set_mode(1, 6, 0).name == "OFFBOARD"
    assert PX4.mode_from_do_set_mode(1 | 128, 6, float("nan")).name == "OFFBOARD"  # MAVSDK
    assert PX4.mode_from_do_set_mode(1, 4, 3).name == "AUTO.LOITER"
    assert PX4.mode_from_do_set_mode(0, 6, 0) is None  # custom flag missing
    assert PX4.mode_from_do_set_mode(1, 9, 9) is None
    b = PX4.base_mode(PX4.mode("OFFBOARD"), True)
    assert b & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and b & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert not PX4.base_mode(PX4.mode("OFFBOARD"), False) & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert px4_custom_mode(4, 6) == 0x06040000


def test_ardupilot_mode_numbers():
    assert ARDUPILOT.mode("GUIDED").custom_mode == 4
    assert ARDUPILOT.mode("GUIDED_NOGPS").custom_mode == 20
    assert ARDUPILOT.mode("LAND").custom_mode == 9
    assert ARDUPILOT.mode_from_do_set_mode(1, 20, 0).name == "GUIDED_NOGPS"
    assert {m.name for m in ARDUPILOT.modes if m.behaviour == "setpoint"} == {"GUIDED", "GUIDED_NOGPS"}
    assert ARDUPILOT.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert ARDUPILOT.default_rates == {"HEARTBEAT": 1.0}


# -- setpoints ------------------------------------------------------------------
def test_setpoint_conversion_uses_frames():
    q = frames.quat_ned_frd_from_model(0.1, -0.2, 0.3)
    t, why = decode_setpoint(sat(q, 0.7, (0.1, 0.2, 0.3), mask=0), PX4, max_body_rate=20)
    assert why is None
    assert t.angles == pytest.approx((0.1, -0.2, 0.3), abs=1e-6)
    er = frames.model_euler_rates_from_body_rates_frd(*t.angles, 0.1, 0.2, 0.3)
    assert t.euler_rates == pytest.approx(tuple(float(v) for v in er))
    assert t.thrust == pytest.approx(0.7)


@pytest.mark.parametrize("msg,reason", [
    (sat((math.nan, 0, 0, 0)), "nan"),
    (sat(thrust=math.nan), "nan"),
    (sat(rates=(math.inf, 0, 0), mask=0), "nan"),
    (sat(thrust=1.5), "out_of_range"),
    (sat(thrust=-0.1), "out_of_range"),
    (sat(rates=(50.0, 0, 0), mask=0), "out_of_range"),
    (sat((0.0, 0.0, 0.0, 0.0)), "non_unit_quaternion"),
    (sat((2.0, 0.0, 0.0, 0.0)), "non_unit_quaternion"),
])
def test_bad_setpoints_are_rejected(msg, reason):
    for p in (PX4, ARDUPILOT):
        t, why = decode_setpoint(msg, p, max_body_rate=20)
        assert t is None and why == reason


def test_masked_fields_may_be_nan():
    t, why = decode_setpoint(sat(rates=(math.nan,) * 3, mask=7), PX4, max_body_rate=20)
    assert why is None and t.euler_rates == (0.0, 0.0, 0.0)
    t, why = decode_setpoint(sat(q=(math.nan,) * 4, mask=128 | 7), PX4, max_body_rate=20)
    assert why is None and t.angles is None


def test_quaternion_tolerance_differs_by_personality():
    q = (1.01, 0.0, 0.0, 0.0)
    t, why = decode_setpoint(sat(q), PX4, max_body_rate=20)
    assert why is None and t.q == pytest.approx((1.0, 0.0, 0.0, 0.0))
    assert decode_setpoint(sat(q), ARDUPILOT, max_body_rate=20) == (None, "non_unit_quaternion")
    assert decode_setpoint(sat((1.0005, 0, 0, 0)), ARDUPILOT, max_body_rate=20)[1] is None


def test_ardupilot_rejects_partial_rates_and_ignored_thrust():
    assert decode_setpoint(sat(mask=1), ARDUPILOT, max_body_rate=20)[1] == "partial_rates"
    assert decode_setpoint(sat(mask=6), ARDUPILOT, max_body_rate=20)[1] == "partial_rates"
    assert decode_setpoint(sat(mask=7 | 64), ARDUPILOT, max_body_rate=20)[1] == "thrust_ignored"
    assert decode_setpoint(sat(mask=1), PX4, max_body_rate=20)[1] is None
    assert decode_setpoint(sat(mask=7 | 64), PX4, max_body_rate=20)[1] is None


# -- commander (through the pure Vehicle) ---------------------------------------
def vehicle(**kw):
    """The commander's logic is independent of the inner loop: these run on the ideal one (its
    timings are the ones written below; the realistic loops have their own tests)."""
    kw.setdefault("inner_loop", "ideal")
    return Vehicle(VehicleConfig(**kw))


def offboard_sp(v, thrust):
    t, _ = decode_setpoint(sat(thrust=thrust, q=frames.quat_ned_frd_from_model(0, 0, 0)), v.personality,
                           max_body_rate=20)
    v.commander.on_setpoint(t, v.t, v.t)
    v.refresh()


def test_px4_offboard_needs_a_stream_and_failsafe_lands_and_disarms():
    v = vehicle()
    c, af = v.commander, v.airframe
    off = PX4.mode("OFFBOARD")
    assert c.mode.name == "AUTO.LOITER"
    assert c.set_mode(off, af.x, v.t, v.t) == M.MAV_RESULT_TEMPORARILY_REJECTED
    offboard_sp(v, 0.5)
    assert c.set_mode(off, af.x, v.t, v.t) == M.MAV_RESULT_ACCEPTED
    assert c.arm(af.x, af.on_ground, v.t, v.t) == M.MAV_RESULT_ACCEPTED
    for _ in range(150):  # climb for 1.5 s at thrust 0.6
        offboard_sp(v, 0.6)
        v.advance(10)
    assert af.x[2] > 0.5
    # setpoints stop: 1 s later the failsafe holds level, then lands, then disarms
    t_stop = v.t
    modes = []
    for _ in range(4000):
        v.advance(10)
        modes.append((round(v.t - t_stop, 2), c.mode.name, c.armed, c.failsafe))
        if not c.armed:
            break
    names = [m[1] for m in modes]
    assert names[0] == "OFFBOARD"
    first_hold = next(m for m in modes if m[1] == "AUTO.LOITER")
    first_land = next(m for m in modes if m[1] == "AUTO.LAND")
    assert 1.0 <= first_hold[0] <= 1.05 and first_hold[3] == "hold"
    assert first_land[0] == pytest.approx(first_hold[0] + 1.0, abs=0.02)
    assert not c.armed and af.on_ground and af.x[2] == 0.0
    texts = [t for _, t in c.pop_events()]
    assert any("offboard signal lost" in t for t in texts)
    assert any("landing" in t.lower() for t in texts)
    assert c.system_status == M.MAV_STATE_STANDBY


def test_px4_disarm_in_air_needs_force():
    v = vehicle()
    c, af = v.commander, v.airframe
    offboard_sp(v, 0.7)
    c.set_mode(PX4.mode("OFFBOARD"), af.x, v.t, v.t)
    c.arm(af.x, True, v.t, v.t)
    for _ in range(50):
        offboard_sp(v, 0.7)
        v.advance(10)
    assert not af.on_ground
    assert c.disarm(af.on_ground, force=False) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert c.armed
    assert c.disarm(af.on_ground, force=True) == M.MAV_RESULT_ACCEPTED


def test_px4_preflight_auto_disarm():
    v = vehicle(preflight_disarm=0.5)
    c = v.commander
    assert c.arm(v.airframe.x, True, v.t, v.t) == M.MAV_RESULT_ACCEPTED
    v.advance(600)
    assert not c.armed


def test_ardupilot_thrust_is_climb_rate_unless_guid_options_8():
    for options, expect_climb in ((0, 1.0), (8, None)):
        v = vehicle(autopilot="ardupilot", guid_options=options)
        c, af = v.commander, v.airframe
        assert c.set_mode(ARDUPILOT.mode("GUIDED_NOGPS"), af.x, v.t, v.t) == M.MAV_RESULT_ACCEPTED
        assert c.arm(af.x, True, v.t, v.t) == M.MAV_RESULT_ACCEPTED
        thrust = 0.7  # climb at 0.4 * 2.5 = 1.0 m/s, or raw thrust 0.7 / 0.39 g
        for _ in range(300):
            offboard_sp(v, thrust)
            v.advance(10)
        if expect_climb is not None:
            assert af.x[8] == pytest.approx(expect_climb, abs=0.02)
        else:
            assert af.x[8] > 10.0  # accelerating at (0.7 / 0.39 - 1) g


def test_ardupilot_guid_timeout_levels_and_holds_altitude():
    v = vehicle(autopilot="ardupilot")
    c, af = v.commander, v.airframe
    c.set_mode(ARDUPILOT.mode("GUIDED"), af.x, v.t, v.t)
    c.arm(af.x, True, v.t, v.t)
    for _ in range(200):
        offboard_sp(v, 0.8)
        v.advance(10)
    assert af.x[2] > 1.0 and not c.guided_timeout
    v.advance(2900)  # climbing on for GUID_TIMEOUT (3 s) without setpoints
    assert not c.guided_timeout and af.x[8] > 1.0
    v.advance(2000)
    assert c.guided_timeout and c.mode.name == "GUIDED" and c.armed
    z = af.x[2]
    v.advance(5000)
    assert abs(af.x[8]) < 0.01 and abs(af.x[2] - z) < 0.05
    assert abs(af.x[3]) < 1e-3 and abs(af.x[4]) < 1e-3
    assert any("timeout" in t for _, t in c.pop_events())


def test_ardupilot_arming_refused_in_land():
    v = vehicle(autopilot="ardupilot")
    c = v.commander
    c.set_mode(ARDUPILOT.mode("LAND"), v.airframe.x, 0, 0)
    assert c.arm(v.airframe.x, True, 0, 0) == M.MAV_RESULT_FAILED


# -- parameters -----------------------------------------------------------------
def test_param_store_px4_bytewise_and_ranges():
    v = vehicle()
    st = v.param_store
    val, ptype = st.encode("MPC_THR_HOVER")
    assert ptype == M.MAV_PARAM_TYPE_REAL32 and val == pytest.approx(0.5)
    raw, ptype = st.encode("MAV_SYS_ID")
    assert ptype == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", raw))[0] == 1
    assert st.set("MPC_THR_HOVER", 0.4) is None and v.tunables.hover == pytest.approx(0.4)
    assert st.set("MPC_THR_HOVER", 1.5) == "out of range"
    assert st.set("MPC_THR_HOVER", math.nan) == "not finite"
    assert st.set("MAV_SYS_ID", 3.0) == "read-only"
    assert st.set("NOPE", 1.0) == "unknown"
    assert st.set("SIM_ATT_WN", 30.0) is None and v.airframe.loop.kp == pytest.approx(900.0)


def test_param_store_ardupilot_c_cast():
    v = vehicle(autopilot="ardupilot")
    st = v.param_store
    assert st.encode("GUID_OPTIONS") == (0.0, M.MAV_PARAM_TYPE_INT32)
    assert st.set("GUID_OPTIONS", 8.0) is None and v.tunables.guid_options == 8
    assert st.encode("MOT_THST_HOVER")[0] == pytest.approx(0.39)
    assert st.encode("WPNAV_SPEED_UP")[0] == pytest.approx(250.0)
    assert st.set("WPNAV_SPEED_UP", 300.0) is None and v.tunables.speed_up == pytest.approx(3.0)


# -- streams --------------------------------------------------------------------
def test_stream_scheduler_intervals():
    s = StreamScheduler(PX4.default_rates, 1000.0)
    assert s.interval_us("ATTITUDE") == 20000
    assert s.interval_us("ODOMETRY") == 33000
    assert s.set_interval_us("ATTITUDE", 5000, 0) and s.interval_us("ATTITUDE") == 5000
    assert s.set_interval_us("ATTITUDE", -1, 0) and s.interval_us("ATTITUDE") == -1
    assert s.set_interval_us("ATTITUDE", 0, 0) and s.interval_us("ATTITUDE") == 20000
    assert not s.set_interval_us("ATTITUDE", -5, 0)
    due = s.due(0)
    assert due == [n for n in ORDER if s.enabled(n)] and due[-1] == "ATTITUDE"
    assert due.index("LOCAL_POSITION_NED") < due.index("ATTITUDE")
    counts = {n: 0 for n in ORDER}
    for step in range(1, 10001):
        for n in s.due(step):
            counts[n] += 1
    assert counts["ATTITUDE"] == 500 and counts["GLOBAL_POSITION_INT"] == 100
    a = StreamScheduler(ARDUPILOT.default_rates, 1000.0)
    assert a.due(0) == [] and a.enabled("HEARTBEAT")


def test_stream_scheduler_clamps_intervals_like_the_autopilots():
    from sim.vehicle.streams import MAX_INTERVAL_US, MIN_INTERVAL_US

    s = StreamScheduler(PX4.default_rates, 1000.0, min_interval_us=MIN_INTERVAL_US["px4"])
    assert s.applied_us(1) == 1500 and s.applied_us(1e30) == MAX_INTERVAL_US == 60e6
    assert s.applied_us(20000) == 20000 and s.applied_us(-1) == -1 and s.applied_us(0) == 0
    for bad in (math.nan, math.inf, -math.inf, -2, -0.5):
        assert s.applied_us(bad) is None and not s.set_interval_us("ATTITUDE", bad, 0)
    assert s.set_interval_us("ATTITUDE", 1, 0) and s.interval_us("ATTITUDE") == 2000  # 2 steps
    assert s.set_interval_us("ATTITUDE", 1e30, 0) and s.interval_us("ATTITUDE") == 60_000_000
    counts = 0
    s.set_interval_us("ATTITUDE", 1, 0)
    for step in range(1000):
        counts += "ATTITUDE" in s.due(step)
    assert counts == 500  # at most 1 / 1500 us, in whole plant steps: 500 Hz, never 1 kHz


# -- telemetry ------------------------------------------------------------------
def test_telemetry_messages_are_consistent():
    v = vehicle(noise=(0.0, 0.0))
    x = np.zeros(12)
    x[:3] = (1.0, 2.0, 3.0)          # ENU
    x[3:6] = (0.1, -0.2, 0.3)
    x[6:9] = (0.5, -0.5, 1.0)
    v.airframe.reset(x)
    s = v.snapshot()
    t = v.telemetry
    att = t.build("ATTITUDE", s)
    aq = t.build("ATTITUDE_QUATERNION", s)
    lpn = t.build("LOCAL_POSITION_NED", s)
    odo = t.build("ODOMETRY", s)
    gpi = t.build("GLOBAL_POSITION_INT", s)
    r, p, y = frames.mavlink_euler_from_model(0.1, -0.2, 0.3)
    assert (att.roll, att.pitch, att.yaw) == pytest.approx((r, p, y))
    th, ph, ps = frames.model_euler_from_quat_ned_frd([aq.q1, aq.q2, aq.q3, aq.q4])
    assert (th, ph, ps) == pytest.approx((0.1, -0.2, 0.3))
    assert (lpn.x, lpn.y, lpn.z, lpn.vx, lpn.vy, lpn.vz) == pytest.approx((2, 1, -3, -0.5, 0.5, -1))
    assert odo.frame_id == M.MAV_FRAME_LOCAL_NED and odo.child_frame_id == M.MAV_FRAME_BODY_FRD
    R = frames.R_ned_frd_from_quat(np.array(odo.q))
    assert R @ np.array([odo.vx, odo.vy, odo.vz]) == pytest.approx([-0.5, 0.5, -1.0], abs=1e-6)
    assert gpi.relative_alt == 3000 and gpi.alt == 491000
    assert gpi.lat > 473977420 and gpi.lon > 85455940   # 2 m north, 1 m east of home


# -- config and stats -----------------------------------------------------------
def test_config_toml(tmp_path):
    p = tmp_path / "v.toml"
    p.write_text('[params]\nm = 3.0\n[vehicle]\nautopilot = "ardupilot"\nnoise = [0.1, 0.01]\n'
                 '[vehicle.rates]\nATTITUDE = 20.0\n[vehicle.limits]\nu1_max = 25.0\n'
                 '[design]\ndt = 0.02\n')
    cfg = load_config(p)
    assert cfg.autopilot == "ardupilot" and cfg.hover == 0.39 and cfg.descent_speed == 0.5
    assert cfg.params.m == 3.0 and cfg.limits.u1_max == 25.0 and cfg.limits.u_ang_max == (60, 60, 30)
    assert cfg.rates == {"ATTITUDE": 20.0} and cfg.noise == (0.1, 0.01)
    p.write_text("[vehicle]\nbogus = 1\n")
    with pytest.raises(ValueError, match="bogus"):
        load_config(p)
    # the file, the table and the key are named (gs_core.config's one table check)
    p.write_text("[vehicle.limits]\nu1_maxx = 1\n")
    with pytest.raises(ValueError, match=rf"{p.name}: unknown key\(s\) \['u1_maxx'\] in \[vehicle.limits\]"):
        load_config(p)
    p.write_text("[vehicle]\nsysid = 1.5\n")
    with pytest.raises(ValueError, match=f"{p.name}: vehicle.sysid must be an integer"):
        load_config(p)
    with pytest.raises(ValueError, match="lockstep_period"):
        VehicleConfig(lockstep_period=0.0105)
    with pytest.raises(ValueError):
        VehicleConfig(autopilot="inav")
    with pytest.raises(ValueError, match="not found"):
        load_config(tmp_path / "missing.toml")


def test_stats_short_fits_statustext():
    s = Stats()
    for r in ("bad_crc", "garbage", "nan", "wrong_target", "non_unit_quaternion", "partial_rates",
              "bad_signature", "unsigned", "out_of_range", "truncated"):
        s.reject(r, 12345)
    assert len(s.short()) <= 50 and s.short().startswith("rej 123450:")
    assert "rejected 123450" in s.line()
