"""Certified region-of-attraction estimates (gs_core/roa.py): known values, shapes, and the
certificate's own claims checked independently of how it was computed."""
import math

import numpy as np
import pytest

from gs_core import roa
from gs_core.config import Config
from gs_core.model import IPSI, NX, T_yaw


def _controller_follows_loop(table, A, U, init, psi: float, seed: int):
    """Step the real Controller (output feedback) against the linear plant at yaw ``psi`` from
    a small random error for 300 steps, checking its inputs and the plant against the loop
    matrix ``A`` (inputs ``U``, initial map ``init``) at every step and its prediction at the
    end; returns (controller, loop state, hover state, tolerance)."""
    from gs_core.controller import Controller
    from gs_core.design import discretise
    from gs_core.model import linearise_hover

    Ad, Bd = discretise(*linearise_hover(psi, table.params), table.dt)
    d = 1e-4 * np.random.default_rng(seed).normal(size=NX)
    tol = 1e-3 * np.max(np.abs(d))
    c = Controller(table, feedback="output", scheduler="sector")
    x_ss = np.zeros(NX)
    x_ss[IPSI] = psi
    ref = np.array([0.0, 0.0, 0.0, psi])
    x, z = d.copy(), init @ d
    for _ in range(300):
        u = c.step((x_ss + x)[[0, 1, 2, IPSI]], ref)
        # the inputs are ~1e-2 here, the nonlinear terms of the observer's model ~1e-8
        assert np.allclose(u - np.array([9.8, 0, 0, 0]), U @ z, rtol=0, atol=1e-5)
        x = Ad @ x + Bd @ (u - np.array([9.8, 0, 0, 0]))
        z = A @ z
        assert np.allclose(x, z[:NX], rtol=0, atol=tol)
    assert np.allclose(c.x_hat - x_ss, z[NX:2 * NX], atol=tol)  # the prediction
    return c, z, x_ss, tol


def test_two_state_level_set_by_hand():
    # A = 0.5 I, Q = 0.75 I: A' P A - P = -Q has P = I
    P = roa.lyapunov_matrix(0.5 * np.eye(2), 0.75 * np.eye(2))
    assert np.allclose(P, np.eye(2))
    # |z1| <= 2: the circle of radius 2, c = 4
    assert roa.level_in_halfspaces(P, [[1.0, 0.0]], [2.0]) == pytest.approx(4.0)
    # z1 + z2 <= 1: distance 1/sqrt(2) from the origin, c = 1/2
    assert roa.level_in_halfspaces(P, [[1.0, 1.0], [1.0, 0.0]], [1.0, 2.0]) == pytest.approx(0.5)
    along, extent = roa.axis_bounds(np.diag([4.0, 1.0]), 4.0)
    assert np.allclose(along, [1.0, 2.0]) and np.allclose(extent, [1.0, 2.0])
    # a tilted ellipse: along an axis is inside the projection's half width
    Pt = np.array([[2.0, 1.0], [1.0, 2.0]])
    along, extent = roa.axis_bounds(Pt, 3.0)
    assert np.allclose(along, math.sqrt(1.5)) and np.allclose(extent, math.sqrt(2.0))
    assert roa.along_direction(Pt, 3.0, [1.0, -1.0]) == pytest.approx(math.sqrt(1.5))


def test_brake_box_value():
    # max_tilt - r dt - (r + u dt)^2 / u  (a = u / 2)
    assert roa.brake_box(0.6, 20.0, 0.01, 0.0) == pytest.approx(0.6 - 0.04 / 20.0)
    assert roa.brake_box(0.6, 20.0, 0.01, 1.0) == pytest.approx(0.6 - 0.01 - 1.44 / 20.0)
    assert roa.brake_box(math.inf, 20.0, 0.01, 1.0) == math.inf


def test_shapes_and_errors():
    with pytest.raises(ValueError, match="square"):
        roa.lyapunov_matrix(np.zeros((2, 3)), np.eye(2))
    with pytest.raises(ValueError, match="Schur"):
        roa.lyapunov_matrix(np.diag([1.2, 0.1]), np.eye(2))
    with pytest.raises(ValueError, match="positive definite"):
        roa.lyapunov_matrix(0.5 * np.eye(2), -np.eye(2))
    with pytest.raises(ValueError, match="shape"):
        roa.level_in_halfspaces(np.eye(2), [[1.0, 0.0, 0.0]], [1.0])
    with pytest.raises(ValueError, match="> 0"):
        roa.level_in_halfspaces(np.eye(2), [[1.0, 0.0]], [0.0])
    with pytest.raises(ValueError, match="positive definite"):
        roa.level_in_halfspaces(-np.eye(2), [[1.0, 0.0]], [1.0])
    with pytest.raises(ValueError, match="inside the limits"):
        roa.input_halfspaces(np.zeros((4, 12)), [0, -1, -1, -1], [9.0, 1, 1, 1], [9.8, 0, 0, 0])
    with pytest.raises(ValueError, match="non-zero"):
        roa.along_direction(np.eye(2), 1.0, [0.0, 0.0])


