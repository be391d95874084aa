"""Telemetry -> measurement with real MAVLink bytes (encoded and parsed by pymavlink)."""
import math

import numpy as np
import pytest

import mavwire  # noqa: F401  (MAVLink 2)
from mavbridge.link import Received, mavlink
from mavbridge.telemetry import Telemetry

_TX = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
_RX = mavlink.MAVLink(None)


def _wire(msg):
    """Encode to bytes and parse back, as they would arrive."""
    buf = msg.pack(_TX)
    return _RX.parse_buffer(buf)[0]


def _feed(t: Telemetry, msg, t_mono: float = 0.0):
    return t.update(Received(_wire(msg), t_mono))


def _pos(ms, n=0.0, e=0.0, d=-1.0, vn=0.0, ve=0.0, vd=0.0):
    return _TX.local_position_ned_encode(ms, n, e, d, vn, ve, vd)


def _att(ms, yaw=0.0):
    return _TX.attitude_encode(ms, 0.0, 0.0, yaw, 0, 0, 0)


def _armed():
    return _TX.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0, mavlink.MAV_STATE_ACTIVE)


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


def test_one_position_source_odometry_only_without_local_position():
    """While LOCAL_POSITION_NED streams, ODOMETRY (PX4 streams both) is ignored, counted; a
    second without LOCAL_POSITION_NED and ODOMETRY is the position again."""
    q = [1.0, 0.0, 0.0, 0.0]

    def odo(us, x):
        return _TX.odometry_encode(us, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_NED,
                                   x, 0.0, -2.0, q, 0.0, 0.0, 0.0, 0, 0, 0, [math.nan] * 21,
                                   [math.nan] * 21, 0, 0, 0)

    t = Telemetry()
    assert _feed(t, _pos(1000, n=1.0), t_mono=10.0) == "position"
    assert _feed(t, odo(1_010_000, 5.0), t_mono=10.5) is None
    assert t.stats["odometry_ignored"] == 1 and np.allclose(t.pos[:2], [0.0, 1.0])
    assert _feed(t, odo(2_100_000, 1.2), t_mono=11.2) == "position"  # LOCAL_POSITION_NED stopped
    assert t.pos[1] == pytest.approx(1.2)


def test_heartbeat_state():
    t = Telemetry()
    _feed(t, _TX.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                  mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                                  6 << 16, mavlink.MAV_STATE_ACTIVE))
    assert t.armed and t.custom_mode == 6 << 16


# -- timestamps far in the future, vehicle reboots (issue 13) -------------------------------
@pytest.mark.parametrize("make", [_pos, _att], ids=["LOCAL_POSITION_NED", "ATTITUDE"])
def test_far_future_timestamp_is_refused_without_moving_the_clock(make):
    t = Telemetry()
    name = "local_position_ned" if make is _pos else "attitude"
    assert _feed(t, make(1000)) is not None
    assert _feed(t, make(0xFFFFFFF0)) is None
    assert t.stats[f"{name}_future_timestamp"] == 1
    for k in range(1, 50):  # every later real sample is still accepted
        assert _feed(t, make(1000 + 20 * k)) is not None, k
    assert t.vehicle_time == pytest.approx(1.98)
    assert t.stats[f"{name}_out_of_order"] == 0 and t.time_resets == 0
    assert t.fault == "" and t.clock_fault == ""


def test_yaw_keeps_following_after_a_future_attitude():
    t = Telemetry()
    _feed(t, _att(1000, 0.0))
    _feed(t, _att(0xFFFFFFF0, 1.0))
    _feed(t, _att(1020, math.pi / 2))  # facing east: model yaw 0
    assert t.euler[2] == pytest.approx(0.0, abs=1e-6)


def test_a_genuine_telemetry_gap_is_not_a_future_timestamp():
    t = Telemetry()
    _feed(t, _pos(1000), t_mono=100.0)
    assert _feed(t, _pos(31_000), t_mono=130.0) == "position"  # 30 s silence, then 30 s later
    assert t.stats["local_position_ned_future_timestamp"] == 0


def test_vehicle_reboot_resynchronises_after_consistent_samples_on_the_ground():
    t = Telemetry()
    for k in range(100):
        _feed(t, _pos(600_000 + 20 * k))
    n = t.plausibility.resync_samples
    results = [_feed(t, _pos(50 + 20 * k)) for k in range(n + 3)]  # restarted near zero
    assert results[:n - 1] == [None] * (n - 1)
    assert results[n - 1:] == ["position"] * 4
    assert t.pos_time == pytest.approx((50 + 20 * (n + 2)) * 1e-3)
    assert t.vehicle_time == pytest.approx(t.pos_time)
    assert t.stats["local_position_ned_time_reset"] == 1 and t.time_resets == 1
    assert t.stats["local_position_ned_out_of_order"] == n
    assert t.clock_fault == "" and t.fault == ""  # disarmed on the ground: not dangerous


