"""Integration: the realistic inner loops through the running ``gsq vehicle`` over real UDP.

Lockstep, so every timing is on the vehicle's clock (ATTITUDE.time_boot_ms), never the wall
clock. A 10 deg roll step in SET_ATTITUDE_TARGET must reach half the step as late as the
real stacks do (../shared/autopilots/README.md: ArduCopter 0.28-0.32 s, PX4 155-205 ms;
the time to half the step, the measure under which gsq identify reproduces the README's
ArduCopter number on ArduCopter SITL, docs/vehicle.md).
"""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from sim.vehicle.inner_loop import step_lag

pytestmark = pytest.mark.integration

GUIDED_NOGPS, LAND = 20, 9
STEP = math.radians(10.0)


def _att(msgs):
    return [m for m in msgs if m.get_type() == "ATTITUDE"][-1]


def _lpn(msgs):
    out = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    return out[-1] if out else None


def take_off(c, thrust: float, hover: float, height: float = 3.0, max_ticks: int = 800):
    """Tick at ``thrust`` until ``height`` m, then hover 0.5 s; returns the lift-off time (s
    after the first setpoint with the motors armed) and the last ATTITUDE."""
    t_first = None
    lift = None
    for _ in range(max_ticks):
        msgs = c.tick(thrust)
        a, p = _att(msgs), _lpn(msgs)
        t_first = a.time_boot_ms if t_first is None else t_first
        if lift is None and p is not None and p.z < -0.01:
            lift = (a.time_boot_ms - t_first) / 1000.0
        if p is not None and -p.z > height:
            break
    else:
        raise AssertionError(f"no take-off to {height} m in {max_ticks} ticks")
    for _ in range(50):
        msgs = c.tick(hover)
    return lift, _att(msgs)


def roll_step(c, quat, hover: float, n: int = 150, name: str = ""):
    """A 10 deg roll step at hover thrust; returns the half-step time on the vehicle clock
    (and prints the half, 63 % and 90 % times and the overshoot: ``pytest -s``)."""
    t0 = c.tick(hover)[-1].time_boot_ms          # the instant the step setpoint arrives
    q = quat(STEP, 0.0, 0.0)
    t, roll = [], []
    for _ in range(n):
        a = _att(c.tick(hover, q))
        t.append((a.time_boot_ms - t0) / 1000.0)
        roll.append(a.roll)
    assert abs(roll[-1] - STEP) < math.radians(1.0), math.degrees(roll[-1])
    half = step_lag(t, roll, STEP)
    print(f"\n{name}: 10 deg roll step: half {half:.3f} s, 63 % "
          f"{step_lag(t, roll, STEP, frac=1 - math.exp(-1)):.3f} s, 90 % "
          f"{step_lag(t, roll, STEP, frac=0.9):.3f} s, overshoot "
          f"{math.degrees(max(roll) - STEP):.2f} deg")
    return half


def test_ardupilot_inner_loop_over_udp(vehicle, quat):
    v = vehicle("--autopilot", "ardupilot", "--inner-loop", "ardupilot", "--lockstep")
    c = v.client()
    c.tick(0.0)
    assert c.set_interval(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10000).result == 0
    c.send(c.mav.param_set_encode(1, 1, b"GUID_OPTIONS", 8.0, M.MAV_PARAM_TYPE_INT32))
    assert c.recv("PARAM_VALUE", 2.0, cond=lambda m: m.param_id == "GUID_OPTIONS") is not None
    assert c.command(176, 1.0, GUIDED_NOGPS).result == M.MAV_RESULT_ACCEPTED
    assert c.arm().result == M.MAV_RESULT_ACCEPTED
    lift, _ = take_off(c, 0.5, 0.39)
    print(f"\nardupilot: lift-off {lift:.2f} s after the first setpoint at thrust 0.5")
    assert 1.5 <= lift <= 2.0, f"lift-off {lift:.2f} s after the first command (spool-up)"
    lag = roll_step(c, quat, 0.39, name="ardupilot")
    assert 0.28 <= lag <= 0.32, f"ArduCopter personality: 50 % after {lag:.3f} s"
    # disarm refused in the air: COMMAND_ACK FAILED and a STATUSTEXT, as ArduCopter
    c.drain()
    ack = c.arm(False)
    assert ack.result == M.MAV_RESULT_FAILED
    st = c.recv("STATUSTEXT", 2.0, cond=lambda m: "not landed" in m.text)
    assert st is not None
    # LAND; just after touchdown the land detector has not yet decided: still refused
    assert c.command(176, 1.0, LAND).result == M.MAV_RESULT_ACCEPTED
    zs = []
    for _ in range(4000):
        p = _lpn(c.tick(0.39))
        zs.append(p.z)
        if p.z > -0.005:
            break
    else:
        raise AssertionError(f"no touchdown in LAND: z {zs[::400]}")
    assert c.arm(False).result == M.MAV_RESULT_FAILED
    disarmed = False
    for _ in range(400):                           # LAND disarms by itself on the ground
        hbs = [m for m in c.tick(0.39) if m.get_type() == "HEARTBEAT"]
        if any(not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED for m in hbs):
            disarmed = True
            break
    assert disarmed


def test_px4_inner_loop_over_udp(vehicle, quat):
    # the true height (no estimator error): the lift-off is timed from the reported z
    v = vehicle("--inner-loop", "px4", "--lockstep", "--height-error", "0,0", "--estimate-bands", "none")
    c = v.client()
    c.tick(0.5)
    assert c.arm().result == M.MAV_RESULT_ACCEPTED
    assert c.set_px4_mode(6).result == M.MAV_RESULT_ACCEPTED
    lift, _ = take_off(c, 0.6, 0.49)
    print(f"\npx4: lift-off {lift:.2f} s after the first setpoint at thrust 0.6")
    assert lift < 0.2                              # no spool-up on PX4
    lag = roll_step(c, quat, 0.49, name="px4")
    assert 0.155 <= lag <= 0.205, f"PX4 personality: 50 % after {lag:.3f} s"
    ack = c.arm(False)
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert c.recv("STATUSTEXT", 2.0, cond=lambda m: "Disarming denied: not landed" in m.text)


def test_ideal_inner_loop_stays_fast_over_udp(vehicle, quat):
    v = vehicle("--lockstep")
    c = v.client()
    c.tick(0.5)
    assert c.arm().result == M.MAV_RESULT_ACCEPTED
    assert c.set_px4_mode(6).result == M.MAV_RESULT_ACCEPTED
    lift, _ = take_off(c, 0.6, 0.5)
    print(f"\nideal: lift-off {lift:.2f} s after the first setpoint at thrust 0.6")
    assert roll_step(c, quat, 0.5, name="ideal") < 0.08