@pytest.fixture(scope="module")
def table(table_pi4):
    return table_pi4


def test_frozen_P_is_the_lqr_cost_to_go_and_c_touches_a_limit(table):
    import control
    import scipy.linalg

    from gs_core.design import _augment_discrete, discretise
    from gs_core.model import linearise_hover

    r = roa.frozen_roa(table, 3)
    d = table.config.design
    A, B = linearise_hover(float(table.psi_star[3]), table.params)
    Ad, Bd = discretise(A, B, table.dt)
    Aa, Ba = _augment_discrete(Ad, Bd, table.dt)
    Qa = scipy.linalg.block_diag(np.diag(d.Q_diag), d.w_sigma * np.eye(4))
    K, S, _ = control.dlqr(Aa, Ba, Qa, np.diag(d.wu))
    assert np.allclose(r.P, S, rtol=1e-6)
    # the ellipsoid's maximum of |u_i - u_ss_i| (support function) is exactly the binding limit
    Pinv = np.linalg.inv(r.P)
    lim = np.array([9.8, 20.0, 20.0, 10.0])
    reach = np.sqrt(r.c * np.einsum("ij,jk,ik->i", table.K[3], Pinv, table.K[3]))
    assert np.all(reach <= lim * (1 + 1e-9))
    if r.binding.startswith("u"):
        i = int(r.binding[1]) - 1
        assert reach[i] == pytest.approx(lim[i], rel=1e-9)
    # the brake box: inside it the controller's own saturation leaves u unchanged
    a_b = roa.brake_box(table.limits.max_tilt, 20.0, table.dt, r.rate_box)
    ext = r.bounds()
    assert ext["theta"]["extent"] <= a_b + 1e-12 and ext["thetad"]["extent"] <= r.rate_box + 1e-12


def test_points_of_the_frozen_set_stay_unsaturated_in_the_controller(table):
    """Points drawn on the boundary of the certified set, stepped through the real
    Controller (state feedback) against the linear discrete plant: never saturated, V falls."""
    from gs_core.controller import Controller
    from gs_core.design import discretise
    from gs_core.model import linearise_hover

    k = 0
    r = roa.frozen_roa(table, k)
    psi = float(table.psi_star[k])
    Ad, Bd = discretise(*linearise_hover(psi, table.params), table.dt)
    rng = np.random.default_rng(3)
    L = np.linalg.cholesky(np.linalg.inv(r.x_block))
    ref = np.array([0.0, 0.0, 0.0, psi])
    x_ss = np.zeros(NX)
    x_ss[IPSI] = psi
    for _ in range(5):
        v = rng.normal(size=NX)
        z = L @ (v / np.linalg.norm(v)) * math.sqrt(r.c) * 0.999  # on the boundary, sigma 0
        c = Controller(table, feedback="state", scheduler="sector")
        x = z.copy()
        V0 = float(np.concatenate([x, np.zeros(4)]) @ r.P @ np.concatenate([x, np.zeros(4)]))
        for _step in range(50):
            u = c.step(x_ss + x, ref)
            assert not c.saturated.any()
            x = Ad @ x + Bd @ (u - np.array([9.8, 0, 0, 0]))
        zf = np.concatenate([x, c.sigma])
        assert float(zf @ r.P @ zf) < V0


def test_switched_estimate_is_verified_and_symmetric(table):
    res = roa.table_roa(table, sectors=[0, 5])
    s0, s5 = res["switched"]
    assert s0.c > 0 and "verified" in s0.note
    # P_5 = T' P_0 T: the same ellipsoid rotated; its own SDP agrees
    T = T_yaw(float(table.psi_star[5] - table.psi_star[0]), 16)
    assert np.allclose(s5.P, T.T @ s0.P @ T)
    # the certificate's claim, checked here: V decreases on the loops of the keep band
    from gs_core.design import closed_loop, discretise
    from gs_core.model import linearise_hover

    band = table.sector_width / 2 + 0.03
    for psi in np.linspace(table.psi_star[0] - band, table.psi_star[0] + band, 5):
        Ad, Bd = discretise(*linearise_hover(float(psi), table.params), table.dt)
        for i in {0, table.sector_of(float(psi))}:
            A = closed_loop(Ad, Bd, table.K[i], None, table.dt)
            assert np.max(np.linalg.eigvalsh(A.T @ s0.P @ A - s0.P)) < 0
    # the yaw band is respected
    assert s0.bounds()["psi"]["extent"] <= band + 1e-9


