import math

import numpy as np
import pytest

from gs_core.config import Config
from gs_core.design import (PLACE_TOL, build_table, closed_loop, critical_yaw_deviation, design_point,
                            discretise, spectral_radius, structural_checks)
from gs_core.model import C_OUT, T_yaw, linearise_hover, rk4_step
from gs_core.params import Params


@pytest.mark.parametrize("psi", np.linspace(-7, 13, 23))
def test_controllable_observable_and_rank_condition_at_many_yaws(psi):
    r = structural_checks(float(psi), Config())
    assert (r["ctrb"], r["obsv"], r["ctrb_d"], r["obsv_d"]) == (12, 12, 12, 12)
    assert (r["rank_2_17"], r["ctrb_pi"], r["ctrb_pi_d"]) == (16, 16, 16)


def _T_out(psi):
    c, s = math.cos(psi), math.sin(psi)
    Ty = np.eye(4)
    Ty[:2, :2] = [[c, s], [-s, c]]
    return Ty


@pytest.mark.parametrize("control, observer", [("p", "place"), ("pi", "kalman")])
def test_every_sector_gain_is_the_rotated_base_design(control, observer):
    # K is designed independently per sector; the Kalman gain too (placement is transported)
    table, _ = build_table(Config().replace(design={"control": control}, observer={"method": observer}))
    nx = table.K.shape[2]
    assert table.meta["yaw_symmetric"]
    for k, psi in enumerate(table.psi_star):
        T = T_yaw(float(psi), nx)
        assert np.allclose(table.K[k], table.K_fixed @ T, atol=1e-8, rtol=0)
        L_rot = np.linalg.inv(T_yaw(float(psi))) @ table.L_fixed @ _T_out(float(psi))
        assert np.allclose(table.L[k], L_rot, atol=1e-8, rtol=0)


def test_asymmetric_drag_breaks_the_rotation_and_the_table_says_so():
    cfg = Config(params=Params(k2=0.5))
    table, _ = build_table(cfg, 2 * math.pi / 4)
    assert not table.meta["yaw_symmetric"]
    assert not np.allclose(table.K[1], table.K_fixed @ T_yaw(float(table.psi_star[1]), 16), atol=1e-6)


@pytest.mark.parametrize("control", ["p", "pi"])
def test_every_sector_closed_loop_is_stable_continuous_and_discrete(control):
    table, reports = build_table(Config().replace(design={"control": control}))
    assert len(reports) == 12
    for r in reports:
        assert r.abscissa_cont < 0
        assert r.rho_state < 1 and r.rho_output < 1 and r.rho_observer < 1
    assert table.meta["margins"]["rho_output_max"] < 1


def test_sector_centres_follow_6_1(table_pi):
    assert table_pi.n_sectors == 12
    assert np.allclose(table_pi.psi_star, (np.arange(1, 13) - 0.5) * math.pi / 6)


def test_psi_tol_must_divide_the_circle():
    with pytest.raises(ValueError, match="does not divide 2 pi"):
        build_table(Config(), 0.5)
    t, _ = build_table(Config(), 0.5236)  # snapped to pi/6
    assert t.n_sectors == 12 and t.sector_width == pytest.approx(math.pi / 6, abs=1e-15)


def test_critical_yaw_deviation_matches_the_measured_values():
    # docs/design.md §Measured before the design: ~0.69 rad for P with Q weights 10, R = 0.001 I; ~0.45 rad for PI with R = I
    cfg_p = Config().replace(design={"control": "p"})
    d_p = critical_yaw_deviation(design_point(0.0, cfg_p), cfg_p, "state")
    assert 0.6 < d_p < 0.75
    cfg_pi = Config().replace(design={"control": "pi", "wu": (1.0,) * 4})
    d_pi = critical_yaw_deviation(design_point(0.0, cfg_pi), cfg_pi, "state")
    assert 0.4 < d_pi < 0.5
    # and it is a real boundary: just beyond it the frozen loop is unstable
    pd = design_point(0.0, cfg_p)
    Ad_in, _ = discretise(*linearise_hover(d_p - 0.01, cfg_p.params), 0.01)
    Ad_out, _ = discretise(*linearise_hover(d_p + 0.01, cfg_p.params), 0.01)
    assert spectral_radius(closed_loop(Ad_in, pd.Bd, pd.K, None, 0.01)) < 1
    assert spectral_radius(closed_loop(Ad_out, pd.Bd, pd.K, None, 0.01)) > 1


