"""The profile model (gs_core.profile_model) and its design: equilibrium, linearisation,
rotation law, the delayed closed loop with the predictor, the observer with roll and pitch,
and tables that record the model."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gs_core.config import Config
from gs_core.design import (build_table, closed_loop, delay_margin, design_point, discretise,
                            spectral_radius)
from gs_core.model import NX, T_yaw
from gs_core.params import Params
from gs_core.profile_model import C_MEAS, ProfileModel, _f_profile, delay_steps, effective_params
from gs_core.table import GainTable
from gs_core.vehicle_profile import AxisResponse, VehicleProfile

DT = 0.01


def profile(delay=0.2, drag=0.0, thrust_delay=0.0):
    return VehicleProfile(name="test", hover_thrust=0.4, drag=drag, thrust_delay=thrust_delay,
                          roll=AxisResponse(8.0, 0.9, delay), pitch=AxisResponse(7.0, 0.8, delay),
                          yaw=AxisResponse(5.0, 1.0, delay))


@pytest.fixture(scope="module")
def table():
    return build_table(Config(), profile=profile())[0]


@pytest.mark.parametrize("psi", [-7.0, -1.0, 0.0, 0.4, 2.5, 13.0])
def test_hover_at_any_yaw_is_an_equilibrium_with_u_ss(psi):
    m = ProfileModel(Params(), profile(drag=0.3), DT)
    x = np.zeros(NX)
    x[:3] = (1.0, -2.0, 3.0)
    x[5] = psi
    xdot = _f_profile(x.tolist(), m.u_ss(psi), m.params, m.coef, None)
    assert np.allclose(xdot, 0.0, atol=1e-12)
    # and one RK4 step stays there
    assert np.allclose(m.rk4_step(x, np.array(m.u_ss(psi)), DT), x, atol=1e-12)


def test_linearisation_matches_finite_differences_of_the_nonlinear_model():
    m = ProfileModel(Params(), profile(drag=0.2), DT)
    psi = 0.7
    A, B = m.linearise(psi)
    x0 = np.zeros(NX)
    x0[5] = psi
    u0 = np.array(m.u_ss(psi))
    eps = 1e-6

    def f(x, u):
        return np.array(_f_profile(x.tolist(), u.tolist(), m.params, m.coef, None))

    A_fd = np.column_stack([(f(x0 + eps * e, u0) - f(x0 - eps * e, u0)) / (2 * eps)
                            for e in np.eye(NX)])
    B_fd = np.column_stack([(f(x0, u0 + eps * e) - f(x0, u0 - eps * e)) / (2 * eps)
                            for e in np.eye(4)])
    assert np.allclose(A, A_fd, atol=1e-6)
    assert np.allclose(B, B_fd, atol=1e-6)
    # the profile's drag is in the translational rows
    assert A[6, 6] == pytest.approx(-(Params().k1 / Params().m + 0.2))


@pytest.mark.parametrize("psi", [0.3, 1.9, 4.0])
def test_rotation_law_holds_for_the_profile_model(psi):
    m = ProfileModel(Params(), profile(drag=0.1), DT)
    A0, B0 = m.linearise(0.0)
    A, B = m.linearise(psi)
    T = T_yaw(psi)
    assert np.allclose(A, np.linalg.inv(T) @ A0 @ T, atol=1e-12)
    assert np.allclose(B, np.linalg.inv(T) @ B0, atol=1e-12)


def test_every_sector_gain_is_the_rotated_base_design(table):
    # K is designed independently per sector: K(psi) = K(0) T(psi) carries over
    assert table.meta["yaw_symmetric"]
    for k, psi in enumerate(table.psi_star):
        assert np.allclose(table.K[k], table.K_fixed @ T_yaw(float(psi), 16), atol=1e-7, rtol=0)


def test_observer_error_dynamics_are_stable_in_every_sector(table):
    # independent of how L was built: (I - L C) Ad from the model's own discretisation
    m = table.model
    assert table.L.shape == (table.n_sectors, NX, 6)
    for k, psi in enumerate(table.psi_star):
        A, B = m.linearise(float(psi))
        Ad, _ = discretise(A, B, DT)
        rho = spectral_radius((np.eye(NX) - table.L[k] @ C_MEAS) @ Ad)
        assert rho < 1.0


def test_delayed_closed_loop_with_the_predictor_has_the_delay_free_poles(table):
    # P control with a perfect predictor: the spectrum is that of the delay-free loop plus
    # 4 n_delay poles at 0 (with PI the integrator of the measured output sees the delay; that
    # loop is checked for stability below)
    cfg = Config().replace(design={"control": "p"})
    pd = design_point(float(table.psi_star[2]), cfg, profile())
    assert pd.n_delay == 20
    M0 = closed_loop(pd.Ad, pd.Bd, pd.K, pd.L, DT, C=C_MEAS)
    Md = closed_loop(pd.Ad, pd.Bd, pd.K, pd.L, DT, C=C_MEAS, n_delay=20)
    assert Md.shape == (M0.shape[0] + 4 * 20,) * 2
    z0 = np.linalg.eigvals(M0)
    zd = np.linalg.eigvals(Md)
    # the nilpotent delay chain's zero poles come out numerically as a ring of radius
    # ~ eps^(1 / chain length); the slow poles outside it are the delay-free loop's
    slow0 = z0[np.abs(z0) > 0.8]
    slowd = zd[np.abs(zd) > 0.8]
    assert len(slow0) == len(slowd) > 0
    for z in slow0:
        assert np.min(np.abs(slowd - z)) < 1e-6
    assert spectral_radius(Md) < 1.0
    pd = design_point(float(table.psi_star[2]), Config(), profile())  # PI
    assert spectral_radius(closed_loop(pd.Ad, pd.Bd, pd.K, pd.L, DT, C=C_MEAS, n_delay=20)) < 1.0
    # neglecting the delay (no predictor) with these gains is unstable under state feedback
    # (with the slow observer it is barely stable at 0.2 s, docs/design.md)
    assert spectral_radius(closed_loop(pd.Ad, pd.Bd, pd.K, None, DT, n_delay=20,
                                       n_predict=0)) > 1.0


def test_table_reports_delayed_stability_and_delay_margins(table):
    m = table.meta
    assert m["model"]["kind"] == "profile"
    assert m["model"]["delay_steps"] == [0, 20, 20, 20]
    assert m["margins"]["rho_output_max"] < 1.0 and m["margins"]["rho_state_max"] < 1.0
    dm = m["model"]["delay_margin"]["output"]
    assert dm["longer"] >= 0.1 and dm["shorter"] >= 0.1
    assert 0 < table.delta_crit["output"] <= math.pi


def test_delay_margin_finds_the_mismatch_that_destabilises():
    pd = design_point(0.0, Config(), profile())
    dm = delay_margin(pd, Config(), "output", max_extra=60)
    n_bad = 20 + round(dm["longer"] / DT) + 1
    assert spectral_radius(closed_loop(pd.Ad, pd.Bd, pd.K, pd.L, DT, C=C_MEAS, n_delay=n_bad,
                                       n_predict=20)) >= 1.0


def test_profile_table_roundtrips_with_its_model(table, tmp_path):
    path = tmp_path / "p.npz"
    table.save(path)
    t2 = GainTable.load(path)
    assert t2.model_kind == "profile"
    assert t2.profile == profile()
    assert t2.model.delay_steps == (0, 20, 20, 20)
    assert np.array_equal(t2.L, table.L)


def test_table_refuses_an_observer_gain_of_the_wrong_model(table):
    meta = dict(table.meta)
    meta.pop("model")  # now claims to be a thesis table with (12, 6) gains
    with pytest.raises(ValueError, match=r"L must have shape \(12, 12, 4\)"):
        GainTable(table.psi_star, table.K, table.L, table.K_fixed, table.L_fixed, meta=meta)
    with pytest.raises(ValueError, match="unknown model kind"):
        GainTable(table.psi_star, table.K, table.L, table.K_fixed, table.L_fixed,
                  meta={**table.meta, "model": {"kind": "magic"}})


def test_delay_steps_and_effective_params():
    p = profile(delay=0.155, thrust_delay=0.03)
    assert delay_steps(p, DT) == (3, 16, 16, 16)  # nearest step: at most dt / 2 off
    e = effective_params(Params(), profile(drag=0.5))
    assert e.drag[0] == pytest.approx(Params().drag[0] + 0.5)
    assert e.drag[3:] == Params().drag[3:]
    with pytest.raises(ValueError, match="dt"):
        delay_steps(p, 0.0)


def test_thesis_model_tables_are_unchanged_by_default():
    t, _ = build_table(Config(), 2 * math.pi / 4)
    assert t.model_kind == "thesis" and "model" not in t.meta and t.L.shape == (4, NX, 4)


def test_the_quadratic_drag_leaves_the_linearisation_and_the_gains_unchanged():
    """Dq w o |w| and its slope 2 Dq |w| vanish at v = 0: A(psi*), B and so every gain are those
    of the linear profile, bit for bit; the design model's nonlinear rows carry the term."""
    import dataclasses

    lin = profile(drag=0.24)
    quad = dataclasses.replace(lin, drag_quadratic=0.033)
    m0, m1 = ProfileModel(Params(), lin, DT), ProfileModel(Params(), quad, DT)
    assert m0.drag_quadratic == 0.0 and m1.drag_quadratic == 0.033
    for psi in (0.0, 0.9, -2.2):
        a0, b0 = m0.linearise(psi)
        a1, b1 = m1.linearise(psi)
        assert np.array_equal(a0, a1) and np.array_equal(b0, b1)
    t0 = build_table(Config(), 2 * math.pi / 4, profile=lin)[0]
    t1 = build_table(Config(), 2 * math.pi / 4, profile=quad)[0]
    assert np.array_equal(t0.K, t1.K) and np.array_equal(t0.L, t1.L)
    assert t1.profile.drag_quadratic == 0.033  # recorded in the table's metadata
    assert "drag_quadratic" not in t0.meta["model"]["profile"]
    # moving at 3 m/s forward in the yaw frame (psi = 0.9): decelerates by 0.033 * 9 more,
    # along the velocity; the vertical drag likewise
    x = np.zeros(NX)
    x[5] = 0.9
    x[6:9] = (3 * math.cos(0.9), 3 * math.sin(0.9), -1.0)
    u = m0.u_ss(0.9)
    f0 = np.array(_f_profile(x.tolist(), u, m0.params, m0.coef, None))
    f1 = np.array(_f_profile(x.tolist(), u, m1.params, m1.coef, None, 0.033))
    np.testing.assert_allclose(f1[6:9] - f0[6:9],
                               [-0.033 * 9 * math.cos(0.9), -0.033 * 9 * math.sin(0.9), 0.033],
                               rtol=1e-12)
    assert np.array_equal(f0[:6], f1[:6]) and np.array_equal(f0[9:], f1[9:])
    # one RK4 step: the step with Dq = 0 is the linear profile's, bit for bit
    z = dataclasses.replace(lin, drag_quadratic=0.0)
    assert ProfileModel(Params(), z, DT).step_lists(x.tolist(), u, DT) == m0.step_lists(x.tolist(), u, DT)
    assert m1.step_lists(x.tolist(), u, DT) != m0.step_lists(x.tolist(), u, DT)