def test_profile_table_refused():
    class T:
        model_kind = "profile"

    with pytest.raises(ValueError, match="thesis model"):
        roa.frozen_roa(T(), 0)


def test_frozen_beyond_delta_crit_is_empty(table):
    dc = table.delta_crit["state"]
    inside = roa.frozen_roa(table, 0, float(table.psi_star[0]) + 0.9 * dc)
    beyond = roa.frozen_roa(table, 0, float(table.psi_star[0]) + 1.1 * dc)
    assert inside.c > 0 and "from psi*" in inside.note
    assert beyond.c == 0.0 and "Schur" in beyond.note
    assert beyond.bounds()["x"]["along"] == 0.0


def test_the_output_loop_is_the_controllers_own_loop(table):
    """output_loop's A_cl, U and init against the real Controller (output feedback, observer
    and tilt-brake proxy) flying the linear discrete plant from a small initial error: the same
    inputs and plant states step for step (the observer's RK4 of the nonlinear model equals
    the linearisation's ZOH to far below the tolerance at this amplitude)."""
    k = 2
    psi = float(table.psi_star[k])
    A, U, init = roa.output_loop(table, k)
    assert A.shape == (32, 32) and U.shape == (4, 32) and init.shape == (32, 12)
    c, z, x_ss, tol = _controller_follows_loop(table, A, U, init, psi, seed=5)
    assert np.allclose(c.sigma, z[24:28], atol=tol)
    assert np.max(np.abs(np.linalg.eigvals(A))) < 1.0             # and the loop is stable


def test_points_of_the_output_feedback_set_stay_unsaturated_in_the_controller(table):
    """The certificate's claim on the real Controller (output feedback): from plant errors on
    the boundary of the certified set (estimate from the first measurement) it never saturates
    (inputs and the tilt brake on its attitude proxy)."""
    from gs_core.controller import Controller
    from gs_core.design import discretise
    from gs_core.model import linearise_hover

    k = 0
    r = roa.output_roa(table, k)
    assert r.kind == "output" and r.c > 0 and r.init is not None and r.binding
    psi = float(table.psi_star[k])
    Ad, Bd = discretise(*linearise_hover(psi, table.params), table.dt)
    Lx = np.linalg.cholesky(np.linalg.inv(r.x_block))
    x_ss = np.zeros(NX)
    x_ss[IPSI] = psi
    ref = np.array([0.0, 0.0, 0.0, psi])
    rng = np.random.default_rng(11)
    for _ in range(4):
        v = rng.normal(size=NX)
        d = Lx @ (v / np.linalg.norm(v)) * math.sqrt(r.c) * 0.999
        assert r.along(d / np.linalg.norm(d)) == pytest.approx(np.linalg.norm(d) / 0.999, rel=1e-6)
        c = Controller(table, feedback="output", scheduler="sector")
        x = d.copy()
        for _step in range(100):
            u = c.step((x_ss + x)[[0, 1, 2, IPSI]], ref)
            assert not c.saturated.any()
            x = Ad @ x + Bd @ (u - np.array([9.8, 0, 0, 0]))
    # every state's bound is positive; an attitude error, which the first estimate does not
    # see (it starts at zero attitude), is certified over a smaller range than with the state
    b, bs = r.bounds(), roa.frozen_roa(table, k).bounds()
    assert all(v["along"] > 0 for v in b.values())
    assert b["theta"]["along"] < bs["theta"]["along"]
    with pytest.raises(ValueError, match="w_est"):
        roa.output_roa(table, k, w_est=0.0)
    with pytest.raises(ValueError, match="sector index"):
        roa.output_loop(table, 99)


@pytest.fixture(scope="module")
def switched_output(switched_output_pi4):
    # 3 yaw samples for the SDP (edges and centre), verified on 7; the report uses 7 / 19
    return switched_output_pi4