def test_reboot_in_flight_raises_the_clock_fault():
    t = Telemetry()
    _feed(t, _armed())
    for k in range(10):
        _feed(t, _att(600_000 + 20 * k))
    for k in range(t.plausibility.resync_samples):
        _feed(t, _att(50 + 20 * k))
    assert t.time_resets == 1
    assert t.clock_fault == "time-reset ATTITUDE in flight" and t.fault == t.clock_fault


def test_a_bogus_first_sample_does_not_lock_the_stream_out():
    t = Telemetry()
    assert _feed(t, _att(0xFFFFFFF0)) == "attitude"  # nothing to compare the first one with
    n = t.plausibility.resync_samples
    got = [_feed(t, _att(1000 + 20 * k)) for k in range(n)]
    assert got[-1] == "attitude" and t.att_time == pytest.approx(1.0 + 0.02 * (n - 1))


def test_scattered_stale_samples_never_resynchronise():
    t = Telemetry()
    _feed(t, _pos(600_000))
    for k in range(1, 40):  # one replayed old sample between every two real ones
        assert _feed(t, _pos(600_000 + 20 * k)) == "position"
        assert _feed(t, _pos(100 + 20 * k)) is None
    assert t.time_resets == 0 and t.pos_time == pytest.approx(600.78)


# -- absurd values and implausible motion ------------------------------------------------------
@pytest.mark.parametrize("fields, reason", [
    (dict(n=1e30), "position_out_of_range"),
    (dict(d=-2e5), "position_out_of_range"),
    (dict(vn=150.0), "velocity_out_of_range"),
    (dict(ve=-1e30), "velocity_out_of_range"),
])
def test_absurd_values_are_refused_as_faults(fields, reason):
    t = Telemetry()
    _feed(t, _pos(1000))
    assert _feed(t, _pos(1020, **fields)) is None
    assert np.allclose(t.pos, [0, 0, 1])
    assert t.stats[f"local_position_ned_{reason}"] == 1
    assert t.fault == f"{reason.replace('_', '-')} LOCAL_POSITION_NED"


def test_absurd_values_are_refused_in_odometry_too():
    t = Telemetry()
    msg = _TX.odometry_encode(1000, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
                              1e30, 0, 0, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, [math.nan] * 21,
                              [math.nan] * 21, 0, 0, 0)
    assert _feed(t, msg) is None and t.fault == "position-out-of-range ODOMETRY"


def test_one_km_jump_is_refused_then_re_anchored_with_the_fault_kept():
    t = Telemetry()
    for k in range(10):
        assert _feed(t, _pos(1000 + 20 * k, n=0.01 * k)) == "position"
    n = t.plausibility.resync_samples
    got = [_feed(t, _pos(1200 + 20 * k, n=1000.0 + 0.01 * k)) for k in range(n + 2)]
    assert got[:n - 1] == [None] * (n - 1) and got[n - 1:] == ["position"] * 3
    assert t.pos[1] == pytest.approx(1000.0 + 0.01 * (n + 1))  # north -> ENU y
    assert t.stats["local_position_ned_implausible_jump"] == n
    assert t.stats["local_position_ned_reanchor"] == 1
    assert t.fault == "implausible-jump LOCAL_POSITION_NED"  # stays raised


def test_a_single_glitch_does_not_re_anchor():
    t = Telemetry()
    _feed(t, _pos(1000))
    for k in range(1, 30):  # a glitch every other sample, each somewhere else
        assert _feed(t, _pos(1000 + 40 * k, n=0.001 * k)) == "position"
        assert _feed(t, _pos(1020 + 40 * k, n=500.0 * (-1) ** k)) is None
    assert t.stats["local_position_ned_reanchor"] == 0 and abs(t.pos[1]) < 0.1


def test_implausible_acceleration_is_a_fault():
    t = Telemetry()
    _feed(t, _pos(1000))
    assert _feed(t, _pos(1020, vn=40.0)) is None  # 0 -> 40 m/s in 20 ms
    assert t.fault == "implausible-acceleration LOCAL_POSITION_NED"


def test_normal_fast_flight_and_long_gaps_pass():
    t = Telemetry()
    p, v, ms = 0.0, 0.0, 0
    for k in range(500):  # 0 -> 30 m/s at 10 m/s^2, 50 Hz, with one 3 s gap
        ms += 3000 if k == 250 else 20
        dt = 3.0 if k == 250 else 0.02
        v = min(v + 10.0 * dt, 30.0)
        p += v * dt
        assert _feed(t, _pos(ms, n=p, vn=v)) == "position", k
    assert t.fault == "" and sum(t.stats.values()) == 0


def test_plausibility_bounds_are_configurable_and_validated():
    from mavbridge.telemetry import Plausibility

    t = Telemetry(Plausibility(max_position=10.0))
    _feed(t, _pos(1000, n=5.0))
    assert _feed(t, _pos(1020, n=11.0)) is None and t.fault.startswith("position-out-of-range")
    assert Plausibility().max_speed == 100.0
    with pytest.raises(ValueError, match="max_speed"):
        Plausibility(max_speed=math.nan)
    with pytest.raises(ValueError, match="resync_samples"):
        Plausibility(resync_samples=0)
    with pytest.raises(Exception):
        Plausibility().max_speed = 1.0  # frozen
