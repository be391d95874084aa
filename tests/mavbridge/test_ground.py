"""mavbridge.ground: the ground carries a vehicle pressed with little thrust that does not fall."""
from __future__ import annotations

import pytest

from mavbridge.ground import GROUND_CARRY_S, LowThrustCarry

G = 9.80665
DT = 0.01


def _run(vz_of_t, u1: float, pressing: bool = True, seconds: float = 1.0) -> float | None:
    """The first time (s) the rule says carried, or None."""
    c = LowThrustCarry(G)
    for k in range(int(round(seconds / DT)) + 1):
        t = k * DT
        if c.update(t, vz_of_t(t), u1, pressing):
            return t
    return None


def test_a_vehicle_on_the_ground_whose_estimate_drifts_up_is_carried():
    # PX4 SIH after the Lissajous: 0.3 g of thrust, the EKF's vertical speed 0.2 m/s up
    t = _run(lambda t: 0.2, 0.3 * G)
    assert t == pytest.approx(GROUND_CARRY_S, abs=DT)


def test_a_vehicle_in_the_air_at_low_thrust_falls_and_is_not_carried():
    # at 0.3 g it accelerates down at 0.7 g: the descent speed grows by 3.4 m/s in 0.5 s
    assert _run(lambda t: -0.3 - 0.7 * G * t, 0.3 * G) is None


def test_only_with_little_thrust_and_while_pressed():
    assert _run(lambda t: 0.0, 0.6 * G) is None            # thrust above 0.5 g
    assert _run(lambda t: 0.0, 0.3 * G, pressing=False) is None


def test_a_thrust_back_above_the_limit_starts_the_wait_again():
    c = LowThrustCarry(G)
    assert not c.update(0.0, 0.0, 0.3 * G, True)
    assert not c.update(0.4, 0.0, 0.3 * G, True)
    assert not c.update(0.45, 0.0, 0.9 * G, True)           # the core asked for thrust again
    assert not c.update(0.5, 0.0, 0.3 * G, True)
    assert not c.update(0.9, 0.0, 0.3 * G, True)
    assert c.update(1.0, 0.0, 0.3 * G, True)


def test_bad_gravity_is_refused():
    with pytest.raises(ValueError, match="g must be > 0"):
        LowThrustCarry(0.0)