def _band_loops(table, psis):
    """The output-feedback loops at these yaws as the test builds them: every ordered pair
    (L's sector, K's sector) of the sectors whose keep band contains psi."""
    band = table.sector_width / 2 + 0.03
    out = []
    for psi in psis:
        held = [i for i in range(table.n_sectors)
                if abs((psi - table.psi_star[i] + math.pi) % (2 * math.pi) - math.pi) <= band]
        out += [roa.output_loop(table, ik, float(psi), l_sector=il)[0]
                for ik in held for il in held]
    return out


def test_switched_output_certificate_decreases_on_the_band(table, switched_output):
    """The switched output-feedback certificate's claim, checked here on loops the test builds
    itself (yaws off the SDP's grid, the neighbours' K and L and the switching steps' mixed
    pairs), and its level against the limits."""
    s = switched_output
    assert s.kind == "switched_output" and s.c > 0 and "verified on 13" in s.note, s.note
    assert s.P.shape == (32, 32) and s.init is not None and s.yaw.shape == (1 + 3, 32)  # plant; estimate with L_8, L_1, L_2
    band = table.sector_width / 2 + 0.03
    c0 = float(table.psi_star[0])
    loops = _band_loops(table, np.linspace(c0 - band, c0 + band, 11))
    assert len(loops) > 11
    for A in loops:
        assert np.max(np.linalg.eigvalsh(A.T @ s.P @ A - s.P)) < 0
    # the plant's and the estimate's yaw stay in the band, the brake box holds on the proxy
    Pi = np.linalg.inv(s.P)
    for y in s.yaw:
        assert math.sqrt(s.c * float(y @ Pi @ y)) <= band * (1 + 1e-9)
    a_b = roa.brake_box(table.limits.max_tilt, 20.0, table.dt, s.rate_box)
    ext = np.sqrt(s.c * np.diag(Pi))
    assert ext[28] <= a_b + 1e-12 and ext[29] <= s.rate_box + 1e-12   # the proxy's theta, theta'
    # every input of every loop within its limit on the ellipsoid
    lim = np.array([9.8, 20.0, 20.0, 10.0])
    for ik, il in ((0, 0), (0, 1), (1, 0), (0, 7), (7, 0)):
        U = roa.output_loop(table, ik, l_sector=il)[1]
        assert np.all(np.sqrt(s.c * np.einsum("ij,jk,ik->i", U, Pi, U)) <= lim * (1 + 1e-9))


def test_the_verification_refuses_a_P_that_is_not_a_Lyapunov_function(table, switched_output,
                                                                       monkeypatch):
    """lyapunov_decrease is what decides: the frozen output-feedback P (a Lyapunov function of
    the centre's loop only) is refused on the band, and switched_roa then reports no
    certificate whatever the solver said; a later solver's verified P is taken."""
    band = table.sector_width / 2 + 0.03
    c0 = float(table.psi_star[0])
    loops = _band_loops(table, np.linspace(c0 - band, c0 + band, 7))
    fro = roa.output_roa(table, 0)
    assert roa.lyapunov_decrease(fro.P, [roa.output_loop(table, 0)[0]]) < 0
    assert roa.lyapunov_decrease(fro.P, loops) > 0
    assert roa.lyapunov_decrease(-switched_output.P, loops) == math.inf
    assert roa.lyapunov_decrease(switched_output.P, loops) < -1e-12

    import cvxpy as cp

    calls = []

    def fake(As, rows, S0, margin, form, solver, scale):
        calls.append(solver)
        assert form == "P" and scale == "chol" and margin == 1e-3
        if mode == "bad":
            return fro.P, 0.5, "optimal"
        if solver == "CLARABEL":
            raise cp.error.SolverError("Solver 'CLARABEL' failed.")
        return switched_output.P, 0.5, "optimal_inaccurate"

    monkeypatch.setattr(roa, "_common_lyapunov", fake)
    mode = "bad"
    bad = roa.switched_roa(table, 0, n_grid=3, feedback="output")
    assert bad.c == 0.0 and bad.bounds()["x"]["along"] == 0.0
    assert "no verified common Lyapunov function" in bad.note and "not < 0" in bad.note
    assert calls == ["CLARABEL", "CLARABEL"]          # the SDP's grid, then the retry's
    mode, calls[:] = "fallback", []
    good = roa.switched_roa(table, 0, n_grid=3, feedback="output")
    assert calls == ["CLARABEL", "SCS"]
    assert good.c == pytest.approx(switched_output.c) and "(SCS)" in good.note
    with pytest.raises(ValueError, match="feedback"):
        roa.switched_roa(table, 0, feedback="observer")


