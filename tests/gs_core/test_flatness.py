"""The flatness feedforward with a vehicle profile's quadratic drag (gs_core.flatness)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gs_core.flatness import FlatSample, full_reference
from gs_core.model import f
from gs_core.params import Params
from gs_core.profile_model import quadratic_drag
from gs_core.reference import make_scenario

P = Params()
H = 1e-4
DQ = 0.05


def _fd(fun, t):
    g = [np.asarray(fun(t + k * H)) for k in (-2, -1, 1, 2)]
    return (g[0] - 8 * g[1] + 8 * g[2] - g[3]) / (12 * H)


def _times(tr, n=41):
    return np.linspace(0.05, tr.duration - 0.05, n)


# the circle at 10 s (3.1 m/s, tangent yaw), the circle with fixed yaw (the yaw-frame velocity
# turns through every sign), the helix (vertical speed, yaw turning) and the Lissajous curve
CASES = [("circle-tangent", {"period": 10.0}), ("circle", {"period": 10.0}), ("helix", {}),
         ("lissajous", {})]


@pytest.mark.parametrize("name, kw", CASES, ids=[c[0] for c in CASES])
def test_the_quadratic_drag_feedforward_solves_the_model_and_its_rates_are_derivatives(name, kw):
    """x_ref's rates are the finite-difference derivatives of x_ref (so the analytic b', b'' of
    the quadratic term, 2 |w| w' and 2 (|w| w'' + sign(w) w'^2), are right), and (x_ref, u_ref)
    solves (4.4) plus the quadratic drag exactly in the translational rows."""
    tr = make_scenario(name, **kw)
    d4, d5, d6 = P.drag[3:]
    worst_extra = 0.0
    for t in _times(tr):
        s = tr.flat(t)
        c, si = math.cos(s.psi), math.sin(s.psi)
        w = (c * s.v[0] + si * s.v[1], -si * s.v[0] + c * s.v[1], s.v[2])
        if any(0.0 < abs(x) < 1e-3 for x in w):
            continue  # w |w|'' jumps where w crosses 0: no finite difference across it
        full = tr.full(t, P, DQ)
        x, u = full[:12], full[12:]
        dx = _fd(lambda tt: tr.full(tt, P, DQ)[:12], t)
        xdot = f(x, u, P)
        q = quadratic_drag(DQ, x[6], x[7], x[8], math.cos(x[5]), math.sin(x[5]))
        xdot[6:9] += q
        scale = 1.0 + np.abs(xdot).max()
        np.testing.assert_allclose(xdot, dx, atol=1e-6 * scale, rtol=0, err_msg=f"{name} t={t}")
        np.testing.assert_allclose(xdot[6:9], tr.flat(t).a, atol=1e-9 * scale, rtol=0)
        assert u[1:] == pytest.approx(
            [dx[9] + d4 * x[9], dx[10] + d5 * x[10], dx[11] + d6 * x[11]], abs=1e-6 * scale)
        worst_extra = max(worst_extra, float(np.linalg.norm(q)))
    assert worst_extra > 0.1  # the term is not negligible on these curves


def test_the_quadratic_term_is_the_yaw_frame_drag_along_the_track():
    """On the 10 s circle with tangent yaw the velocity is forward in the yaw frame: the extra
    specific thrust is DQ v^2 along the track (v = 2 pi 5 / 10), so the pitch grows by it."""
    tr = make_scenario("circle-tangent", period=10.0)
    s = tr.flat(5.0)
    v = float(np.linalg.norm(s.v))
    assert v == pytest.approx(math.pi, rel=1e-6)
    a, b = full_reference(s, P), full_reference(s, P, DQ)
    # forward specific thrust u1 sin(theta) cos(phi) grows by DQ v^2
    fwd = lambda r: r[12] * math.sin(r[3]) * math.cos(r[4])  # noqa: E731
    assert fwd(b) - fwd(a) == pytest.approx(DQ * v * v, rel=1e-9)


def test_zero_quadratic_drag_is_bit_for_bit_the_linear_feedforward():
    for name, kw in CASES:
        tr = make_scenario(name, **kw)
        for t in _times(tr, 13):
            s = tr.flat(t)
            ref = full_reference(s, P)
            assert np.array_equal(full_reference(s, P, 0.0), ref)
            assert np.array_equal(tr.full(t, P, 0.0), ref)


def test_a_sample_at_rest_is_the_hover_reference_with_any_quadratic_drag():
    s = FlatSample(p=(1.0, 2.0, 3.0), v=(0, 0, 0), a=(0, 0, 0), psi=0.7, psi_dot=0.0,
                   psi_ddot=0.0)
    assert np.array_equal(full_reference(s, P, 0.3), full_reference(s, P))
