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

**Output feedback** (:func:`output_loop`, :func:`output_roa`, ``switched_roa(...,
feedback="output")``): the loop of :func:`gs_core.design.closed_loop` with the observer
(plant, prediction, integrator) and, as four more states, the tilt brake's commanded-attitude
proxy of the controller (what its brake reads instead of the unmeasured attitude); the inputs
U z and the brake box on the proxy bound c, and the bounds are those of a plant error with the
estimate from the first measurement. Frozen: the Lyapunov equation of the centre's loop;
switched: one P for the loops of the keep band with the plant and the observer's model at the
yaw psi and K, L of the sectors held (every ordered pair at a shared yaw: a switching step
corrects with the old L and applies the new K), by the same SDP in the P form (32 states) and
the same verification.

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
    "output_loop", "output_roa", "lyapunov_decrease", "unstable_loop",
    "STATE_NAMES", "SDP_TIME_LIMIT",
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
    yaw : ndarray, shape (m, n), optional
        Switched: the rows y of the yaw deviations (rad) the certificate keeps within the keep
        band (the plant's; with output feedback also the corrected estimate's, which the
        scheduler reads); None for a frozen estimate.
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
    yaw: np.ndarray | None = None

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


def output_loop(table, k: int, psi: float | None = None, *, l_sector: int | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
        Hover yaw of the plant, rad (default psi*_k). The observer predicts with the nonlinear
        model at its own estimate, whose linearisation is the plant's Ad(psi), Bd(psi) (the
        estimate's yaw differs from the plant's by a state of the loop: second order).
    l_sector : int, optional
        The sector whose L corrects the estimate (default ``k``): the controller corrects with
        the L of the gain it held at the previous step and then schedules K on the corrected
        yaw, so at a step where the scheduler switches from sector i to k the loop is
        ``output_loop(table, k, psi, l_sector=i)``.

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
    l_sector = k if l_sector is None else l_sector
    _sector(table, l_sector)
    K, L, dt = table.K[k], table.L[l_sector], table.dt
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


#: per feedback: the SDP's form, its decrease margin and the solvers tried in order (docs/roa.md)
_SWITCHED = {"state": ("S", 1e-4, ("CLARABEL",)),
             "output": ("P", 1e-3, ("CLARABEL", "SCS"))}


#: the bound of one solver call of the switched SDP, s of solver time (Clarabel's
#: ``time_limit``: stopped there it reports ``user_limit`` and the next solver is tried;
#: SCS's ``time_limit_secs``: its iterate goes to the verification). cvxpy's compilation
#: and the solver's setup are not included (docs/roa.md)
SDP_TIME_LIMIT = 300.0

#: options per cvxpy solver for the switched SDP (SCS: bounded; with its default of 10^5
#: iterations it ran more than 13 min on the 32-state problem without an answer)
_SOLVER_OPTIONS = {"CLARABEL": {"time_limit": SDP_TIME_LIMIT},
                   "SCS": {"max_iters": 5000, "eps_abs": 1e-7, "eps_rel": 1e-7,
                           "time_limit_secs": SDP_TIME_LIMIT}}


def _switched_loops(table, k: int, h: float, n_grid: int, feedback: str):
    """The loops of sector k's switched family (:func:`_family`) as they run in the controller.

    Returns
    -------
    loops : list of (psi, i_K, i_L, A, U)
        Plant yaw (rad), the sector of the gain K and of the observer gain L (``i_L = i_K``
        with state feedback), the loop matrix and the input deviation u - u_ss = U z. With
        output feedback every ordered pair (i_L, i_K) of the gains held at psi: the step at
        which the scheduler switches corrects with the old L and applies the new K.
    band : float
        The keep band's half width, rad.
    """
    fam, band = _family(table, k, h, n_grid)
    loops = []
    if feedback == "state":
        plants = {}
        for psi, i in fam:
            if psi not in plants:
                plants[psi] = _plant(table, psi)
            Ad, Bd = plants[psi]
            loops.append((psi, i, i, _loop(Ad, Bd, table.K[i], table.dt), -table.K[i]))
        return loops, band
    by_psi: dict = {}
    for psi, i in fam:
        by_psi.setdefault(psi, []).append(i)
    for psi, held in by_psi.items():
        for i_k in held:
            for i_l in held:
                A, U, _ = output_loop(table, i_k, psi, l_sector=i_l)
                loops.append((psi, i_k, i_l, A, U))
    return loops, band