@pytest.mark.parametrize("where", ["inside", "neighbour"])
def test_points_of_the_switched_output_set_stay_unsaturated_in_the_controller(
        table, switched_output, where):
    """The switched certificate's claim on the real Controller (output feedback) at a yaw of
    the band away from the sector's centre: off-centre inside sector 1 (the scheduler holds
    K_1, L_1) or in the neighbour's sector within sector 1's keep band (it holds K_2, L_2):
    from plant errors on the certified boundary (estimate from the first measurement) the
    inputs and the tilt brake never saturate, and V falls."""
    from gs_core.controller import Controller
    from gs_core.design import discretise
    from gs_core.model import linearise_hover

    s = switched_output
    w = table.sector_width
    psi = float(table.psi_star[0]) + (0.4 * w if where == "inside" else 0.5 * w + 0.02)
    held = 0 if where == "inside" else 1
    assert table.sector_of(psi) == held
    Ad, Bd = discretise(*linearise_hover(psi, table.params), table.dt)
    Lx = np.linalg.cholesky(np.linalg.inv(s.x_block))
    x_ss = np.zeros(NX)
    x_ss[IPSI] = psi
    ref = np.array([0.0, 0.0, 0.0, psi])
    rng = np.random.default_rng(17)
    for _ in range(4):
        v = rng.normal(size=NX)
        d = Lx @ (v / np.linalg.norm(v)) * math.sqrt(s.c) * 0.999
        z0 = s.init @ d
        c = Controller(table, feedback="output", scheduler="sector")
        x = d.copy()
        for _step in range(150):
            u = c.step((x_ss + x)[[0, 1, 2, IPSI]], ref)
            assert not c.saturated.any()
            assert c.scheduler.sector == held
            x = Ad @ x + Bd @ (u - np.array([9.8, 0, 0, 0]))
        z = np.concatenate([x, c.x_hat - x_ss, c.sigma, c._att])
        assert float(z @ s.P @ z) < float(z0 @ s.P @ z0)


def test_the_output_loop_off_centre_is_the_controllers(table):
    """The switched family's loop at a yaw off the design point: the plant and the observer's
    model at psi (the observer predicts with the nonlinear model at its own estimate), K and L
    of the sector held: output_loop(table, 1, psi) against the Controller step for step."""

    psi = float(table.psi_star[0]) + 0.5 * table.sector_width + 0.02   # held: sector 2
    A, U, init = roa.output_loop(table, 1, psi)
    c, z, x_ss, tol = _controller_follows_loop(table, A, U, init, psi, seed=6)
    assert np.allclose(c._att, z[28:], atol=tol)
    # the mixed loop of a switching step: L of the sector held before, K of the new one
    Am, Um, _ = roa.output_loop(table, 1, psi, l_sector=0)
    assert not np.allclose(Am, A) and np.allclose(Um[:, 24:], U[:, 24:])


def test_a_band_beyond_delta_crit_is_refused_before_the_sdp(table):
    """At psi_tol = pi/2 the keep band (+- 0.815 rad) reaches beyond delta_crit (0.640 rad):
    a loop of the family is unstable, so no common Lyapunov function exists and both switched
    certificates say so, naming that loop; at pi/4 every loop is stable."""
    from gs_core.design import build_table

    wide, _ = build_table(Config(), math.pi / 2)
    band = wide.sector_width / 2 + 0.03
    assert band > wide.delta_crit["output"]
    for fb in ("state", "output"):
        s = roa.switched_roa(wide, 0, feedback=fb)
        assert s.c == 0.0 and s.bounds()["x"]["along"] == 0.0
        assert "no common Lyapunov function can exist" in s.note and "unstable" in s.note
    # the loop named is unstable when built here
    loops = _band_loops(wide, [float(wide.psi_star[0]) + band])
    assert max(np.max(np.abs(np.linalg.eigvals(A))) for A in loops) >= 1.0
    psi, i_k, i_l, rho = roa.unstable_loop(
        [(psi, 0, 0, roa.output_loop(wide, 0, psi)[0], None)
         for psi in (float(wide.psi_star[0]), float(wide.psi_star[0]) + band)])
    assert psi == pytest.approx(float(wide.psi_star[0]) + band) and rho >= 1.0
    assert rho == pytest.approx(np.max(np.abs(np.linalg.eigvals(roa.output_loop(wide, 0, psi)[0]))))
    c0 = float(table.psi_star[0])
    b4 = table.sector_width / 2 + 0.03
    assert roa.unstable_loop([(p, 0, 0, roa.output_loop(table, 0, p)[0], None)
                              for p in (c0 - b4, c0, c0 + b4)]) is None
