import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gs_core.model import C_OUT, T_yaw, f, hover_equilibrium, jacobians, linearise_hover, rk4_step
from gs_core.params import Params

P = Params()


def test_hover_is_an_equilibrium_with_the_consistent_gravity_term():
    x_ss, u_ss = hover_equilibrium(np.array([1.0, -2.0, 3.0, 0.7]), P)
    assert np.array_equal(u_ss, [P.g, 0, 0, 0])  # (4.7)
    assert np.array_equal(C_OUT @ x_ss, [1.0, -2.0, 3.0, 0.7])
    assert np.allclose(f(x_ss, u_ss, P), 0.0, atol=1e-15)
    # without thrust the vehicle falls at g
    assert f(x_ss, np.zeros(4), P)[8] == pytest.approx(-P.g)


def test_positive_pitch_accelerates_east_and_positive_roll_south_at_yaw_zero():
    x = np.zeros(12)
    x[3] = 0.1  # theta
    assert f(x, np.array([P.g, 0, 0, 0]), P)[6] > 0
    x[3], x[4] = 0.0, 0.1  # phi
    assert f(x, np.array([P.g, 0, 0, 0]), P)[7] < 0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1.2, 1.2), min_size=12, max_size=12),
       st.lists(st.floats(-5, 20), min_size=4, max_size=4))
def test_analytic_jacobian_matches_finite_differences(xs, us):
    x, u = np.array(xs), np.array(us)
    A, B = jacobians(x, u, P)
    h = 1e-6
    A_fd = np.column_stack([(f(x + h * e, u, P) - f(x - h * e, u, P)) / (2 * h) for e in np.eye(12)])
    B_fd = np.column_stack([(f(x, u + h * e, P) - f(x, u - h * e, P)) / (2 * h) for e in np.eye(4)])
    assert np.allclose(A, A_fd, atol=1e-6)
    assert np.allclose(B, B_fd, atol=1e-6)


@pytest.mark.parametrize("psi", [0.0, 0.4, -2.0, 7.5])
def test_hover_linearisation_is_4_9_and_4_10(psi):
    A, B = linearise_hover(psi, P)
    c, s, g = math.cos(psi), math.sin(psi), P.g
    Psi = np.zeros((6, 6))
    Psi[0, 3], Psi[0, 4] = g * c, g * s
    Psi[1, 3], Psi[1, 4] = g * s, -g * c
    expect = np.block([[np.zeros((6, 6)), np.eye(6)], [Psi, -np.diag(P.drag)]])
    assert np.allclose(A, expect, atol=1e-14)
    assert np.array_equal(B, np.vstack([np.zeros((8, 4)), np.eye(4)]))


@pytest.mark.parametrize("psi", [0.3, 1.9, -4.0])
def test_yaw_dependence_is_a_frame_rotation(psi):
    A0, B = linearise_hover(0.0, P)
    A, _ = linearise_hover(psi, P)
    T = T_yaw(psi)
    assert np.allclose(A, np.linalg.inv(T) @ A0 @ T, atol=1e-12)
    assert np.allclose(T @ B, B)


def test_rk4_step_matches_a_fine_euler_integration():
    x = np.zeros(12)
    x[3], x[4], x[6] = 0.1, -0.05, 1.0
    u = np.array([10.0, 0.5, -0.3, 0.2])
    h = 0.01
    xe = x.copy()
    for _ in range(10000):
        xe = xe + (h / 10000) * f(xe, u, P)
    assert np.allclose(rk4_step(x, u, P, h), xe, atol=1e-7)


def test_rk4_step_with_disturbance():
    x, u = hover_equilibrium(np.array([0, 0, 1.0, 0]), P)
    w = np.array([0.5, 0.0, 0.0])
    x1 = rk4_step(x, u, P, 0.1, w)
    assert x1[6] == pytest.approx(0.5 * 0.1, rel=1e-3) and x1[0] > 0


def test_T_yaw_shapes():
    assert T_yaw(0.3, 16).shape == (16, 16)
    with pytest.raises(ValueError):
        T_yaw(0.3, 13)


def test_named_state_indices_follow_the_model():
    """IX ... IPSID name the state of (4.4): each rate index is the derivative of its
    coordinate, the input u2, u3, u4 drives theta, phi, psi, and C_OUT picks (x, y, z, psi)."""
    from gs_core.model import (C_OUT, IPHI, IPHID, IPOS, IPSI, IPSID, ITHETA, ITHETAD, IVEL, IVX,
                               IVY, IVZ, IX, IY, IZ, NX, f)
    from gs_core.params import Params

    p = Params()
    rng = np.random.default_rng(3)
    x = rng.normal(size=NX) * 0.1
    xd = f(x, np.array([p.g, 0.0, 0.0, 0.0]), p)
    for coord, rate in ((IX, IVX), (IY, IVY), (IZ, IVZ), (ITHETA, ITHETAD), (IPHI, IPHID),
                        (IPSI, IPSID)):
        assert xd[coord] == x[rate]
    for j, idx in enumerate((ITHETAD, IPHID, IPSID), start=1):  # u2, u3, u4 -> pitch, roll, yaw
        u = np.array([p.g, 0.0, 0.0, 0.0])
        u[j] = 1.0
        assert f(x, u, p)[idx] - xd[idx] == pytest.approx(1.0)
    assert [int(np.argmax(row)) for row in C_OUT] == [IX, IY, IZ, IPSI]
    assert list(range(NX)[IPOS]) == [IX, IY, IZ] and list(range(NX)[IVEL]) == [IVX, IVY, IVZ]
