"""gs_core.feasibility: unflyable references are refused before take-off, naming the time."""
import math

import numpy as np
import pytest

from gs_core.feasibility import ReferenceLimits, check_reference
from gs_core.flight_plan import flight_plan
from gs_core.reference import make_scenario


def _plan(name, **over):
    p = flight_plan(make_scenario(name, **over), np.zeros(3), 0.0)
    return p, (p.leg_start("hold"), p.leg_start("land"))


def check(p, **kw):
    """check_reference with the plan's touchdown leg allowed to press the vehicle down."""
    return check_reference(p, pressing=(p.leg_start("touchdown"), p.duration), **kw)


def test_the_thesis_paths_raised_above_the_ground_pass():
    for name, over in (("circle-tangent", {}), ("helix", {}), ("lissajous", {"z_levels": (2.0, 6.0, 10.0)})):
        p, air = _plan(name, **over)
        check(p, dt=0.02, ground_z=0.0, airborne=air)


def test_a_reference_on_or_under_the_ground_is_refused_with_its_time():
    p, air = _plan("lissajous")  # the thesis' Lissajous starts at z = 0
    with pytest.raises(ValueError, match=r"0.00 m above the take-off ground at t = ") as e:
        check(p, dt=0.02, ground_z=0.0, airborne=air)
    t = float(str(e.value).split("at t = ")[1].split(" s")[0])
    assert air[0] <= t < air[0] + 0.02 + 1e-9  # the first sample of the hold at the mission's start
    p, air = _plan("hover", z0=-50.0)
    with pytest.raises(ValueError, match="above the take-off ground"):
        check(p, dt=0.02, ground_z=0.0, airborne=air)


def test_speed_acceleration_and_tilt_limits():
    p, air = _plan("lissajous", z_levels=(2.0, 6.0, 10.0))
    with pytest.raises(ValueError, match="speed .* exceeds 1 m/s"):
        check(p, dt=0.02, ground_z=0.0, airborne=air, limits=ReferenceLimits(max_speed=1.0))
    with pytest.raises(ValueError, match="acceleration .* exceeds 0.5 m/s"):
        check(p, dt=0.02, ground_z=0.0, airborne=air, limits=ReferenceLimits(max_accel=0.5))
    with pytest.raises(ValueError, match="tilt of .* beyond 2 deg"):
        check(p, dt=0.02, ground_z=0.0, airborne=air,
                        limits=ReferenceLimits(max_tilt=math.radians(2.0), max_accel=100.0))


def test_bad_limits_and_bounded_work():
    with pytest.raises(ValueError, match="max_tilt"):
        ReferenceLimits(max_tilt=2.0)
    p, air = _plan("hover")
    with pytest.raises(ValueError, match="longer than 10 samples"):
        check(p, dt=0.02, ground_z=0.0, airborne=air, max_samples=10)


def test_the_touchdown_leg_presses_below_the_ground_only_where_allowed():
    p, air = _plan("hover")
    t0 = p.leg_start("touchdown")
    assert p.flat(t0).p[2] == pytest.approx(0.5) and p.flat(p.duration).p[2] == pytest.approx(-0.5)
    check(p, dt=0.02, ground_z=0.0, airborne=air)
    with pytest.raises(ValueError, match="never below the ground") as e:  # not pressing there: refused
        check_reference(p, dt=0.02, ground_z=0.0, airborne=air)
    assert float(str(e.value).split("at t = ")[1].split(" s")[0]) > t0
    with pytest.raises(ValueError, match="never below the ground"):  # deeper than PRESS_DEPTH
        check_reference(p, dt=0.02, ground_z=0.6, airborne=None, pressing=(t0, p.duration))
