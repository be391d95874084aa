"""The outcome checker reads facts from a flight's tlog and CSV, not from what a program printed."""
from __future__ import annotations

import csv

import numpy as np
import pytest
from pymavlink import mavutil

from mavbridge.flightlog import COLUMNS
from mavbridge.outcome_check import SMOOTH_SAMPLES, check_flight, rmse_from_csv, touchdown_speed
from mavwire.tlog import TlogWriter

M = mavutil.mavlink
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def write_flight(path, *, land_speed=0.5, disarm=True, ess=True, end_height=0.0, ground=0.3,
                 land_detector=M.MAV_LANDED_STATE_ON_GROUND, bridge_says_armed=False, jitter_at=(), jitter=0.0):
    """A synthetic flight at 50 Hz: 2 s on the ground, climb to 3 m at 1 m/s, 3 s hold, descend
    at ``land_speed`` to ``end_height`` above the ground, 2 s at rest, disarm (or not)."""
    veh = M.MAVLink(None, srcSystem=1, srcComponent=1)
    us = M.MAVLink(None, srcSystem=1, srcComponent=191)
    dt, t, h = 0.02, 0.0, 0.0
    segs = [(2.0, 0.0), (3.0, 1.0), (3.0, 0.0), ((3.0 - end_height) / land_speed, -land_speed), (2.0, 0.0)]
    with TlogWriter(path) as w:
        def send(mav, msg, ts):
            w.write(msg.pack(mav), t=1.7e9 + ts)

        for k, (dur, vz) in enumerate(segs):
            armed = 1 <= k <= 3 or (k == 4 and not disarm)
            for i in range(int(round(dur / dt))):
                t += dt
                h += vz * dt
                v = jitter if (k == 4 and i in jitter_at) else vz  # the estimator's vz on the ground (up +)
                send(veh, veh.local_position_ned_encode(int(t * 1000), 1.0, 2.0, -(ground + h), 0.0, 0.0, -v), t)
                if int(t / dt) % 50 == 0:
                    send(veh, veh.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4,
                                                   ARMED if armed else M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                                   6 << 16, M.MAV_STATE_ACTIVE), t)
                    send(us, us.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID,
                                                 ARMED if bridge_says_armed else 0, 0, M.MAV_STATE_ACTIVE), t)
                    if ess:
                        state = M.MAV_LANDED_STATE_IN_AIR if 1 <= k <= 3 else \
                            (land_detector if k == 4 else M.MAV_LANDED_STATE_ON_GROUND)
                        send(veh, veh.extended_sys_state_encode(0, state), t)
        if disarm:  # the HEARTBEAT that shows it, right away
            send(veh, veh.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4,
                                           M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6 << 16, M.MAV_STATE_STANDBY), t)


def write_csv(path, err=0.3, n=200):
    cols = list(COLUMNS[:13])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for k in range(n):
            phase = "mission" if 50 <= k < 150 else "hold"
            ref = [np.sin(k / 10), np.cos(k / 10), 2.0, 0.1 * k]
            meas = [ref[0] + err, ref[1], ref[2], ref[3] + 0.05]
            w.writerow([k * 0.01, phase, k * 0.01, k % 2, *meas, k * 0.01, *ref])


def test_a_good_flight_passes(tmp_path):
    write_flight(tmp_path / "f.tlog", bridge_says_armed=True)
    f = check_flight(tmp_path / "f.tlog")
    assert f.ok, f.problems
    assert f.vehicle == (1, 1) and f.armed_seen and f.disarmed and f.landed and f.at_rest
    assert f.ground_z_m == pytest.approx(0.3)
    assert f.max_height_m == pytest.approx(3.0, abs=0.03)
    assert f.touchdown_speed_mps == pytest.approx(0.5)
    assert "OK" in f.summary()


def test_a_hard_landing_fails(tmp_path):
    write_flight(tmp_path / "f.tlog", land_speed=3.0)
    f = check_flight(tmp_path / "f.tlog")
    assert not f.ok and f.touchdown_speed_mps == pytest.approx(3.0)
    assert any("touchdown at 3.00 m/s" in p for p in f.problems)
    assert check_flight(tmp_path / "f.tlog", max_touchdown_speed=4.0).ok


