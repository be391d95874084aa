"""Certified inner estimates of the region of attraction of a sector design (thesis §6.1).

Offline, like :mod:`gs_core.design` (needs scipy; the switched estimate also cvxpy, the
``design`` extra); the runtime never imports this module.

The estimate is a level set E = {z : z' P z <= c} of a quadratic Lyapunov function
V(z) = z' P z of the **discrete** closed loop z[k+1] = A_cl z[k] the controller runs
(``Controller.step`` at dt, state feedback; PI: z = (x_delta, sigma) (16,), P: x_delta (12,)),
chosen as large as possible while every point of it keeps the loop **unsaturated**:

- the input limits of §6.4: u_ss_i - lo_i <= (u - u_ss)_i = U_i z <= hi_i - u_ss_i with
  U = -K (-[K1 K2] for PI), i.e. half-spaces h z <= b;
- the tilt brake of the controller (docs/design.md, "Tilt limit"): inactive on the box
  |theta|, |phi| <= a_b, |theta'|, |phi'| <= r_b where
  2 a (max_tilt - a_b - r_b dt) >= (r_b + hi dt)^2, a = half the angular input limit
  (the brake's deceleration); r_b is chosen to maximise c.

Inside E the saturated loop equals the linear one, E is invariant and V decreases, so every
initial state in E converges. The largest level set inside the half-spaces h_i z <= b_i is
c = min_i b_i^2 / (h_i P^-1 h_i') (the support function of the ellipsoid).

Two Lyapunov functions per sector k (psi*_k of (6.1)):

- **frozen**: the design's own loop A_d(psi*) - B_d K(psi*); P solves the discrete Lyapunov
  equation A_cl' P A_cl - P = -(Q_xi + K' R K) (the LQR's stage cost, so P is the LQR
  cost-to-go of (2.8) in discrete time);
- **switched**: one P common to the loops A_d(psi) - B_d K_i for psi sampled across the
  sector's keep band psi*_k +- (psi_tol / 2 + h) (h: the scheduler's hysteresis) and every
  sector i whose keep band contains psi (the gains the scheduler may switch between there),
  i.e. the quasi-LPV loop in which the yaw moves freely within the band (A(psi) of (4.9)
  carries the yaw dependence of the thrust direction). Found by an SDP (cvxpy, Clarabel) that
  maximises the factor by which the frozen ellipsoid fits inside the new one, then **verified
  independently** (eigenvalues of A' P A - P < 0 on a grid three times denser), and c computed
  as above with the inputs of every gain of the family and the yaw kept in the band.

What "certified" covers: the linearisation (4.9)-(4.10) at hover, discretised by ZOH, under
the controller's exact discrete law and its saturation; not the nonlinear terms of (4.4)
(the sampled estimate of :mod:`tools.roa_sample` flies the nonlinear plant and must contain
it), and the switched case on the psi grid (not between grid points).

**Output feedback** (:func:`output_loop`, :func:`output_roa`; frozen only): the loop of
:func:`gs_core.design.closed_loop` with the observer (plant, prediction, integrator) and, as
four more states, the tilt brake's commanded-attitude proxy of the controller (what its brake
reads instead of the unmeasured attitude); the inputs U z and the brake box on the proxy bound
c, and the bounds are those of a plant error with the estimate from the first measurement.

Frames and units: the model's state order (4.4), deviations from the hover equilibrium
x_ss = C' r, u_ss = (g, 0, 0, 0): m, rad, m/s, rad/s; sigma in m s and rad s.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .model import IPHI, IPHID, IPSI, ITHETA, ITHETAD, NU, NX, NY

__all__ = [
    "lyapunov_matrix", "level_in_halfspaces", "axis_bounds", "along_direction",
    "input_halfspaces", "brake_box", "SectorROA", "frozen_roa", "switched_roa", "table_roa",
    "output_loop", "output_roa",
    "STATE_NAMES",
]

#: names of the 12 states of (4.4), in order
STATE_NAMES = ("x", "y", "z", "theta", "phi", "psi", "vx", "vy", "vz",
               "thetad", "phid", "psid")


def _square(name: str, M) -> np.ndarray:
    M = np.asarray(M, dtype=float)
    if M.ndim != 2 or M.shape[0] != M.shape[1] or M.shape[0] == 0:
        raise ValueError(f"{name} must be a square matrix, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{name} holds non-finite values")
    return M


def lyapunov_matrix(A_cl: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """P > 0 of the discrete Lyapunov equation A_cl' P A_cl - P = -Q.

    Parameters
    ----------
    A_cl : ndarray, shape (n, n)
        Discrete closed-loop matrix, spectral radius < 1.
    Q : ndarray, shape (n, n)
        Symmetric positive definite.

    Returns
    -------
    ndarray, shape (n, n)
        Symmetric positive definite P.

    Raises
    ------
    ValueError
        Shapes, non-finite values, A_cl not Schur stable, Q not positive definite.
    """
    A = _square("A_cl", A_cl)
    Q = _square("Q", Q)
    if Q.shape != A.shape:
        raise ValueError(f"Q must have the shape of A_cl {A.shape}, got {Q.shape}")
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    if rho >= 1.0:
        raise ValueError(f"A_cl is not Schur stable (spectral radius {rho:.6f} >= 1)")
    Q = 0.5 * (Q + Q.T)
    if np.min(np.linalg.eigvalsh(Q)) <= 0.0:
        raise ValueError("Q must be positive definite")
    P = scipy.linalg.solve_discrete_lyapunov(A.T, Q)  # solves A' P A - P + Q = 0
    return 0.5 * (P + P.T)


def level_in_halfspaces(P: np.ndarray, H: np.ndarray, b: np.ndarray) -> float:
    """The largest c with {z : z' P z <= c} inside every half-space h_i z <= b_i.

    c = min_i b_i^2 / (h_i P^-1 h_i'): the ellipsoid's support function in direction h_i is
    sqrt(c h_i P^-1 h_i'). Being symmetric, the ellipsoid then also satisfies -b_i <= h_i z.

    Parameters
    ----------
    P : ndarray, shape (n, n)
        Symmetric positive definite.
    H : ndarray, shape (m, n)
    b : ndarray, shape (m,)
        Positive bounds (units of the rows of H).

    Returns
    -------
    float
        c > 0 (``inf`` when m = 0 or every row of H is zero).
    """
    P = _square("P", P)
    H = np.atleast_2d(np.asarray(H, dtype=float))
    b = np.asarray(b, dtype=float).reshape(-1)
    n = P.shape[0]
    if H.size == 0:
        return math.inf
    if H.shape != (b.shape[0], n):
        raise ValueError(f"H must have shape ({b.shape[0]}, {n}) for b of {b.shape[0]} bounds, "
                         f"got {H.shape}")
    if not (np.all(np.isfinite(H)) and np.all(np.isfinite(b))) or np.any(b <= 0.0):
        raise ValueError("H must be finite and every bound b finite and > 0")
    try:
        L = np.linalg.cholesky(0.5 * (P + P.T))
    except np.linalg.LinAlgError:
        raise ValueError("P must be symmetric positive definite") from None
    W = scipy.linalg.solve_triangular(L, H.T, lower=True)  # h P^-1 h' = |L^-1 h'|^2
    s = np.sum(W * W, axis=0)
    ok = s > 0.0
    if not np.any(ok):
        return math.inf
    return float(np.min(b[ok] ** 2 / s[ok]))


def axis_bounds(P: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned sizes of E = {z : z' P z <= c}.

    Returns
    -------
    along : ndarray, shape (n,)
        sqrt(c / P_ii): the largest initial error along axis i alone (every other component
        zero) inside E; what a per-axis sampled bound is compared with.
    extent : ndarray, shape (n,)
        sqrt(c (P^-1)_ii): the largest |z_i| anywhere in E (the projection's half width).
    """
    P = _square("P", P)
    if not (isinstance(c, (int, float)) and c >= 0.0):
        raise ValueError(f"c must be a number >= 0, got {c!r}")
    along = np.sqrt(c / np.diag(P))
    extent = np.sqrt(c * np.diag(np.linalg.inv(P)))
    return along, extent


def along_direction(P: np.ndarray, c: float, d: np.ndarray) -> float:
    """The largest s with s d in E = {z' P z <= c}: sqrt(c / d' P d)."""
    P = _square("P", P)
    d = np.asarray(d, dtype=float).reshape(-1)
    if d.shape != (P.shape[0],) or not np.any(d):
        raise ValueError(f"d must be a non-zero vector of {P.shape[0]}, got shape {d.shape}")
    return math.sqrt(c / float(d @ P @ d))


def input_halfspaces(K: np.ndarray, lower, upper, u_ss) -> tuple[np.ndarray, np.ndarray]:
    """Half-spaces of the unsaturated region of u = u_ss - K z (§6.4).

    For the symmetric ellipsoid only the nearer limit matters per input: the rows are
    h_i = -K_i with b_i = min(upper_i - u_ss_i, u_ss_i - lower_i).

    Returns
    -------
    H : ndarray, shape (4, n)
    b : ndarray, shape (4,)
    """
    K = np.atleast_2d(np.asarray(K, dtype=float))
    lo, hi, us = (np.asarray(v, dtype=float).reshape(-1) for v in (lower, upper, u_ss))
    if K.shape[0] != NU or lo.shape != (NU,) or hi.shape != (NU,) or us.shape != (NU,):
        raise ValueError(f"K must have 4 rows and lower, upper, u_ss 4 values, got K {K.shape}, "
                         f"{lo.shape}, {hi.shape}, {us.shape}")
    b = np.minimum(hi - us, us - lo)
    if np.any(b <= 0.0):
        raise ValueError(f"u_ss {us.tolist()} must lie strictly inside the limits "
                         f"[{lo.tolist()}, {hi.tolist()}]")
    return -K, b


def brake_box(max_tilt: float, u_ang: float, dt: float, rate: float) -> float:
    """The largest angle a_b such that the tilt brake cannot bind on |angle| <= a_b,
    |rate| <= ``rate`` (docs/design.md, "Tilt limit"; ``Controller._saturate``).

    The brake clips u_i above (sqrt(2 a (max_tilt - angle - rate dt)) - rate) / dt with
    a = u_ang / 2; it is inactive while that is >= u_ang, i.e. when
    2 a (max_tilt - a_b - r dt) >= (r + u_ang dt)^2. Returns a value <= 0 when no box exists
    for this rate; ``inf`` for max_tilt = inf (no brake).
    """
    if max_tilt == math.inf:
        return math.inf
    a = 0.5 * u_ang
    return max_tilt - rate * dt - (rate + u_ang * dt) ** 2 / (2.0 * a)


@dataclass(frozen=True)
class SectorROA:
    """The certified estimate of one sector.

    Attributes
    ----------
    k : int
        Sector index (0-based; the thesis' k - 1 of (6.1)).
    psi_star : float
        Sector centre, rad.
    kind : str
        ``"frozen"`` or ``"switched"``.
    P : ndarray, shape (n, n)
        Lyapunov matrix (n = 12 for P, 16 for PI control: (x_delta, sigma)).
    c : float
        Level: E = {z : z' P z <= c}; 0 when no Lyapunov function was found (switched).
    rate_box : float
        The rate bound r_b of the brake box chosen (rad/s).
    binding : str
        Which constraint sets c (e.g. ``"u2"``, ``"brake theta"``, ``"yaw band"``).
    note : str
        Why c is 0, or what the SDP reported.
    init : ndarray, shape (n, 12), optional
        The loop's state z0 = init @ d when the controller starts from the plant's initial
        error d (output feedback: the estimate from the first measurement); None: z0 = (d, 0).
    """

    k: int
    psi_star: float
    kind: str
    P: np.ndarray
    c: float
    rate_box: float
    binding: str
    note: str = ""
    init: np.ndarray | None = None

    @property
    def x_block(self) -> np.ndarray:
        """V of the plant's initial error d (12,) as d' X d, how the controller starts (sigma
        = 0; output feedback: the estimate from the first measurement): P's plant block, or
        init' P init."""
        if self.init is None:
            return self.P[:NX, :NX]
        return self.init.T @ self.P @ self.init

    def bounds(self) -> dict:
        """Per state name: ``{"along": m|rad|.., "extent": ..}`` of the plant states with
        sigma = 0 (:func:`axis_bounds` of P's x block)."""
        if self.c <= 0.0:
            return {n: {"along": 0.0, "extent": 0.0} for n in STATE_NAMES}
        along, extent = axis_bounds(self.x_block, self.c)
        return {n: {"along": float(a), "extent": float(e)}
                for n, a, e in zip(STATE_NAMES, along, extent)}

    def along(self, d: np.ndarray) -> float:
        """Largest s with the initial error s d (d (12,), sigma = 0) inside E."""
        d = np.asarray(d, dtype=float).reshape(-1)
        if d.shape != (NX,):
            raise ValueError(f"d must have shape (12,), got {d.shape}")
        if self.c <= 0.0:
            return 0.0
        return along_direction(self.x_block, self.c, d)

    def to_dict(self) -> dict:
        return {"k": self.k, "psi_star": self.psi_star, "kind": self.kind, "c": self.c,
                "rate_box": self.rate_box, "binding": self.binding, "note": self.note,
                "bounds": self.bounds()}


def _loop(Ad, Bd, K, dt):
    from .design import closed_loop

    return closed_loop(Ad, Bd, K, None, dt)


#: where the tilt brake reads (theta, theta', phi, phi') in the state-feedback loop's z
_BRAKE_STATE = ((ITHETA, ITHETAD), (IPHI, IPHID))


def _constrained_level(P, gains, limits, u_ss, dt, extra=(), brake=_BRAKE_STATE) -> tuple[float, float, str]:
    """c of P under the inputs of every gain, the brake box (best rate) on the components
    ``brake`` ((angle, rate) index pairs of theta and phi in z) and ``extra`` half-spaces
    ``(name, h, b)``; returns (c, rate_box, binding)."""
    n = P.shape[0]
    lo, hi = limits.lower, limits.upper
    cands = []
    for K in gains:
        H, b = input_halfspaces(K, lo, hi, u_ss)
        for i in range(NU):
            cands.append((f"u{i + 1}", H[i], b[i]))
    for name, h, b in extra:
        cands.append((name, h, b))
    c_in, name_in = math.inf, ""
    for name, h, b in cands:
        ci = level_in_halfspaces(P, h[None, :], np.array([b]))
        if ci < c_in:
            c_in, name_in = ci, name
    if limits.max_tilt == math.inf:
        return c_in, math.inf, name_in
    Pinv = np.linalg.inv(P)
    best = (0.0, 0.0, "brake")
    # one rate bound for both axes, searched on a grid up to where the box vanishes
    ua = limits.u_ang_max
    r_max = min(_rate_where_box_vanishes(limits.max_tilt, ua[j], dt) for j in (0, 1))
    for r in np.linspace(0.0, r_max, 401)[1:-1]:
        c = c_in
        name = name_in
        for ((ia, ir), j, lab) in zip(brake, (0, 1), ("theta", "phi")):
            a_b = brake_box(limits.max_tilt, ua[j], dt, r)
            for idx, bound, what in ((ia, a_b, f"brake {lab}"), (ir, r, f"brake {lab}d")):
                ci = bound ** 2 / Pinv[idx, idx]
                if ci < c:
                    c, name = ci, what
        if c > best[0]:
            best = (c, float(r), name)
    return best


def _rate_where_box_vanishes(max_tilt, u_ang, dt) -> float:
    """The rate r at which :func:`brake_box` reaches 0 (bisection; it decreases in r)."""
    lo, hi = 0.0, 1.0
    while brake_box(max_tilt, u_ang, dt, hi) > 0.0:
        hi *= 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if brake_box(max_tilt, u_ang, dt, mid) > 0.0:
            lo = mid
        else:
            hi = mid
    return lo


def _check_table(table) -> None:
    if table.model_kind != "thesis":
        raise ValueError("region of attraction: the thesis model (4.4) only, not a profile table")


def _sector(table, k, psi=None) -> tuple[float, float]:
    """Checks a thesis table, the sector index k and the plant yaw psi; returns (psi*_k, the
    plant yaw: psi, default psi*_k)."""
    _check_table(table)
    if not (isinstance(k, (int, np.integer)) and 0 <= k < table.n_sectors):
        raise ValueError(f"k must be a sector index in [0, {table.n_sectors}), got {k!r}")
    centre = float(table.psi_star[k])
    psi = centre if psi is None else float(psi)
    if not math.isfinite(psi):
        raise ValueError(f"psi must be finite, got {psi!r}")
    return centre, psi


def _stage_cost(table, K: np.ndarray) -> np.ndarray:
    """Q_xi + K' R K of the table's design (5.1)/(5.4): the LQR's own stage cost."""
    d = table.config.design
    Q = np.diag(d.Q_diag)
    if K.shape[1] == NX + NY:
        Q = scipy.linalg.block_diag(Q, d.w_sigma * np.eye(NY))
    R = np.diag(d.wu)
    return Q + K.T @ R @ K


def _plant(table, psi: float):
    from .design import discretise
    from .model import linearise_hover

    A, B = linearise_hover(psi, table.params)
    return discretise(A, B, table.dt)


def frozen_roa(table, k: int, psi: float | None = None) -> SectorROA:
    """The certified estimate of sector ``k``'s frozen loop (module docstring).

    Parameters
    ----------
    table : GainTable
        A thesis-model table (P or PI).
    k : int
        Sector index, 0 <= k < table.n_sectors.
    psi : float, optional
        Hover yaw the plant is linearised at, rad (default psi*_k): e.g. the sector's edge,
        the largest frozen deviation of (6.1). A loop that is unstable there (|psi - psi*|
        beyond delta_crit) gives c = 0 with a note.
    """
    centre, psi = _sector(table, k, psi)
    K = table.K[k]
    Ad, Bd = _plant(table, psi)
    A_cl = _loop(Ad, Bd, K, table.dt)
    try:
        P = lyapunov_matrix(A_cl, _stage_cost(table, K))
    except ValueError as e:
        return SectorROA(k, centre, "frozen", np.eye(A_cl.shape[0]), 0.0, 0.0, "",
                         f"hover at psi = {psi:.4f}: {e}")
    u_ss = (table.params.g, 0.0, 0.0, 0.0)
    c, r, name = _constrained_level(P, [K], table.limits, u_ss, table.dt)
    note = "" if psi == centre else f"plant at psi = {psi:.4f} rad ({psi - centre:+.4f} from psi*)"
    return SectorROA(k, centre, "frozen", P, float(c), r, name, note)


def output_loop(table, k: int, psi: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The discrete closed loop of sector ``k`` under observer-based output feedback, with the
    tilt brake's commanded-attitude proxy as states (the thesis model's
    ``Controller(feedback="output")``, no transport delay).

    z = (x_delta, xhat^-_delta, [sigma], p): :func:`gs_core.design.closed_loop`'s plant, the
    observer's prediction and the integrator, and p = (theta, theta', phi, phi'), the
    attitude the commanded angular accelerations integrate to (with the model's angular drag),
    pulled toward the predicted estimate with the time constant tau = 2 s
    (``gs_core.controller``, docs/design.md "Tilt limit")::

        xhat[k]   = xhat^-[k] + L C (x[k] - xhat^-[k])                  (2.4)
        u[k]      = -K1 xhat[k] - K2 sigma[k]                           (5.2)
        p'        = F p[k] + G u[k]           (the integration of u2, u3 over dt)
        p[k+1]    = (1 - dt / tau) p' + (dt / tau) S xhat^-[k+1]

    Parameters
    ----------
    table : GainTable
        A thesis-model table.
    k : int
        Sector index.
    psi : float, optional
        Hover yaw of the plant, rad (default psi*_k).

    Returns
    -------
    A_cl : ndarray, shape (n, n)
        n = 12 + 12 + (4 for PI) + 4.
    U : ndarray, shape (4, n)
        The input deviation u - u_ss = U z.
    init : ndarray, shape (n, 12)
        z0 = init @ d for the plant's initial error d when the estimate starts from the first
        measurement (positions and yaw measured, the rest 0: xhat = C' C d, p = its attitude 0).
    """
    from .controller import _ATT_TAU
    from .design import closed_loop
    from .model import C_OUT

    _, psi = _sector(table, k, psi)
    K, L, dt = table.K[k], table.L[k], table.dt
    if L.shape != (NX, NY):
        raise ValueError(f"output feedback: L of shape (12, 4) expected, got {L.shape}")
    Ad, Bd = _plant(table, psi)
    M = closed_loop(Ad, Bd, K, L, dt)
    n0 = M.shape[0]                      # (x, xhat^-, [sigma])
    pi = K.shape[1] == NX + NY
    n = n0 + 4
    A = np.zeros((n, n))
    A[:n0, :n0] = M
    LC = L @ C_OUT
    Xh = np.zeros((NX, n))               # xhat[k]
    Xh[:, :NX] = LC
    Xh[:, NX:2 * NX] = np.eye(NX) - LC
    U = -K[:, :NX] @ Xh
    if pi:
        U[:, 2 * NX:2 * NX + NY] -= K[:, NX:]
    ip = n0
    d = table.params.drag
    kp = dt / _ATT_TAU
    Xn = A[NX:2 * NX]                    # xhat^-[k+1]
    for j, (iang, irate, iu, drag) in enumerate(((ITHETA, ITHETAD, 1, d[3]), (IPHI, IPHID, 2, d[4]))):
        ia, ir = ip + 2 * j, ip + 2 * j + 1
        # a = u_i - drag * rate;  angle' = angle + dt rate + dt^2 / 2 a;  rate' = rate + dt a
        acc = U[iu].copy()
        acc[ir] -= drag
        ang = dt * dt / 2.0 * acc
        ang[ia] += 1.0
        ang[ir] += dt
        rate = dt * acc
        rate[ir] += 1.0
        A[ia] = (1.0 - kp) * ang + kp * Xn[iang]
        A[ir] = (1.0 - kp) * rate + kp * Xn[irate]
    init = np.zeros((n, NX))
    init[:NX] = np.eye(NX)
    init[NX:2 * NX] = C_OUT.T @ C_OUT
    return A, U, init


def output_roa(table, k: int, psi: float | None = None, *, w_est: float = 1.0) -> SectorROA:
    """The certified estimate of sector ``k``'s frozen loop under output feedback
    (:func:`output_loop`; module docstring).

    V = z' P z with P from the discrete Lyapunov equation of the loop with, in the
    coordinates (x_delta, e = xhat^- - x, [sigma], p), the LQR's stage cost on (x_delta,
    sigma) and ``w_est`` times the design's Q on e and on p. c: the inputs
    u_ss + U z within the limits of §6.4 and the brake box on p (the brake reads p, not the
    plant's attitude). The bounds are those of the plant's initial error with the estimate
    from the first measurement (``init``).

    Parameters
    ----------
    table : GainTable
    k : int
    psi : float, optional
        Hover yaw of the plant, rad (default psi*_k).
    w_est : float
        Weight of the estimation error and the proxy in the Lyapunov equation (> 0).
    """
    if not (isinstance(w_est, (int, float)) and math.isfinite(w_est) and w_est > 0):
        raise ValueError(f"w_est must be a number > 0, got {w_est!r}")
    centre, psi = _sector(table, k, psi)
    A, U, init = output_loop(table, k, psi)
    n = A.shape[0]
    pi = table.K[k].shape[1] == NX + NY
    d = table.config.design
    Qx = np.diag(d.Q_diag)
    # coordinates z' = (x, e, [sigma], p): z = T z'
    T = np.eye(n)
    T[NX:2 * NX, :NX] = np.eye(NX)
    Qp = np.zeros((n, n))
    xs = list(range(NX)) + (list(range(2 * NX, 2 * NX + NY)) if pi else [])  # (x, [sigma]) in z
    Qp[np.ix_(xs, xs)] = _stage_cost(table, table.K[k])
    Qp[NX:2 * NX, NX:2 * NX] = w_est * Qx
    ip = n - 4
    Qp[ip:, ip:] = w_est * np.diag([d.Q_diag[ITHETA], d.Q_diag[ITHETAD], d.Q_diag[IPHI], d.Q_diag[IPHID]])
    Ti = np.linalg.inv(T)
    try:
        P = lyapunov_matrix(A, Ti.T @ Qp @ Ti)
    except ValueError as e:
        return SectorROA(k, centre, "output", np.eye(n), 0.0, 0.0, "",
                         f"output feedback at psi = {psi:.4f}: {e}", init)
    u_ss = (table.params.g, 0.0, 0.0, 0.0)
    c, r, name = _constrained_level(P, [-U], table.limits, u_ss, table.dt,
                                    brake=((ip, ip + 1), (ip + 2, ip + 3)))
    note = f"observer loop of {n} states, w_est = {w_est:g}"
    return SectorROA(k, centre, "output", P, float(c), r, name, note, init)


def _family(table, k: int, hysteresis: float, n_grid: int):
    """(psi, gain index) pairs of the switched family of sector k (module docstring)."""
    w = table.sector_width
    band = 0.5 * w + hysteresis
    c = float(table.psi_star[k])
    out = []
    for psi in np.linspace(c - band, c + band, n_grid):
        for i in range(table.n_sectors):
            ci = float(table.psi_star[i])
            dev = abs((psi - ci + math.pi) % (2.0 * math.pi) - math.pi)
            if dev <= band + 1e-12:
                out.append((float(psi), i))
    return out, band


def switched_roa(table, k: int, hysteresis: float | None = None, n_grid: int = 7,
                 margin: float = 1e-4, *, retry: bool = True) -> SectorROA:
    """The certified estimate of sector ``k`` under the switched schedule (module docstring).

    Parameters
    ----------
    table : GainTable
    k : int
        Sector index.
    hysteresis : float, optional
        The sector scheduler's h, rad (default: the table's ``schedule.hysteresis``).
    n_grid : int
        Yaw samples across the keep band for the SDP (verification: 3 n_grid - 2).
    margin : float
        Required contraction A S A' <= (1 - margin) S in the SDP.
    retry : bool
        When the verification refuses the SDP's P, solve once more on the verification grid.

    Returns
    -------
    SectorROA
        ``c = 0`` with a ``note`` when the SDP finds no common Lyapunov function or the
        verification refuses it.
    """
    import cvxpy as cp

    _sector(table, k)
    if not (isinstance(n_grid, int) and n_grid >= 2):
        raise ValueError(f"n_grid must be an integer >= 2, got {n_grid!r}")
    h = float(table.meta.get("schedule", {}).get("hysteresis", 0.0)) if hysteresis is None \
        else float(hysteresis)
    if not (math.isfinite(h) and 0.0 <= h < 0.5 * table.sector_width):
        raise ValueError(f"hysteresis must be in [0, psi_tol / 2), got {h}")
    fro = frozen_roa(table, k)
    dt = table.dt
    u_ss = (table.params.g, 0.0, 0.0, 0.0)
    fam, band = _family(table, k, h, n_grid)
    plants = {}

    def loop(psi, i):
        if psi not in plants:
            plants[psi] = _plant(table, psi)
        Ad, Bd = plants[psi]
        return _loop(Ad, Bd, table.K[i], dt)

    As = [loop(p, i) for p, i in fam]
    gains = sorted({i for _, i in fam})
    n = As[0].shape[0]
    ey = np.zeros(n)
    ey[IPSI] = 1.0
    extra = [("yaw band", ey, band)]
    # scaled coordinates z = D^-1 x, D from the frozen ellipsoid, for the solver's conditioning
    S0 = np.linalg.inv(fro.P) * fro.c
    D = np.sqrt(np.diag(S0))
    Di = 1.0 / D
    S0s = Di[:, None] * S0 * Di[None, :]
    S = cp.Variable((n, n), symmetric=True)
    tau = cp.Variable()
    cons = [S >> tau * S0s, tau >= 0]
    for A in As:
        As_ = Di[:, None] * A * D[None, :]
        M = cp.bmat([[(1.0 - margin) * S, As_ @ S], [S @ As_.T, S]])
        cons.append(0.5 * (M + M.T) >> 0)
    Hs = []
    for i in gains:
        H, b = input_halfspaces(table.K[i], table.limits.lower, table.limits.upper, u_ss)
        Hs += [(H[j], b[j]) for j in range(NU)]
    Hs.append((ey, band))
    for hrow, b in Hs:
        hs = hrow * D
        cons.append(hs @ S @ hs <= b ** 2)
    prob = cp.Problem(cp.Maximize(tau), cons)
    note = ""
    try:
        with warnings.catch_warnings():  # "inaccurate" is judged by the verification below
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver="CLARABEL")
    except cp.error.SolverError as e:  # pragma: no cover - solver failure
        note = f"SDP failed: {e}"
    if prob.status not in ("optimal", "optimal_inaccurate") or S.value is None:
        return SectorROA(k, fro.psi_star, "switched", fro.P, 0.0, 0.0, "",
                         note or f"no common Lyapunov function (SDP {prob.status})")
    Sx = D[:, None] * S.value * D[None, :]
    P = np.linalg.inv(0.5 * (Sx + Sx.T))
    P = 0.5 * (P + P.T)
    # independent verification on a denser grid (every gain of the band)
    ver, _ = _family(table, k, h, 3 * n_grid - 2)
    worst = max(float(np.max(np.linalg.eigvalsh(
        (lambda A: A.T @ P @ A - P)(loop(p, i))))) for p, i in ver)
    # strictly negative beyond the rounding of A'PA - P (relative to |P|)
    if worst >= -1e-12 * float(np.linalg.norm(P, 2)):
        if retry and float(tau.value) > 1e-6:
            # the SDP found a P but a yaw between its samples refuses it: once more with the
            # verification grid as the SDP's (bounded: one retry; tau ~ 0 is infeasibility)
            return switched_roa(table, k, h, 3 * n_grid - 2, margin, retry=False)
        return SectorROA(k, fro.psi_star, "switched", P, 0.0, 0.0, "",
                         f"no verified common Lyapunov function (SDP {prob.status}, tau = "
                         f"{float(tau.value):.3g}; on {len(ver)} loops max eig(A'PA - P) = "
                         f"{worst:.3g}, not < 0)")
    c, r, name = _constrained_level(P, [table.K[i] for i in gains], table.limits, u_ss, dt,
                                    extra)
    note = f"SDP {prob.status}, tau = {float(tau.value):.4g}, {len(As)} loops, " \
           f"verified on {len(ver)}"
    return SectorROA(k, fro.psi_star, "switched", P, float(c), r, name, note)


def table_roa(table, *, switched: bool = True, sectors=None, hysteresis: float | None = None
              ) -> dict:
    """Both certified estimates for the sectors of a table (all by default).

    Returns
    -------
    dict
        ``{"frozen": [SectorROA ...], "switched": [SectorROA ...] or []}`` in sector order.
    """
    _check_table(table)
    ks = range(table.n_sectors) if sectors is None else list(sectors)
    out = {"frozen": [frozen_roa(table, k) for k in ks], "switched": []}
    if not switched:
        return out
    if not table.meta.get("yaw_symmetric", False):
        out["switched"] = [switched_roa(table, k, hysteresis) for k in ks]
        return out
    # yaw-symmetric table (docs/design.md §The yaw rotation T(psi)): A_cl of sector k is
    # T^-1 A_cl,0 T with T = T(psi*_k - psi*_0) for every member of the family, K_k = K_0 T,
    # so P_k = T' P_0 T with the same c (T orthogonal): one SDP for the whole table
    from .model import T_yaw

    s0 = switched_roa(table, 0, hysteresis)
    n = s0.P.shape[0]
    for k in ks:
        T = T_yaw(float(table.psi_star[k] - table.psi_star[0]), n)
        out["switched"].append(SectorROA(k, float(table.psi_star[k]), "switched",
                                         T.T @ s0.P @ T, s0.c, s0.rate_box, s0.binding,
                                         s0.note + ("" if k == 0 else
                                                    " (sector 1 rotated by T(psi*))")))
    return out