@pytest.mark.parametrize("method, steps", [("kalman", 3000), ("place", 1000)])
def test_nonlinear_observer_error_converges(method, steps):
    cfg = Config().replace(observer={"method": method})
    pd = design_point(0.0, cfg)
    p = cfg.params
    x = np.zeros(12)
    x[2] = 2.0
    u = np.array([p.g, 0, 0, 0])
    x_hat = x + np.array([0.5, -0.5, 0.5, 0, 0, 0.2, 0, 0, 0, 0, 0, 0])
    e0 = np.linalg.norm(x_hat - x)
    for _ in range(steps):  # at 100 Hz, vehicle hovering open loop
        x_hat = x_hat + pd.L @ (C_OUT @ x - C_OUT @ x_hat)
        x_hat = rk4_step(x_hat, u, p, 0.01)
        x = rk4_step(x, u, p, 0.01)
    assert np.linalg.norm(x_hat - x) < 1e-3 * e0


def test_place_observer_is_factor_faster_than_the_controller():
    cfg = Config().replace(design={"control": "p"}, observer={"method": "place", "factor": 3.0})
    pd = design_point(0.0, cfg)
    z_c = np.linalg.eigvals(pd.Ad - pd.Bd @ pd.K_p)
    z_o = np.linalg.eigvals((np.eye(12) - pd.L @ C_OUT) @ pd.Ad)
    lam_c = np.sort(np.log(np.abs(z_c)))
    lam_o = np.sort(np.log(np.abs(z_o)))
    # |d log z| ~ |dz| / |z|: within gs_core.design.PLACE_TOL (a double pole splits by ~1e-5)
    assert np.allclose(lam_o, 3.0 * lam_c, rtol=0, atol=2 * PLACE_TOL)


# -- an independent check of the observer and the closed loop ------------------------------
# The test above reuses the design's own Ad and K_p, i.e. it rebuilds the target poles the way
# the design does (which checks its placement itself at psi* = 0): for the pole-placement
# observer it is close to a tautology. Below, nothing comes from gs_core.design: A, B are
# finite differences of the model f (4.4), Ad, Bd the matrix exponential, K the discrete
# Riccati solution, and every sector's L (transported from psi* = 0 by the yaw rotation, never
# checked by the design) must place (I - L C) Ad at the designed locations and keep the
# controller + observer loop (current-estimator form) at the union of both pole sets.

def _hover_jacobians_fd(psi: float, p: Params, h: float = 1e-6):
    from gs_core.model import IPSI, f

    x0 = np.zeros(12)
    x0[IPSI] = psi
    u0 = np.array([p.g, 0.0, 0.0, 0.0])
    A = np.column_stack([(f(x0 + h * e, u0, p) - f(x0 - h * e, u0, p)) / (2 * h) for e in np.eye(12)])
    B = np.column_stack([(f(x0, u0 + h * e, p) - f(x0, u0 - h * e, p)) / (2 * h) for e in np.eye(4)])
    return A, B


def _zoh(A, B, dt):
    import scipy.linalg

    n, m = B.shape
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * dt)
    return M[:n, :n], M[:n, n:]


def _dlqr(Ad, Bd, Q, R):
    import scipy.linalg

    P = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
    return np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)


def _same_spectrum(got, want, tol):
    """Every eigenvalue of one set has a partner in the other within tol (both ways)."""
    d = np.abs(np.asarray(got)[:, None] - np.asarray(want)[None, :])
    return max(d.min(axis=1).max(), d.min(axis=0).max()) < tol


