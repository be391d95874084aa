"""Integration: lockstep mode (deterministic, faster than real time) over real UDP."""
from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import common as M

pytestmark = pytest.mark.integration

OFFBOARD = 6 << 16


def fly_script(c, quat, n=300):
    """Arm, OFFBOARD, climb with a roll step; returns the telemetry values of every tick."""
    first = c.tick(0.5)
    assert first[-1].time_boot_ms == 10
    assert c.arm().result == M.MAV_RESULT_ACCEPTED
    assert c.set_px4_mode(6).result == M.MAV_RESULT_ACCEPTED
    rows = []
    for k in range(n):
        thrust = 0.62 if k < 100 else 0.5
        q = quat(math.radians(4.0), 0.0, math.radians(10.0)) if k >= 150 else (1.0, 0.0, 0.0, 0.0)
        for m in c.tick(thrust, q):
            t = m.get_type()
            if t == "ATTITUDE":
                rows.append((t, m.time_boot_ms, m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed,
                             m.yawspeed))
            elif t == "LOCAL_POSITION_NED":
                rows.append((t, m.time_boot_ms, m.x, m.y, m.z, m.vx, m.vy, m.vz))
            elif t in ("ATTITUDE_QUATERNION", "ODOMETRY", "GLOBAL_POSITION_INT"):
                rows.append((t, m.get_payload()))
    return rows


def test_lockstep_is_deterministic_and_faster_than_real_time(vehicle, quat):
    runs = []
    for seed in (5, 5, 6):
        v = vehicle("--lockstep", "--noise", "0.02,0.01", "--seed", seed)
        c = v.client()
        t0 = time.monotonic()
        rows = fly_script(c, quat)
        wall = time.monotonic() - t0
        runs.append(rows)
        v.stop()
        sim = 3.01
        assert wall < sim / 2, f"lockstep took {wall:.2f} s wall for {sim} s simulated"
    a, b, other = runs
    assert a == b                       # bit for bit, noise included
    assert a != other                   # the seed matters
    att = [r for r in a if r[0] == "ATTITUDE"]
    lpn = [r for r in a if r[0] == "LOCAL_POSITION_NED"]
    assert len(att) == 300              # exactly one ATTITUDE (the tick) per setpoint
    assert [r[1] for r in att] == [20 + 10 * k for k in range(300)]
    assert len(lpn) == 150              # 50 Hz in simulated time
    assert -lpn[-1][4] > 1.0            # climbed (NED z up is negative)
    assert abs(math.degrees(att[-1][2]) - 4.0) < 1.0 and abs(math.degrees(att[-1][4]) - 10.0) < 2.0


def test_lockstep_time_stands_still_and_idle_resend(vehicle):
    v = vehicle("--lockstep")
    c = v.client()
    m1 = c.recv("ATTITUDE", 3.0)     # sent at start and once a second while idle
    m2 = c.recv("ATTITUDE", 3.0)
    assert m1.time_boot_ms == m2.time_boot_ms == 0
    lpn = c.recv("LOCAL_POSITION_NED", 2.0)
    assert lpn.time_boot_ms == 0
    assert c.recv("HEARTBEAT", 2.0) is not None
    # a rejected setpoint gets no tick; an accepted one advances exactly one period
    c.setpoint(thrust=float("nan"))
    assert c.recv("ATTITUDE", 0.3, cond=lambda m: m.time_boot_ms > 0) is None
    msgs = c.tick(0.5)
    assert msgs[-1].time_boot_ms == 10
    types = [m.get_type() for m in msgs]
    assert types.index("LOCAL_POSITION_NED") < types.index("ATTITUDE") == len(types) - 1


def test_lockstep_failsafe_free_runs_lands_and_disarms(vehicle):
    v = vehicle("--lockstep")
    c = v.client()
    c.tick(0.5)
    assert c.arm().result == M.MAV_RESULT_ACCEPTED
    assert c.set_px4_mode(6).result == M.MAV_RESULT_ACCEPTED
    for k in range(60):
        c.tick(0.65 if k < 40 else 0.35)
    # stop: after COM_OF_LOSS_T of wall clock the failsafe runs in (free-running) sim time
    hb = c.recv("HEARTBEAT", 3.0, cond=lambda m: m.system_status == M.MAV_STATE_CRITICAL)
    assert hb is not None and hb.custom_mode == 0x03040000
    assert c.recv("STATUSTEXT", 1.0, cond=lambda m: "offboard" in m.text.lower()) is not None
    hb = c.recv("HEARTBEAT", 10.0, cond=lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb is not None and hb.custom_mode == (4 << 16) | (6 << 24)
    lpn = c.recv("LOCAL_POSITION_NED", 2.0)
    assert lpn.z == 0.0
    t1 = lpn.time_boot_ms
    time.sleep(1.2)  # disarmed: simulated time stands still again
    c.drain()
    lpn = c.recv("LOCAL_POSITION_NED", 2.0)
    assert lpn.time_boot_ms - t1 < 100


@pytest.mark.parametrize("bundle", ["auto", "false"])
def test_a_tick_state_is_one_datagram_unless_unbundled(vehicle, tmp_path, bundle):
    import select

    cfg = tmp_path / "v.toml"
    value = '"auto"' if bundle == "auto" else "false"
    cfg.write_text(f"[vehicle]\nbundle_datagrams = {value}\n")
    v = vehicle("--lockstep", "--config", cfg)
    c = v.client()
    c.recv("ATTITUDE", 3.0)
    time.sleep(0.05)
    c.drain()
    c.setpoint(0.5)           # the first tick: every stream is due
    datagrams = []
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        r, _, _ = select.select([c.sock], [], [], 0.5)
        if not r:
            break
        types = [m.get_type() for m in c.parser.parse_buffer(c.sock.recv(65535))]
        datagrams.append(types)
        if "ATTITUDE" in types:
            break
    assert datagrams and datagrams[-1][-1] == "ATTITUDE"
    flat = [t for d in datagrams for t in d]
    assert flat.index("LOCAL_POSITION_NED") < flat.index("ATTITUDE") == len(flat) - 1
    if bundle == "auto":      # the state of the tick in one datagram, status messages alone
        assert datagrams[-1] == ["LOCAL_POSITION_NED", "ODOMETRY", "ATTITUDE_QUATERNION",
                                 "ATTITUDE"]
        assert all(len(d) == 1 for d in datagrams[:-1])
    else:                     # pymavlink style: one message per datagram
        assert all(len(d) == 1 for d in datagrams)
