"""Unit: the realistic inner loops (sim.vehicle.inner_loop) on the airframe, no I/O.

Step timings against ../shared/autopilots/README.md: ArduCopter reaches a commanded attitude
step 0.28-0.32 s late, PX4 155-205 ms late ("late" = the time to half the step, see
docs/vehicle.md).
"""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from gs_core.params import Params
from sim.vehicle.attitude import AttitudeCommand
from sim.vehicle.config import VehicleConfig, vehicle_limits
from sim.vehicle.core import Vehicle
from sim.vehicle.dynamics import Airframe
from sim.vehicle.inner_loop import (SIH_DRAG, ArduCopterLoop, PX4Loop, make_inner_loop,
                                    step_lag)

P = Params()
H = 1e-3
STEP = math.radians(10.0)
HOVER = {"ideal": 0.5, "ardupilot": 0.39, "px4": 0.49}
WINDOW = {"ardupilot": (0.28, 0.32), "px4": (0.155, 0.205)}


def airborne(name):
    loop = (ArduCopterLoop(H, P.g, P.drag[3:], spool_time=0.0) if name == "ardupilot"
            else make_inner_loop(name, H, P.g, P.drag[3:]))    # spool-up: its own test
    af = Airframe(P, rate=1000, limits=vehicle_limits(), loop=loop,
                  x0=[0, 0, 50, 0, 0, 0, 0, 0, 0, 0, 0, 0])
    hover = HOVER[name]
    for _ in range(300):
        af.step(AttitudeCommand(u1=P.g, thrust=hover, stamp=1))
    return af, loop, hover


def step_response(name, axis, n=1500):
    af, loop, hover = airborne(name)
    kw = {3: "theta", 4: "phi", 5: "psi"}[axis]
    psi0 = af.x[5]
    t, y = [], []
    for k in range(n):
        ref = STEP + (psi0 if axis == 5 else 0.0)
        af.step(AttitudeCommand(u1=P.g, thrust=hover, stamp=2, **{kw: ref}))
        t.append((k + 1) * H)
        y.append(af.x[axis] - (psi0 if axis == 5 else 0.0))
    return t, y


@pytest.mark.parametrize("name", ["ardupilot", "px4"])
@pytest.mark.parametrize("axis", [3, 4])
def test_step_lag_matches_the_real_stacks(name, axis):
    t, y = step_response(name, axis)
    lag = step_lag(t, y, STEP)
    lo, hi = WINDOW[name]
    assert lo <= lag <= hi, f"{name} axis {axis}: 50 % after {lag:.3f} s, README {lo}-{hi} s"
    assert abs(y[-1] - STEP) < math.radians(0.5)            # it does get there
    assert max(y) - STEP < 0.05 * STEP                        # well damped, as the stacks


def test_ideal_loop_is_much_faster():
    t, y = step_response("ideal", 4)
    assert step_lag(t, y, STEP) < 0.08


def test_yaw_reaches_its_target():
    for name in ("ardupilot", "px4"):
        t, y = step_response(name, 5, n=4000)                 # yaw is slow on both stacks
        assert abs(y[-1] - STEP) < math.radians(1.0), name
        assert step_lag(t, y, STEP) > 0.15, name           # not the ideal loop's 0.07 s