def _yaw_rows(table, n: int, feedback: str, l_sectors) -> np.ndarray:
    """Rows y (m, n) of the yaw deviations a switched certificate keeps within the band: the
    plant's yaw and, with output feedback, the corrected estimate's the scheduler reads
    (x^ = L C x + (I - L C) x^-, for every L of the family)."""
    from .model import C_OUT

    ey = np.zeros(n)
    ey[IPSI] = 1.0
    rows = [ey]
    if feedback == "output":
        for i in sorted(set(l_sectors)):
            LC = table.L[i] @ C_OUT
            r = np.zeros(n)
            r[:NX] = LC[IPSI]
            r[NX:2 * NX] = -LC[IPSI]
            r[NX + IPSI] += 1.0
            rows.append(r)
    return np.array(rows)


def unstable_loop(loops) -> tuple | None:
    """The least stable loop of a switched family when one is not Schur stable.

    A common Lyapunov function (P > 0, A' P A - P < 0 for every loop) needs every loop to be
    Schur stable: one loop with spectral radius >= 1 refuses the family before any SDP.

    Parameters
    ----------
    loops : iterable of (psi, i_K, i_L, A, U)
        As :func:`_switched_loops` returns them (psi in rad, A of shape (n, n)).

    Returns
    -------
    (psi, i_K, i_L, rho) or None
        The loop of the largest spectral radius rho when rho >= 1; None when every loop is
        Schur stable.
    """
    worst = None
    for psi, i_k, i_l, A, _ in loops:
        rho = float(np.max(np.abs(np.linalg.eigvals(_square("A", A)))))
        if worst is None or rho > worst[3]:
            worst = (float(psi), int(i_k), int(i_l), rho)
    return worst if worst is not None and worst[3] >= 1.0 else None


def lyapunov_decrease(P: np.ndarray, loops) -> float:
    """The verification of a common Lyapunov function: max over the loops of
    max eig(A' P A - P), relative to |P|_2; P certifies the family iff P > 0 and this is
    < -1e-12 (negative beyond the rounding of A' P A - P).

    Parameters
    ----------
    P : ndarray, shape (n, n)
        Symmetric.
    loops : iterable of ndarray, shape (n, n)
        The loop matrices A_j.

    Returns
    -------
    float
        The worst relative eigenvalue; ``inf`` when P is not positive definite.
    """
    P = _square("P", P)
    P = 0.5 * (P + P.T)
    if np.min(np.linalg.eigvalsh(P)) <= 0.0:
        return math.inf
    nrm = float(np.linalg.norm(P, 2))
    return max(float(np.max(np.linalg.eigvalsh(A.T @ P @ A - P))) for A in loops) / nrm


def _common_lyapunov(As, rows, S0, margin: float, form: str, solver: str, scale: str):
    """One SDP for a common P of the loops ``As`` whose level set {z' P z <= 1} satisfies the
    half-spaces ``rows`` ((h, b) with |h z| <= b) and contains the largest multiple
    sqrt(tau) of the reference ellipsoid {z' S0^-1 z <= 1} (the frozen one).

    In coordinates scaled by the reference ellipsoid, z = W w (``scale``: ``"diag"``,
    W = diag(sqrt(diag S0)); ``"chol"``, W W' = S0, the reference a unit ball):

    - form ``"S"`` (S = P^-1): maximise tau, [[(1 - margin) S, A S], [S A', S]] >= 0,
      h S h' <= b^2, S >= tau S0 (blocks of 2n);
    - form ``"P"``: minimise t = 1 / tau, A' P A <= (1 - margin) P, h Y h' <= b^2 with one
      Y >= P^-1 ([[Y, I], [I, P]] >= 0; exact, Y = P^-1 is feasible), P <= t S0^-1 (blocks
      of n and one of 2n; the same problem in P: for the 32 states of output feedback the S
      form's 64 x 64 block per loop failed in Clarabel after 6 minutes).

    Returns
    -------
    (P or None, tau, status)
        P in the original coordinates (unverified).
    """
    import cvxpy as cp

    n = S0.shape[0]
    if scale == "diag":
        D = np.sqrt(np.diag(S0))
        Di = 1.0 / D
        S0s = Di[:, None] * S0 * Di[None, :]
        Ws = [Di[:, None] * A * D[None, :] for A in As]
        hs = [(h * D, b) for h, b in rows]
    else:
        W = np.linalg.cholesky(0.5 * (S0 + S0.T))
        Wi = np.linalg.inv(W)
        S0s = np.eye(n)
        Ws = [Wi @ A @ W for A in As]
        hs = [(h @ W, b) for h, b in rows]
    X = cp.Variable((n, n), symmetric=True)
    tv = cp.Variable()
    if form == "S":
        cons = [X >> tv * S0s, tv >= 0]
        for A in Ws:
            M = cp.bmat([[(1.0 - margin) * X, A @ X], [X @ A.T, X]])
            cons.append(0.5 * (M + M.T) >> 0)
        for h, b in hs:
            cons.append(h @ X @ h <= b ** 2)
        prob = cp.Problem(cp.Maximize(tv), cons)
    else:
        cons = [X << tv * np.linalg.inv(S0s), X >> 1e-9 * np.eye(n)]
        for A in Ws:
            M = A.T @ X @ A - (1.0 - margin) * X
            cons.append(0.5 * (M + M.T) << 0)
        # h P^-1 h' <= b^2 for every row through one Y >= P^-1 ([[Y, I], [I, P]] >= 0, exact:
        # Y = P^-1 is feasible) instead of one (n + 1)-block per row
        Y = cp.Variable((n, n), symmetric=True)
        cons.append(cp.bmat([[Y, np.eye(n)], [np.eye(n), X]]) >> 0)
        for h, b in hs:
            cons.append(h @ Y @ h <= b ** 2)
        prob = cp.Problem(cp.Minimize(tv), cons)
    with warnings.catch_warnings():  # "inaccurate" is judged by the verification
        warnings.simplefilter("ignore", UserWarning)
        prob.solve(solver=solver, **_SOLVER_OPTIONS.get(solver, {}))
    if prob.status not in ("optimal", "optimal_inaccurate") or X.value is None:
        return None, 0.0, str(prob.status)
    Xv = 0.5 * (X.value + X.value.T)
    if scale == "diag":
        Xx = D[:, None] * Xv * D[None, :] if form == "S" else Di[:, None] * Xv * Di[None, :]
    else:
        Xx = W @ Xv @ W.T if form == "S" else Wi.T @ Xv @ Wi
    if form == "S":
        tau = float(tv.value)
        P = np.linalg.inv(0.5 * (Xx + Xx.T))
    else:
        tau = 1.0 / float(tv.value) if tv.value > 0 else math.inf
        P = Xx
    return 0.5 * (P + P.T), tau, str(prob.status)