def test_a_noisy_sample_or_an_estimator_drifting_up_on_the_ground_is_not_a_descent(tmp_path):
    write_flight(tmp_path / "a.tlog", jitter_at=(30, 99), jitter=-0.4)  # 0.6 s after touchdown, the last sample
    f = check_flight(tmp_path / "a.tlog")
    assert f.ok and f.at_rest and f.touchdown_speed_mps == pytest.approx(0.5), f.problems
    write_flight(tmp_path / "b.tlog", land_speed=3.0, jitter_at=(30,), jitter=-0.4)
    f = check_flight(tmp_path / "b.tlog")
    assert f.touchdown_speed_mps == pytest.approx(3.0) and not f.ok
    # PX4 SIH: the EKF climbs at 0.3 m/s on the ground after the landing, the land detector says ON_GROUND
    write_flight(tmp_path / "c.tlog", jitter_at=range(40, 100), jitter=0.3)
    f = check_flight(tmp_path / "c.tlog")
    assert f.ok and not f.at_rest and f.touchdown_speed_mps == pytest.approx(0.5), f.problems


def test_still_armed_fails_even_if_another_component_says_otherwise(tmp_path):
    write_flight(tmp_path / "f.tlog", disarm=False)
    f = check_flight(tmp_path / "f.tlog")
    assert f.armed_seen and not f.disarmed
    assert "the last HEARTBEAT shows the vehicle still armed" in f.problems


def test_landed_comes_from_the_land_detector_not_the_ekf_height(tmp_path):
    # PX4 SIH: the EKF's height at touchdown can be a metre off; the land detector is right
    write_flight(tmp_path / "a.tlog", end_height=0.9)
    assert check_flight(tmp_path / "a.tlog").ok
    write_flight(tmp_path / "b.tlog", end_height=0.9, land_detector=M.MAV_LANDED_STATE_IN_AIR)
    f = check_flight(tmp_path / "b.tlog")
    assert not f.landed and any("landed_state 2" in p for p in f.problems)
    # without EXTENDED_SYS_STATE the height decides
    write_flight(tmp_path / "c.tlog", end_height=0.9, ess=False)
    f = check_flight(tmp_path / "c.tlog")
    assert not f.landed and any("0.90 m from the ground" in p for p in f.problems)
    write_flight(tmp_path / "d.tlog", ess=False)
    assert check_flight(tmp_path / "d.tlog").ok


def test_rmse_from_the_csv_mission_rows_and_the_bound(tmp_path):
    write_flight(tmp_path / "f.tlog")
    write_csv(tmp_path / "f.csv", err=0.3)
    m = rmse_from_csv(tmp_path / "f.csv")
    assert m["samples"] == 50 and m["rmse_pos_m"] == pytest.approx(0.3)
    assert m["rmse_yaw_rad"] == pytest.approx(0.05)
    assert check_flight(tmp_path / "f.tlog", tmp_path / "f.csv", rmse_bound=0.31).ok
    f = check_flight(tmp_path / "f.tlog", tmp_path / "f.csv", rmse_bound=0.2)
    assert f.problems == ["rmse_pos 0.300 m above the bound 0.2 m"]
    assert check_flight(tmp_path / "f.tlog", rmse_bound=0.5).problems == ["an RMSE bound needs the flight's CSV"]


def test_nothing_flown(tmp_path):
    path = tmp_path / "empty.tlog"
    with TlogWriter(path):
        pass
    f = check_flight(path)
    assert not f.ok
    assert "no HEARTBEAT from an autopilot in the tlog" in f.problems
    assert "no LOCAL_POSITION_NED from the vehicle" in f.problems


def test_touchdown_is_the_end_of_the_last_descent_not_the_first_stop_near_the_ground():
    # PX4 SIH, CI of December 2026: the descent paused 0.6 m above the take-off ground (the EKF's
    # height 0.5 m off), then went on and hit the ground at 2.15 m/s; the first stop is not it
    dt = 0.02
    vz = np.concatenate([np.full(100, -0.5), np.zeros(50), np.full(30, -2.15), np.zeros(100)])
    t = np.arange(vz.size) * dt
    speed, t_td = touchdown_speed(t, vz)
    assert speed == pytest.approx(2.15) and t_td == pytest.approx(t[179 + SMOOTH_SAMPLES // 2], abs=0.2)
    speed, _ = touchdown_speed(t[:150], vz[:150])  # had it ended at the pause: gentle
    assert speed == pytest.approx(0.5)
    assert touchdown_speed(t, np.zeros_like(vz)) == (None, None)
    assert touchdown_speed([], []) == (None, None)
    with pytest.raises(ValueError, match="shapes"):
        touchdown_speed(t, vz[:-1])