def test_ardupilot_body_rates_only_extrapolate_between_messages():
    af, loop, hover = airborne("ardupilot")
    rate = 0.5  # rad/s of roll in the setpoint, attitude 0 in every message
    # a new message every 20 ms: the target restarts at 0 each time, the roll stays small
    for k in range(500):
        af.step(AttitudeCommand(u1=P.g, thrust=hover, phi_dot=rate, stamp=10 + k // 20))
    assert abs(af.x[4]) < math.radians(1.0)
    # one message, no new one: the desired roll is extrapolated at the message's rate
    for _ in range(500):
        af.step(AttitudeCommand(u1=P.g, thrust=hover, phi_dot=rate, stamp=999))
    ramp = 0.5 - loop.delay                                 # the message arrives 30 ms late
    assert loop.desired[1] == pytest.approx(rate * ramp, abs=2e-3)
    # the shaper follows the ramp ATC_INPUT_TC late (the rates are no feed-forward)
    assert loop.target[1] == pytest.approx(rate * (ramp - 0.15), abs=0.02)


def test_ardupilot_angle_boost_and_spool_up():
    loop = ArduCopterLoop(H, P.g)
    # spool-up: thrust ramps over 2 s from the first command
    u1 = [loop(AttitudeCommand(thrust=0.39, stamp=1), 0, 0, 0, 0, 0, 0)[0] for _ in range(2000)]
    assert u1[999] == pytest.approx(0.5 * P.g, rel=0.01)
    assert u1[-1] == pytest.approx(P.g, rel=1e-6)
    # angle boost: the thrust is divided by cos(tilt of the target)
    tilt = math.radians(20.0)
    for _ in range(3000):
        u = loop(AttitudeCommand(phi=tilt, thrust=0.39, stamp=2), 0, tilt, 0, 0, 0, 0)
    assert loop.target[1] == pytest.approx(tilt, abs=1e-3)
    assert u[0] == pytest.approx(P.g / math.cos(tilt), rel=1e-3)
    # the autopilot's own guidance (no raw thrust): no boost
    for _ in range(40):                                      # past the 30 ms delay line
        u = loop(AttitudeCommand(phi=tilt, u1=P.g, stamp=2), 0, tilt, 0, 0, 0, 0)
    assert u[0] == pytest.approx(P.g, rel=1e-6)
    loop.motors_off()                                        # re-arming spools up again
    assert loop(AttitudeCommand(thrust=0.39, stamp=3), 0, 0, 0, 0, 0, 0)[0] < 0.01 * P.g


def test_ardupilot_lift_off_after_spool_up():
    loop = ArduCopterLoop(H, P.g)
    af = Airframe(P, rate=1000, limits=vehicle_limits(), loop=loop)
    assert af.on_ground
    for k in range(3000):
        af.step(AttitudeCommand(thrust=0.5, stamp=1))
        if not af.on_ground:
            break
    assert 1.5 <= (k + 1) * H <= 2.0, f"lift-off {(k + 1) * H:.3f} s after the first command"


@pytest.mark.parametrize("name", ["ardupilot", "px4"])
def test_true_hover_thrust(name):
    af, loop, hover = airborne(name)
    vz0 = af.x[8]
    for _ in range(1000):
        af.step(AttitudeCommand(u1=P.g, thrust=hover, stamp=1))
    assert abs(af.x[8] - vz0) < 0.02                         # hover thrust: no acceleration
    af2, _, _ = airborne(name)
    for _ in range(1000):
        af2.step(AttitudeCommand(u1=P.g, thrust=hover * 1.1, stamp=1))
    assert af2.x[8] > vz0 + 0.5                               # 10 % more climbs


def test_px4_vehicle_has_sih_drag_and_land_detector():
    v = Vehicle(VehicleConfig(inner_loop="px4"))
    # SIH's drag per unit mass (SIH_KDV 1 N s/m on SIH_MASS 1 kg = 1.0 1/s), not its N s/m on
    # our 2 kg airframe: the circle on SIH showed 0.96-1.07 1/s (docs/autopilots.md)
    assert SIH_DRAG == 1.0
    assert v.params.k1 / v.params.m == pytest.approx(P.k1 / P.m + 1.0)
    assert v.cfg.params.k1 == P.k1                          # the design's params are untouched
    assert isinstance(v.airframe.loop, PX4Loop)
    assert v.commander.land_detect == 1.0
    assert Vehicle(VehicleConfig()).commander.land_detect == 1.0          # the default: auto = px4
    assert Vehicle(VehicleConfig(inner_loop="ideal")).commander.land_detect == 0.0


def test_bad_names_are_refused():
    with pytest.raises(ValueError, match="unknown inner loop"):
        make_inner_loop("betaflight", H, P.g, P.drag[3:])
    with pytest.raises(ValueError, match="inner_loop must be one of"):
        VehicleConfig(inner_loop="fast")
    with pytest.raises(ValueError, match="needs the autopilot personality"):
        VehicleConfig(autopilot="px4", inner_loop="ardupilot")
    assert VehicleConfig(autopilot="ardupilot", inner_loop="auto").inner == "ardupilot"


@pytest.mark.parametrize("guid_options, refused", [(8, True), (0, False)])
def test_arducopter_land_detector_is_blind_in_guided_with_raw_thrust(guid_options, refused):
    """ArduCopter under attitude targets with raw thrust never detects its landing (no descent
    is demanded of its position controller), so it refuses the disarm on the ground until LAND
    (measured on ArduCopter SITL: COMMAND_ACK FAILED in GUIDED_NOGPS; LAND disarmed it)."""
    v = Vehicle(VehicleConfig(autopilot="ardupilot", guid_options=guid_options))
    c, x = v.commander, v.airframe._x
    assert c.set_mode(v.personality.mode("GUIDED_NOGPS"), x, 0.0, 0.0) == M.MAV_RESULT_ACCEPTED
    assert c.arm(x, True, 0.0, 0.0) == M.MAV_RESULT_ACCEPTED
    for k in range(1, 301):  # 3 s armed on the ground
        c.update(x, True, k * 0.01, k * 0.01)
    assert c.land_detected(True) is not refused
    assert (c.disarm(True, force=False) != M.MAV_RESULT_ACCEPTED) is refused
    if refused:
        assert c.set_mode(v.personality.mode("LAND"), x, 3.0, 3.0) == M.MAV_RESULT_ACCEPTED
        assert c.land_detected(True) and c.disarm(True, force=False) == M.MAV_RESULT_ACCEPTED