@pytest.mark.parametrize("control", ["p", "pi"])
def test_every_sector_observer_and_closed_loop_independently_of_the_design(control, table_p, table_pi):
    table = table_p if control == "p" else table_pi
    cfg = table.config
    assert cfg.observer.method == "place" and cfg.observer.factor == 0.4  # the defaults
    p, dt = table.params, table.dt
    Q = np.diag([10.0, 10.0, 10.0, 1, 1, 10.0, 1, 1, 1, 1, 1, 1])  # (5.1), the thesis' weights
    R = 0.001 * np.eye(4)
    C = np.zeros((4, 12))
    C[[0, 1, 2, 3], [0, 1, 2, 5]] = 1.0  # y = (x, y, z, psi) (4.12)
    for k, psi in enumerate(table.psi_star):
        Ad, Bd = _zoh(*_hover_jacobians_fd(float(psi), p), dt)
        K_p = _dlqr(Ad, Bd, Q, R)
        L = table.L[k]
        # the observer: (I - L C) Ad at 0.4 x the P loop's poles (continuous-time equivalent)
        z_want = np.exp(0.4 * np.log(np.linalg.eigvals(Ad - Bd @ K_p).astype(complex)))
        z_obs = np.linalg.eigvals((np.eye(12) - L @ C) @ Ad)
        assert _same_spectrum(z_obs, z_want, PLACE_TOL), k
        assert np.abs(z_obs).max() < 1.0
        # the controller: the table's K is the LQR gain of this independent model
        if control == "p":
            Aa, Ba, Qa, K = Ad, Bd, Q, K_p
        else:  # sigma[k+1] = sigma[k] + dt (C x[k] - r) (5.2), Q_sigma = w_sigma I (5.4)
            Aa = np.block([[Ad, np.zeros((12, 4))], [dt * C, np.eye(4)]])
            Ba = np.vstack([Bd, np.zeros((4, 4))])
            Qa = np.diag(np.concatenate([np.diag(Q), [1.0] * 4]))
            K = _dlqr(Aa, Ba, Qa, R)
        assert np.allclose(table.K[k], K, rtol=1e-6, atol=1e-6 * np.abs(K).max()), k
        # controller + observer as the core runs it: x^ = x^- + L C (x - x^-), u = -K (x^, sigma),
        # x+ = Ad x + Bd u, x^-+ = Ad x^ + Bd u; state (x, [sigma], x^-)
        n = Aa.shape[0]
        Kx, Ks = table.K[k][:, :12], table.K[k][:, 12:]
        M = np.zeros((n + 12, n + 12))
        x, xm = slice(0, 12), slice(n, n + 12)
        corr_x, corr_m = L @ C, np.eye(12) - L @ C       # x^ = corr_x x + corr_m x^-
        u_x, u_m = -Kx @ corr_x, -Kx @ corr_m            # u = u_x x + u_m x^- + u_s sigma
        M[x, x] = Ad + Bd @ u_x
        M[x, xm] = Bd @ u_m
        M[xm, x] = Ad @ corr_x + Bd @ u_x
        M[xm, xm] = Ad @ corr_m + Bd @ u_m
        if control == "pi":
            s = slice(12, 16)
            M[x, s] = -Bd @ Ks
            M[xm, s] = -Bd @ Ks
            M[s, x] = dt * C  # the integrator integrates the measured output
            M[s, s] = np.eye(4)
        z_loop = np.linalg.eigvals(M)
        z_sep = np.concatenate([np.linalg.eigvals(Aa - Ba @ table.K[k]), z_obs])
        assert _same_spectrum(z_loop, z_sep, 1e-6), k  # separation: (5.5) in discrete time
        assert np.abs(z_loop).max() < 1.0


def test_table_metadata_records_the_design(table_pi):
    m = table_pi.meta
    assert m["design"]["dt"] == 0.01 and m["design"]["control"] == "pi"
    assert m["params"]["m"] == 2.0
    assert set(m["delta_crit"]) == {"state", "output"}
    assert 0 < m["delta_crit"]["output"] <= m["delta_crit"]["state"] + 1e-9
