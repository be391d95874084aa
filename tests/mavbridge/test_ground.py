"""mavbridge.ground: the ground carries a vehicle given less thrust than it hovers with that does
not fall."""
from __future__ import annotations

import numpy as np
import pytest

from mavbridge.ground import (GROUND_MIN_S, GROUND_SHORTFALL_MPS, GROUND_WINDOW_S, HOVER_MAX_G,
                              ThrustShortfall)

G = 9.80665
DT = 0.01


def _run(vz_of_t, u1_of_t, armed_at: float = 0.0, seconds: float = 4.0, hover: float = G,
         rule: ThrustShortfall | None = None) -> float | None:
    """Hover at ``hover`` for 3 s (the average settles), then from time 0: the first time (s)
    the rule says carried, or None. Armed from ``armed_at`` on."""
    c = rule or ThrustShortfall(G)
    for k in range(300):
        assert not c.update(-3.0 + k * DT, 0.0, hover, armed=False)
    for k in range(int(round(seconds / DT)) + 1):
        t = k * DT
        if c.update(t, vz_of_t(t), u1_of_t(t), armed=t >= armed_at):
            return t
    return None


def test_a_vehicle_on_the_ground_whose_estimate_drifts_up_is_carried():
    # PX4 SIH after the Lissajous: 0.3 g of thrust, the EKF's vertical speed 0.2 m/s up
    t = _run(lambda t: 0.2, lambda t: 0.3 * G)
    # 0.7 g of shortfall reaches GROUND_SHORTFALL_MPS after 0.36 s; the window is at least 0.5 s
    assert t == pytest.approx(GROUND_MIN_S, abs=DT)


def test_an_estimate_sinking_with_the_reference_at_a_moderate_thrust_is_carried():
    # PX4 SIH after the helix' descent: the EKF height falls on at 0.25 m/s while the vehicle
    # stands on the ground; the thrust sinks from hover to 0.7 g in 2 s
    def u1(t):
        return G * (1.0 - 0.15 * min(t / 2.0, 2.0))

    t = _run(lambda t: -0.25, u1)
    assert t is not None
    # by then the shortfall over the window reached the threshold: a hand integration
    ts = np.arange(0.0, t + DT / 2, DT)
    shortfall = np.sum([(G - u1(s)) * DT for s in ts if s > t - GROUND_WINDOW_S])
    assert shortfall == pytest.approx(GROUND_SHORTFALL_MPS, abs=0.05)


def test_a_vehicle_in_the_air_given_less_thrust_falls_and_is_not_carried():
    # at 0.3 g it accelerates down at 0.7 g; at 0.8 g at 0.2 g
    assert _run(lambda t: -0.3 - 0.7 * G * t, lambda t: 0.3 * G) is None
    assert _run(lambda t: -0.3 - 0.2 * G * t, lambda t: 0.8 * G, seconds=8.0) is None


def test_the_shortfall_is_measured_from_the_thrust_it_hovered_with_not_from_g():
    # a thrust map 15 % off: the vehicle hovers with 0.85 g commanded and holds it; from g it
    # would look like 0.15 g of shortfall carried by the ground (3.7 m/s in 2.5 s)
    assert _run(lambda t: 0.0, lambda t: 0.85 * G, hover=0.85 * G, seconds=10.0) is None
    # and the same vehicle on the ground at 0.5 g is carried
    assert _run(lambda t: 0.0, lambda t: 0.5 * G, hover=0.85 * G) is not None


def test_a_transient_above_hover_cannot_make_a_shortfall():
    c = ThrustShortfall(G)
    for k in range(200):   # 2 s climbing at 2 g just before the rule is armed
        c.update(k * DT, 1.0, 2.0 * G, armed=False)
    assert c.hover == pytest.approx(HOVER_MAX_G * G)
    # then hovering in the air at g: the bound keeps the fake shortfall over the window below
    # the threshold
    assert (HOVER_MAX_G - 1.0) * G * GROUND_WINDOW_S < GROUND_SHORTFALL_MPS
    assert not any(c.update(2.0 + k * DT, 0.0, G, armed=True) for k in range(1000))


def test_only_while_armed():
    assert _run(lambda t: 0.0, lambda t: 0.3 * G, armed_at=99.0) is None
    # arming late starts the window late
    t = _run(lambda t: 0.0, lambda t: G if t < 1.0 else 0.3 * G, armed_at=1.0)
    assert t == pytest.approx(1.0 + GROUND_MIN_S, abs=DT)


def test_a_thrust_back_up_starts_over():
    c = ThrustShortfall(G)
    assert not c.update(0.0, 0.0, 0.3 * G, True)
    assert not c.update(0.3, 0.0, 0.3 * G, True)
    assert not c.update(0.4, 0.0, 1.2 * G, True)    # the core asked for thrust again: -0.02 m/s
    assert not c.update(0.5, 0.0, None, True)       # thrust not known: the window restarts
    assert not c.update(0.9, 0.0, 0.3 * G, True)
    assert not c.update(1.3, 0.0, 0.3 * G, True)
    assert c.update(1.4, 0.0, 0.3 * G, True)


def test_bad_gravity_is_refused():
    with pytest.raises(ValueError, match="g must be > 0"):
        ThrustShortfall(0.0)
