"""Unit: ArduPilot SITL's frame drag (sim.vehicle.aero) against hand-computed values, on the
airframe, and which vehicle gets it (the ArduCopter personality only)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gs_core.params import Params
from sim.vehicle.aero import GRAVITY_MSS, SitlFrameDrag, air_density
from sim.vehicle.attitude import AttitudeCommand, AttitudeLoop
from sim.vehicle.config import VehicleConfig
from sim.vehicle.core import Vehicle
from sim.vehicle.dynamics import Airframe

P = Params()
D = SitlFrameDrag()
G0 = GRAVITY_MSS
# by hand (calculator), from SIM_Frame.h's default model: m 3 kg, refSpd 15.08 m/s, refAngle
# 45 deg, refAlt 593 m, disc_area 0.385 m^2, mdrag_coef 0.2; home 584 m:
#   rho(593) = 1.225 (284.2955 / 288.15)^4.2559 = 1.15676 kg/m^3, rho(584) = 1.15778
#   drag at the reference = 3 g tan 45 = 29.420 N; thrust there 3 g / cos 45 = 41.606 N
#   momentum part = cos45 0.2 (15.08 cos45) sqrt(41.606 1.15676 0.385) = 6.4910 N
#   areaCd = (29.420 - 6.4910) / (0.5 1.15676 15.08^2) = 0.17433 m^2
#   per unit mass at hover (u1 = g): 0.2 sqrt(1.15778 0.385 g / 3) = 0.24142 1/s
#   quadratic: 0.17433 0.5 1.15778 / 3 = 0.033640 1/m
RHO_REF, RHO_HOME = 1.15676, 1.15778
AREA_CD = 0.17433
K_HOVER = 0.24142
Q = 0.033640


def test_air_density_is_the_isa_troposphere():
    assert air_density(0.0) == pytest.approx(1.225)
    assert air_density(593.0) == pytest.approx(RHO_REF, rel=1e-4)
    assert air_density(584.0) == pytest.approx(RHO_HOME, rel=1e-4)


def test_the_reference_test_splits_into_momentum_and_bluff_body_drag():
    assert D.mdrag == 0.2
    assert D.area_cd == pytest.approx(AREA_CD, rel=1e-4)
    assert D.linear(G0) == pytest.approx(K_HOVER, rel=1e-4)
    assert D.quadratic == pytest.approx(Q, rel=1e-4)
    # the split: momentum part at the reference + areaCd rho refSpd^2 / 2 = the reference drag
    mom_ref = 6.4910
    assert mom_ref + D.area_cd * 0.5 * RHO_REF * 15.08 ** 2 == pytest.approx(3.0 * G0, rel=1e-4)


def test_too_much_momentum_drag_scales_it_down_and_leaves_no_bluff_body_drag():
    d = SitlFrameDrag(mdrag_coef=2.0)              # 10x: 64.9 N > 29.4 N at the reference
    assert d.area_cd == 0.0
    assert d.mdrag == pytest.approx(2.0 * 29.41995 / 64.910, rel=1e-3)


@pytest.mark.parametrize("v, u1, want", [
    (1.0, G0, -(K_HOVER + Q)),                     # 0.27506
    (2.0, G0, -(2 * K_HOVER + 4 * Q)),             # quadratic grows 4x
    (-2.0, G0, 2 * K_HOVER + 4 * Q),               # against the velocity
    (1.0, 4 * G0, -(2 * K_HOVER + Q)),             # momentum drag ~ sqrt(thrust)
    (1.0, 0.0, -Q),                                # no thrust, no momentum drag
    (1.0, -5.0, -Q),                               # (a negative thrust counts as none)
])
def test_level_force_law(v, u1, want):
    ax, ay, az = D(v, 0.0, 0.0, 0.0, 0.0, 0.0, u1)
    assert ax == pytest.approx(want, rel=1e-4)
    assert ay == 0.0 and az == 0.0


def test_quadratic_drag_is_per_body_axis():
    # yaw 45 deg, flying east at 1 m/s: 0.707 m/s on body x and on body y; the quadratic part
    # is q (0.5, -0.5) in body axes, q (0.707, 0) in the world: less than q at yaw 0
    ax, ay, az = D(1.0, 0.0, 0.0, 0.0, 0.0, math.radians(45.0), G0)
    assert ax == pytest.approx(-(K_HOVER + Q / math.sqrt(2.0)), rel=1e-4)
    assert ay == pytest.approx(0.0, abs=1e-12)
    assert az == 0.0


def test_a_tilted_frame_rotates_the_quadratic_part():
    # pitch 30 deg (nose down), climbing at 1 m/s: body velocity (-0.5, 0, 0.866); quadratic
    # drag -q (-0.25, 0, 0.75) in body axes, back in the world -q (0.1585, 0, 0.7745); the
    # momentum part is isotropic, -k (0, 0, 1)
    ax, ay, az = D(0.0, 0.0, 1.0, math.radians(30.0), 0.0, 0.0, G0)
    assert ax == pytest.approx(-Q * 0.158494, rel=1e-4)
    assert ay == pytest.approx(0.0, abs=1e-12)
    assert az == pytest.approx(-(K_HOVER + Q * 0.774519), rel=1e-4)
    # roll 30 deg, moving north (y) at 1 m/s: body (0, 0.866, -0.5) (FLU, z tilted towards -y)
    ax, ay, az = D(0.0, 1.0, 0.0, 0.0, math.radians(30.0), 0.0, G0)
    assert ax == pytest.approx(0.0, abs=1e-12)
    assert ay == pytest.approx(-(K_HOVER + Q * 0.774519), rel=1e-4)
    assert az == pytest.approx(-Q * 0.158494, rel=1e-4)


def test_bad_frames_are_refused():
    for kw in ({"mass": 0.0}, {"ref_speed": -1.0}, {"ref_angle_deg": 90.0}, {"mdrag_coef": -0.1},
               {"num_motors": 0}, {"disc_area": math.nan}):
        with pytest.raises(ValueError, match="SITL frame drag"):
            SitlFrameDrag(**kw)


def _coast(aero, v0=2.0, seconds=2.0):
    """Level at hover thrust, yaw 0, flying east at v0: the velocity after ``seconds``."""
    x0 = np.zeros(12)
    x0[2] = 10.0
    x0[6] = v0
    af = Airframe(P, x0=x0, loop=AttitudeLoop(drag=P.drag[3:]), motor_tau=0.0, aero=aero)
    af.u = [P.g, 0.0, 0.0, 0.0]
    af.advance(AttitudeCommand(u1=P.g), int(seconds * af.rate))
    return af.x[6]


def test_the_airframe_decelerates_by_the_law():
    # dv/dt = -(d1 + k(g)) v - q v|v| for the model's g = 9.8 and its own linear d1 (0.005 1/s);
    # the exact solution of v' = -a v - q v^2 is v0 a / ((a + q v0) e^{a t} - q v0)
    a = P.drag[0] + D.linear(P.g)
    v0, t = 2.0, 2.0
    want = v0 * a / ((a + Q * v0) * math.exp(a * t) - Q * v0)
    got = _coast(D, v0, t)
    assert got == pytest.approx(want, rel=1e-4)    # 1.16 m/s
    assert got < 1.2
    bare = _coast(None, v0, t)                    # the model's own linear drag only
    assert bare == pytest.approx(v0 * math.exp(-P.drag[0] * t), rel=1e-6)


def test_only_the_arducopter_personality_gets_it():
    v = Vehicle(VehicleConfig(autopilot="ardupilot"))          # inner loop auto = ardupilot
    assert isinstance(v.aero, SitlFrameDrag) and v.airframe.aero is v.aero
    assert v.params == P                                        # the params are not touched
    assert Vehicle(VehicleConfig(autopilot="ardupilot", airframe_drag="none")).aero is None
    assert Vehicle(VehicleConfig(autopilot="ardupilot", inner_loop="ideal")).aero is None
    assert Vehicle(VehicleConfig()).aero is None                # PX4: SIH's linear drag only
    assert Vehicle(VehicleConfig(inner_loop="ideal")).airframe.aero is None
    forced = Vehicle(VehicleConfig(inner_loop="ideal", airframe_drag="ardupilot-sitl"))
    assert isinstance(forced.aero, SitlFrameDrag)
    with pytest.raises(ValueError, match="airframe_drag must be one of"):
        VehicleConfig(airframe_drag="quadratic")


def test_drag_and_wind_add_up_to_a_terminal_speed():
    # a steady 0.1 m/s^2 wind push east against (d1 + k) v + q v^2, a = 0.005 + 0.24134:
    # v = (-a + sqrt(a^2 + 0.4 q)) / 2q = 0.3856 m/s
    x0 = np.zeros(12)
    x0[2] = 10.0
    af = Airframe(P, x0=x0, loop=AttitudeLoop(drag=P.drag[3:]), motor_tau=0.0, aero=D,
                  wind=(0.1, 0.0, 0.0))
    af.u = [P.g, 0.0, 0.0, 0.0]
    af.advance(AttitudeCommand(u1=P.g), 40000)
    a = P.drag[0] + D.linear(P.g)
    want = (-a + math.sqrt(a * a + 4 * Q * 0.1)) / (2 * Q)
    assert want == pytest.approx(0.3856, abs=0.0005)
    assert af.x[6] == pytest.approx(want, rel=2e-3)
    assert af.x[7] == 0.0