def switched_roa(table, k: int, hysteresis: float | None = None, n_grid: int = 7,
                 margin: float | None = None, *, feedback: str = "state",
                 solvers: tuple | None = None, retry: bool = True) -> SectorROA:
    """The certified estimate of sector ``k`` under the switched schedule (module docstring).

    One P common to every loop of the keep band psi*_k +- (psi_tol / 2 + h): the plant
    linearised at psi (yaw samples) under every gain the sector scheduler may hold there.
    ``feedback="state"``: the loops Ad(psi) - Bd K_i (z = (x_delta, [sigma])).
    ``feedback="output"``: the loops of :func:`output_loop` (plant, observer prediction,
    [sigma], brake proxy; 32 states for PI), the plant and the observer's model at psi (the
    observer predicts with the nonlinear model at its own estimate), K and L those of the
    sectors held (every ordered pair at a yaw two sectors share: a switching step corrects
    with the old L). A family with a loop that is not Schur stable (:func:`unstable_loop`,
    on the verification grid; e.g. a band beyond delta_crit) has none and is refused before
    any SDP. Otherwise found by an SDP (:func:`_common_lyapunov`; cvxpy; each solver call
    bounded by :data:`SDP_TIME_LIMIT` s of solver time) in coordinates scaled by the frozen
    estimate (:func:`frozen_roa` or :func:`output_roa`), **verified independently** by
    :func:`lyapunov_decrease` on 3 n_grid - 2 yaw samples, c from the verified P
    (:func:`_constrained_level`: the inputs of every loop, the brake box (on the proxy p with
    output feedback) and the yaw rows of :func:`_yaw_rows` within the band).

    Parameters
    ----------
    table : GainTable
    k : int
        Sector index.
    hysteresis : float, optional
        The sector scheduler's h, rad (default: the table's ``schedule.hysteresis``).
    n_grid : int
        Yaw samples across the keep band for the SDP (verification: 3 n_grid - 2).
    margin : float, optional
        Required contraction A' P A <= (1 - margin) P in the SDP (default 1e-4 for state,
        1e-3 for output feedback: at 1e-4 the 32-state P is refused by the verification).
    feedback : {"state", "output"}
    solvers : tuple of str, optional
        cvxpy solvers in order: the next one is tried when a solver fails (an error, its
        time limit, or no solution without a certificate of infeasibility); default
        ("CLARABEL",) for state, ("CLARABEL", "SCS") for output feedback.
    retry : bool
        When no solver's P is verified, solve once more on the verification grid.

    Returns
    -------
    SectorROA
        ``kind`` ``"switched"`` or ``"switched_output"`` (with ``init`` as
        :func:`output_roa`'s). ``c = 0`` with a ``note`` when the SDP finds no common
        Lyapunov function or the verification refuses every P found: never an unverified c.
    """
    import cvxpy as cp

    _sector(table, k)
    if feedback not in _SWITCHED:
        raise ValueError(f"feedback must be 'state' or 'output', got {feedback!r}")
    if not (isinstance(n_grid, int) and n_grid >= 2):
        raise ValueError(f"n_grid must be an integer >= 2, got {n_grid!r}")
    h = float(table.meta.get("schedule", {}).get("hysteresis", 0.0)) if hysteresis is None \
        else float(hysteresis)
    if not (math.isfinite(h) and 0.0 <= h < 0.5 * table.sector_width):
        raise ValueError(f"hysteresis must be in [0, psi_tol / 2), got {h}")
    form, margin0, solvers0 = _SWITCHED[feedback]
    margin = margin0 if margin is None else float(margin)
    if not (math.isfinite(margin) and 0.0 <= margin < 1.0):
        raise ValueError(f"margin must be in [0, 1), got {margin}")
    solvers = solvers0 if solvers is None else tuple(solvers)
    out = feedback == "output"
    kind = "switched_output" if out else "switched"
    fro = output_roa(table, k) if out else frozen_roa(table, k)
    init = fro.init
    dt = table.dt
    u_ss = (table.params.g, 0.0, 0.0, 0.0)
    loops, band = _switched_loops(table, k, h, n_grid, feedback)
    n = loops[0][3].shape[0]

    def refused(P, note):
        return SectorROA(k, fro.psi_star, kind, P, 0.0, 0.0, "", note, init)

    if fro.c <= 0.0:
        return refused(fro.P, f"no frozen estimate to scale by: {fro.note}")
    Us = dict(sorted({(ik, il): U for _, ik, il, _, U in loops}.items()))
    yaw = _yaw_rows(table, n, feedback, [il for _, _, il, _, _ in loops])
    rows = []
    for U in Us.values():
        H, b = input_halfspaces(-U, table.limits.lower, table.limits.upper, u_ss)
        rows += [(H[j], b[j]) for j in range(NU)]
    rows += [(y, band) for y in yaw]
    S0 = np.linalg.inv(fro.P) * fro.c
    ver, _ = _switched_loops(table, k, h, 3 * n_grid - 2, feedback)
    bad = unstable_loop(ver)
    if bad is not None:
        psi, i_k, i_l, rho = bad
        return refused(fro.P, "no common Lyapunov function can exist: the loop at psi = "
                              f"{psi:.4f} rad ({psi - fro.psi_star:+.4f} from psi*) with K of "
                              f"sector {i_k + 1}" + (f", L of sector {i_l + 1}" if out else "")
                       + f" is unstable (spectral radius {rho:.6f} >= 1; band +- {band:.3f} rad)")
    tried, best_tau = [], 0.0
    for solver in solvers:
        try:
            P, tau, status = _common_lyapunov([A for *_, A, _ in loops], rows, S0, margin, form,
                                              solver, "chol" if out else "diag")
        except cp.error.SolverError as e:
            tried.append(f"{solver}: failed ({e})")
            continue
        if P is None:
            tried.append(f"{solver}: {status}")
            if status.startswith("infeasible"):
                break  # a certified infeasibility: no other solver can do better
            continue
        best_tau = max(best_tau, tau)
        worst = lyapunov_decrease(P, [A for *_, A, _ in ver])
        if worst < -1e-12:
            extra = [("yaw band", y, band) for y in yaw]
            if out:
                extra[1:] = [("yaw band (estimate)", y, band) for y in yaw[1:]]
            ip = n - 4
            c, r, name = _constrained_level(
                P, [-U for U in Us.values()], table.limits, u_ss, dt, extra,
                **({"brake": ((ip, ip + 1), (ip + 2, ip + 3))} if out else {}))
            note = f"SDP {status}" + (f" ({solver})" if out else "") + \
                f", tau = {tau:.4g}, {len(loops)} loops, verified on {len(ver)}"
            if out:
                note += f" (max eig(A'PA - P) / |P| = {worst:.3g}, margin {margin:g})"
            return SectorROA(k, fro.psi_star, kind, P, float(c), r, name, note, init, yaw)
        tried.append(f"{solver}: SDP {status}, tau = {tau:.3g}; on {len(ver)} loops "
                     f"max eig(A'PA - P) / |P| = {worst:.3g}, not < 0")
        break  # a P refused between the samples: the retry below, not a less accurate solver
    if retry and best_tau > 1e-6:
        # the SDP found a P but a yaw between its samples refuses it: once more with the
        # verification grid as the SDP's (bounded: one retry; tau ~ 0 is infeasibility)
        return switched_roa(table, k, h, 3 * n_grid - 2, margin, feedback=feedback,
                            solvers=solvers, retry=False)
    found = "" if any("max eig" in t for t in tried) else "found "
    return refused(fro.P, f"no {'verified ' if not found else ''}common Lyapunov function "
                          f"{found}(" + "; ".join(tried) + ")")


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
                                                    " (sector 1 rotated by T(psi*))"),
                                         yaw=None if s0.yaw is None else s0.yaw @ T))
    return out
