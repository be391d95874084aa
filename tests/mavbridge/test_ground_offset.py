"""mavbridge.ground_offset: the take-off from the position estimate at the flight's start."""
from __future__ import annotations

import numpy as np
import pytest

from gs_core.flatness import FlatSample
from mavbridge.ground_offset import MAX_GROUND_OFFSET_M, MAX_GROUND_SHIFT_M, GroundOffset


def test_held_through_the_spool_gone_after_the_take_off():
    g = GroundOffset(0.12, 2.0, 5.0)
    assert g(0.0) == g(2.0) == 0.12
    assert g(5.0) == g(30.0) == 0.0
    assert g(3.5) == pytest.approx(0.06)            # half way, by symmetry of the quintic
    ts = np.linspace(2.0, 5.0, 301)
    z = np.array([g(t) for t in ts])
    assert np.all(np.diff(z) <= 0)                  # monotonic: no overshoot below the plan


def test_derivatives_are_those_of_the_offset():
    g = GroundOffset(-0.3, 1.0, 4.0)
    h = 1e-5
    for t in (1.2, 2.0, 2.5, 3.1, 3.9):
        d = g.derivatives(t)
        for k in range(4):
            num = (g.derivatives(t + h)[k] - g.derivatives(t - h)[k]) / (2 * h)
            assert d[k + 1] == pytest.approx(num, rel=1e-5, abs=1e-8), (t, k)
    # velocity and acceleration are continuous at both ends of the fade
    for t in (1.0, 4.0):
        for k in (1, 2):
            assert abs(g.derivatives(t - 1e-9)[k] - g.derivatives(t + 1e-9)[k]) < 1e-6


def test_apply_moves_only_the_height_and_its_derivatives():
    g = GroundOffset(0.2, 0.0, 2.0)
    s = FlatSample(p=(1.0, 2.0, 0.5), v=(0.1, 0.2, 0.3), a=(0.0, 0.0, 0.1), psi=0.4, psi_dot=0.0,
                   psi_ddot=0.0)
    out = g.apply(s, 0.7)
    d = g.derivatives(0.7)
    assert np.array_equal(out.p[:2], s.p[:2]) and np.array_equal(out.v[:2], s.v[:2])
    assert out.p[2] == s.p[2] + d[0] and out.v[2] == s.v[2] + d[1] and out.a[2] == s.a[2] + d[2]
    assert out.jerk[2] == d[3] and out.snap[2] == d[4] and out.psi == s.psi
    assert g.apply(s, 2.5) is s                     # past the fade: the plan as checked


def test_a_large_or_bad_offset_is_refused():
    with pytest.raises(ValueError, match=r"moved \+0\.60 m .*\(at most 0\.5 m\)"):
        GroundOffset(MAX_GROUND_OFFSET_M + 0.1, 2.0, 4.0)
    with pytest.raises(ValueError, match="moved"):
        GroundOffset(float("nan"), 2.0, 4.0)
    with pytest.raises(ValueError, match="t_fade < t_end"):
        GroundOffset(0.1, 3.0, 3.0)
    with pytest.raises(ValueError, match="t_fade < t_end"):
        GroundOffset(0.1, -1.0, 3.0)


def test_the_horizontal_offset_fades_with_the_height_offset():
    g = GroundOffset(0.1, 1.0, 3.0, dxy=(0.08, -0.05))
    s = FlatSample(p=(1.0, 2.0, 0.5), v=(0.1, 0.2, 0.3), a=(0.0, 0.0, 0.1), psi=0.4, psi_dot=0.0,
                   psi_ddot=0.0)
    for t in (0.5, 1.7, 2.2, 2.9):
        f, out = g.fade(t), g.apply(s, t)
        assert out.p == pytest.approx((1.0 + 0.08 * f[0], 2.0 - 0.05 * f[0], 0.5 + 0.1 * f[0]), abs=1e-15)
        assert out.v == pytest.approx((0.1 + 0.08 * f[1], 0.2 - 0.05 * f[1], 0.3 + 0.1 * f[1]), abs=1e-15)
        assert out.snap == pytest.approx((0.08 * f[4], -0.05 * f[4], 0.1 * f[4]), abs=1e-12)
    assert g.apply(s, 0.0).p == pytest.approx((1.08, 1.95, 0.6))       # held through the spool
    assert g.apply(s, 3.0) is s
    with pytest.raises(ValueError, match=r"moved \(\+0\.80, \+0\.80\) m .*\(at most 1 m\)"):
        GroundOffset(0.0, 1.0, 3.0, dxy=(0.8, 0.8))
    assert MAX_GROUND_SHIFT_M == 1.0
    for bad in ((float("inf"), 0.0), (0.1,), "ab"):
        with pytest.raises(ValueError, match="dxy|moved"):
            GroundOffset(0.0, 1.0, 3.0, dxy=bad)
