"""Offline design (needs scipy and python-control; the runtime never imports this module).

For each linearisation yaw psi* the core's fixed step dt is designed for directly:

1. ZOH discretisation Ad, Bd of A(psi*), B (4.9)-(4.10).
2. P control: discrete LQR of (Ad, Bd) with Q, R of (5.1).
   PI control: discrete LQR of the sampled integral-augmented system (2.16)/(5.3) with the
   cost (5.4),
   sigma[k+1] = sigma[k] + dt (y[k] - r[k]), with Q_xi = diag(Q, w_sigma I4).
3. Observer gain L in current-estimator form (x^ = x^- + L (y - C x^-), predict with the
   nonlinear model between samples): steady-state discrete Kalman gain (§6.5) or pole placement
   ``factor`` times faster than the P-design's closed-loop poles (observer (2.4)).
4. Checks and margins: controllability and observability ranks, the rank condition (2.17),
   stability of the continuous LQR closed loop and of the discrete closed loop with and without
   the observer (spectral radius), and delta_crit, the largest frozen yaw deviation
   |psi - psi*| for which plant A(psi) under the design at psi* stays stable.

The design model is (4.4) (the thesis, default) or, with a
:class:`gs_core.vehicle_profile.VehicleProfile`, the profile model of
:mod:`gs_core.profile_model` (attitude setpoints through the autopilot's lag, y (6,)); one
implementation serves both through the model interface (``linearise``, ``C_meas``,
``n_delay``). For the profile model every closed-loop check includes the transport delay
(``n_delay`` steps) and the controller's state predictor (:func:`closed_loop`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import functools
import warnings

import control
import numpy as np
import scipy.linalg
from threadpoolctl import threadpool_limits

from .config import Config
import json

from .model import C_OUT, NU, NX, NY, T_yaw, ThesisModel, augment_pi
from .profile_model import ProfileModel
from .table import GainTable
from .vehicle_profile import VehicleProfile

__all__ = [
    "discretise", "PointDesign", "design_point", "closed_loop", "spectral_radius",
    "structural_checks", "critical_yaw_deviation", "build_table",
    "SectorReport", "design_model", "delay_margin",
]


#: how close (z-plane) every placed observer pole must be to its requested one
PLACE_TOL = 1e-4


def design_model(cfg: Config, profile: VehicleProfile | None = None):
    """The design model: (4.4) without a profile, else the profile model at ``cfg.design.dt``."""
    if profile is None:
        return ThesisModel(cfg.params)
    return ProfileModel(cfg.params, profile, cfg.design.dt)


def _profile_key(profile: VehicleProfile | None) -> str | None:
    """A hashable stand-in for a profile (its ``fit`` dict makes it unhashable)."""
    return None if profile is None else json.dumps(profile.to_dict(), sort_keys=True)


def _profile_of(key: str | None) -> VehicleProfile | None:
    return None if key is None else VehicleProfile.from_dict(json.loads(key))


def _single_threaded(fn):
    """Run ``fn`` with one BLAS thread: for these 12-28 state matrices OpenBLAS' threads can
    cost far more than the arithmetic under load (docs/design.md, "Numerics")."""

    @functools.wraps(fn)
    def wrapper(*a, **kw):
        with threadpool_limits(1, user_api="blas"):
            return fn(*a, **kw)

    return wrapper


def discretise(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation of (A, B) at step dt (matrix exponential)."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = scipy.linalg.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def _augment_discrete(Ad: np.ndarray, Bd: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Sampled (2.16): [[Ad, 0], [dt C, I]], [[Bd], [0]]."""
    Aa = np.eye(NX + NY)
    Aa[:NX, :NX] = Ad
    Aa[NX:, :NX] = dt * C_OUT
    Ba = np.zeros((NX + NY, NU))
    Ba[:NX] = Bd
    return Aa, Ba


@dataclass(frozen=True)
class PointDesign:
    """One point design at psi*: gains and the matrices they were designed on."""

    psi: float
    K: np.ndarray        # (4, 12) P or (4, 16) PI
    L: np.ndarray        # (12, 4), current-estimator form
    Ad: np.ndarray
    Bd: np.ndarray
    K_p: np.ndarray      # the P design (reference poles for the "place" observer)
    n_delay: int = 0     # transport delay the closed-loop checks include, steps
    C_meas: np.ndarray = field(default_factory=lambda: C_OUT)  # measured outputs


def _observer_gain(cfg: Config, Ad: np.ndarray, K_p: np.ndarray, Bd: np.ndarray,
                   C: np.ndarray = C_OUT) -> np.ndarray:
    dt = cfg.design.dt
    ob = cfg.observer
    if ob.method == "kalman":
        # process noise: accelerations (6) entering as a ZOH input, like u
        # plus a direct random walk of the measured coordinates (x, y, z, psi), pos_std per step,
        # which lets the filter absorb an offset in position rather than in velocity and tilt
        G = np.zeros((NX, 10))
        G[:6, :6] = 0.5 * dt * dt * np.eye(6)
        G[6:, :6] = dt * np.eye(6)
        G[[0, 1, 2, 5], 6:] = np.eye(4)
        QN = np.diag(np.concatenate([np.square(ob.accel_std), np.square(ob.pos_std)]))
        std = ob.meas_std if C.shape[0] == NY else \
            ob.meas_std[:3] + (ob.meas_std[3],) * 3  # profile model: roll, pitch std = yaw's
        RN = np.diag(np.square(std))
        _, P, _ = control.dlqe(Ad, G, C, QN, RN)  # P: prior (predicted) covariance
        S = C @ P @ C.T + RN
        return np.linalg.solve(S, C @ P).T  # L = P C^T S^-1
    # pole placement of (I - L C) Ad at ``factor`` times the P closed loop's poles (continuous-
    # time equivalent: z_obs = exp(factor ln(z))); ``factor_profile`` for the profile model
    # (y of 6: its soft controller's poles). MIMO placement is not unique.
    factor = ob.factor if C.shape[0] == NY else ob.factor_profile
    z = np.linalg.eigvals(Ad - Bd @ K_p)
    z_obs = np.exp(factor * np.log(z.astype(complex)))
    CA = C @ Ad
    with warnings.catch_warnings():
        # scipy's YT robustness iteration may stop early on repeated poles; the poles are
        # still placed, which is checked below
        warnings.filterwarnings("ignore", message="Convergence was not reached", category=UserWarning)
        L = np.asarray(control.place(Ad.T, CA.T, z_obs)).T
    got = np.linalg.eigvals((np.eye(NX) - L @ C) @ Ad)
    # each requested pole within PLACE_TOL of a placed one: the poles come in pairs (x and y
    # alike), and a double eigenvalue moves by about the square root of the rounding error
    # (scipy 1.17 places 0.989484 as 0.989475: 1e-5 in z, 1e-3 rad/s at dt = 10 ms)
    miss = max(max(float(np.min(np.abs(got - p))) for p in z_obs),
               max(float(np.min(np.abs(z_obs - g))) for g in got))
    if not miss <= PLACE_TOL:
        raise ValueError(f"observer pole placement failed to place the requested poles "
                         f"(off by {miss:.2g}, tolerance {PLACE_TOL:g})")
    return L


def _output_rotation(psi: float, ny: int = NY) -> np.ndarray:
    """T_y(psi): rotates the (x, y) outputs by -psi, as T_yaw does the states."""
    c, s = math.cos(psi), math.sin(psi)
    Ty = np.eye(ny)
    Ty[:2, :2] = [[c, s], [-s, c]]
    return Ty


@functools.lru_cache(maxsize=8)
def _placed_gain_at_zero(cfg: Config, profile_key: str | None = None) -> np.ndarray:
    return design_point(0.0, cfg, _profile_of(profile_key)).L


@_single_threaded
def design_point(psi: float, cfg: Config, profile: VehicleProfile | None = None) -> PointDesign:
    """Discrete LQR (P or PI) and observer gains for hover at yaw psi (rad), for the thesis
    model (4.4) or, with ``profile``, the profile model (:mod:`gs_core.profile_model`; the
    gains are those of the delay-free model, the controller predicts over the delay)."""
    d = cfg.design
    model = design_model(cfg, profile)
    C = model.C_meas
    A, B = model.linearise(psi)
    Ad, Bd = discretise(A, B, d.dt)
    Q = np.diag(d.Q_diag)
    R = np.diag(d.wu if profile is None else d.wu_profile)
    K_p, _, _ = control.dlqr(Ad, Bd, Q, R)
    if d.control == "pi":
        Aa, Ba = _augment_discrete(Ad, Bd, d.dt)
        Qa = scipy.linalg.block_diag(Q, d.w_sigma * np.eye(NY))
        K, _, _ = control.dlqr(Aa, Ba, Qa, R)
    else:
        K = K_p
    if cfg.observer.method == "place" and psi != 0.0 and cfg.params.k1 == cfg.params.k2:
        # placement is not unique: place once at psi* = 0 and transport the gain with the exact
        # yaw rotation L(psi) = T(psi)^-1 L(0) T_y(psi), so the table is continuous in psi
        ny = C.shape[0]
        L = np.linalg.inv(T_yaw(psi)) @ _placed_gain_at_zero(cfg, _profile_key(profile)) \
            @ _output_rotation(psi, ny)
    else:
        L = _observer_gain(cfg, Ad, K_p, Bd, C)
    return PointDesign(float(psi), np.asarray(K), np.asarray(L), Ad, Bd, np.asarray(K_p),
                       n_delay=model.n_delay, C_meas=C)


def closed_loop(Ad_plant: np.ndarray, Bd: np.ndarray, K: np.ndarray, L: np.ndarray | None,
                dt: float, *, C: np.ndarray = C_OUT, n_delay: int = 0,
                n_predict: int | None = None) -> np.ndarray:
    """Discrete closed-loop matrix of plant (Ad_plant, Bd) under gains K (and observer L).

    The observer predicts with the plant's own model (the nonlinear observer's model is
    exact) and corrects in current-estimator form with the measured outputs ``C``.

    With a transport delay of ``n_delay`` steps the plant applies the input computed
    ``n_delay`` steps earlier; the controller (:class:`gs_core.controller.Controller`) keeps
    its last ``n_predict`` (default ``n_delay``) inputs, lets the observer predict with the
    one the plant applies now, and computes u from the estimate predicted over them::

        x[k+1]   = Ad x[k] + Bd u[k - n_delay]
        x^[k]    = x^-[k] + L C (x[k] - x^-[k])
        x_p[k]   = Ad^n x^[k] + sum_j Ad^(n-1-j) Bd u[k - n + j]        (n = n_predict)
        u[k]     = -K1 x_p[k] - K2 sigma[k],   sigma[k+1] = sigma[k] + dt C_OUT x[k]
        x^-[k+1] = Ad x^[k] + Bd u[k - n]

    ``n_predict != n_delay`` is a mismatched delay (see :func:`delay_margin`). State order:
    (x, [x^-], [sigma], u[k - nb] .. u[k - 1]) with nb = max(n_delay, n_predict).
    """
    n_predict = n_delay if n_predict is None else int(n_predict)
    pi = K.shape[1] == NX + NY
    K1 = K[:, :NX]
    nb = max(n_delay, n_predict)
    io = NX if L is not None else None              # x^- block
    isg = NX * (2 if L is not None else 1)           # sigma block
    ib = isg + (NY if pi else 0)                     # input buffer, oldest first
    n = ib + NU * nb
    I = np.eye(NX)

    def buf(j: int) -> slice:  # u[k - nb + j]
        return slice(ib + NU * j, ib + NU * (j + 1))

    # x^[k] as a row block over the closed-loop state
    Xh = np.zeros((NX, n))
    if L is None:
        Xh[:, :NX] = I
    else:
        LC = L @ C
        Xh[:, :NX] = LC
        Xh[:, io:io + NX] = I - LC
    # x_p[k]: predict x^[k] over n_predict buffered inputs
    Xp = Xh.copy()
    for j in range(n_predict):
        Xp = Ad_plant @ Xp
        Xp[:, buf(nb - n_predict + j)] += Bd
    U = -K1 @ Xp
    if pi:
        U[:, isg:isg + NY] -= K[:, NX:]

    def applied(lag: int) -> np.ndarray:  # the input computed ``lag`` steps ago
        if lag == 0:
            return U
        E = np.zeros((NU, n))
        E[:, buf(nb - lag)] = np.eye(NU)
        return E

    M = np.zeros((n, n))
    M[:NX, :NX] = Ad_plant
    M[:NX] += Bd @ applied(n_delay)
    if L is not None:
        M[io:io + NX] = Ad_plant @ Xh + Bd @ applied(n_predict)
    if pi:
        M[isg:isg + NY, :NX] = dt * C_OUT
        M[isg:isg + NY, isg:isg + NY] = np.eye(NY)
    for j in range(nb - 1):
        M[buf(j)] = 0.0
        M[buf(j), buf(j + 1)] = np.eye(NU)
    if nb:
        M[buf(nb - 1)] = U
    return M


def spectral_radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


@_single_threaded
def structural_checks(psi: float, cfg: Config, profile: VehicleProfile | None = None) -> dict:
    """Ranks of controllability (12), observability (12, with the model's measured outputs),
    (2.17) (16) and of the augmented PI pair (16), continuous and discrete, at hover yaw psi."""
    model = design_model(cfg, profile)
    C = model.C_meas
    A, B = model.linearise(psi)
    Ad, Bd = discretise(A, B, cfg.design.dt)
    Aa, Ba = augment_pi(A, B)
    Aad, Bad = _augment_discrete(Ad, Bd, cfg.design.dt)
    rank = np.linalg.matrix_rank
    return {
        "ctrb": _pbh_rank(A, B),
        "obsv": _pbh_rank(A.T, C.T),
        "rank_2_17": int(rank(np.block([[A, B], [C_OUT, np.zeros((NY, NU))]]))),
        "ctrb_pi": _pbh_rank(Aa, Ba),
        "ctrb_d": _pbh_rank(Ad, Bd),
        "obsv_d": _pbh_rank(Ad.T, C.T),
        "ctrb_pi_d": _pbh_rank(Aad, Bad),
    }


def _pbh_rank(A: np.ndarray, B: np.ndarray) -> int:
    """Controllable rank by the Popov-Belevitch-Hautus test: n minus the largest rank deficit
    of [A - lambda I, B] over the eigenvalues lambda of A (n when (A, B) is controllable).
    Equivalent to the rank of the Kalman matrix [B, AB, ..] but well conditioned when A has
    fast modes (the profile model's wn^2 ~ 64: A^15 B spans 25 decades)."""
    n = A.shape[0]
    deficit = 0
    for lam in np.linalg.eigvals(A):
        M = np.hstack([A - lam * np.eye(n), B])
        deficit = max(deficit, n - int(np.linalg.matrix_rank(M)))
    return n - deficit


def _continuous_abscissa(psi: float, cfg: Config, profile: VehicleProfile | None = None) -> float:
    """Spectral abscissa of the continuous LQR closed loop with the same Q, R (thesis §2.4;
    delay-free)."""
    d = cfg.design
    A, B = design_model(cfg, profile).linearise(psi)
    Q = np.diag(d.Q_diag)
    R = np.diag(d.wu if profile is None else d.wu_profile)
    if d.control == "pi":
        Aa, Ba = augment_pi(A, B)
        Qa = scipy.linalg.block_diag(Q, d.w_sigma * np.eye(NY))
        Kc, _, _ = control.lqr(Aa, Ba, Qa, R)
        return float(np.max(np.linalg.eigvals(Aa - Ba @ Kc).real))
    Kc, _, _ = control.lqr(A, B, Q, R)
    return float(np.max(np.linalg.eigvals(A - B @ Kc).real))


@_single_threaded
def critical_yaw_deviation(design: PointDesign, cfg: Config, feedback: str,
                           step: float = 0.005, tol: float = 1e-4,
                           profile: VehicleProfile | None = None) -> float:
    """delta_crit: the largest |psi - psi*| for which the frozen closed loop of plant A(psi)
    under the design at psi* is stable (spectral radius < 1), for ``feedback`` in
    ``{"state", "output"}``, the transport delay and predictor included for the profile model.
    Returns pi when stable for every deviation."""
    L = design.L if feedback == "output" else None
    model = design_model(cfg, profile)

    def stable(delta: float) -> bool:
        for sgn in (1.0, -1.0):
            A, B = model.linearise(design.psi + sgn * delta)
            Ad, _ = discretise(A, B, cfg.design.dt)
            if spectral_radius(closed_loop(Ad, design.Bd, design.K, L, cfg.design.dt,
                                           C=design.C_meas, n_delay=design.n_delay)) >= 1.0:
                return False
        return True

    lo = 0.0
    if not stable(lo):
        return 0.0
    hi = None
    d = step
    while d <= math.pi:
        if not stable(d):
            hi = d
            break
        lo = d
        d += step
    if hi is None:
        return math.pi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return lo


@dataclass(frozen=True)
class SectorReport:
    """Per-sector design summary printed by ``gsq design``."""

    k: int
    psi_star: float
    rho_state: float       # spectral radius, discrete closed loop, state feedback
    rho_output: float      # ... with the observer
    rho_observer: float    # spectral radius of the observer error (I - L C) Ad
    abscissa_cont: float   # spectral abscissa of the continuous LQR closed loop
    ranks: dict


def _report(k: int, pd: PointDesign, cfg: Config, profile: VehicleProfile | None = None) -> SectorReport:
    dt = cfg.design.dt
    kw = {"C": pd.C_meas, "n_delay": pd.n_delay}
    return SectorReport(
        k=k,
        psi_star=pd.psi,
        rho_state=spectral_radius(closed_loop(pd.Ad, pd.Bd, pd.K, None, dt, **kw)),
        rho_output=spectral_radius(closed_loop(pd.Ad, pd.Bd, pd.K, pd.L, dt, **kw)),
        rho_observer=spectral_radius((np.eye(NX) - pd.L @ pd.C_meas) @ pd.Ad),
        abscissa_cont=_continuous_abscissa(pd.psi, cfg, profile),
        ranks=structural_checks(pd.psi, cfg, profile),
    )


@_single_threaded
def delay_margin(design: PointDesign, cfg: Config, feedback: str = "output",
                 max_extra: int = 100) -> dict:
    """How far the plant's delay may differ from the design's before the discrete closed loop
    (predictor over ``design.n_delay`` steps) goes unstable.

    Returns
    -------
    dict
        ``{"longer": s, "shorter": s}``: the largest extra (resp. missing) plant delay, in
        seconds, for which the spectral radius stays below 1 (searched in steps of dt up to
        ``max_extra`` steps; ``math.inf`` when stable over the whole search).
    """
    dt = cfg.design.dt
    L = design.L if feedback == "output" else None
    n = design.n_delay

    def ok(n_plant: int) -> bool:
        return spectral_radius(closed_loop(design.Ad, design.Bd, design.K, L, dt, C=design.C_meas,
                                           n_delay=n_plant, n_predict=n)) < 1.0

    out = {}
    for name, sgn, lim in (("longer", 1, max_extra), ("shorter", -1, n)):
        m = 0
        while m < lim and ok(n + sgn * (m + 1)):
            m += 1
        out[name] = math.inf if (m == lim and name == "longer") else m * dt
    return out


def _n_sectors(width: float) -> int:
    n = round(2.0 * math.pi / width)
    if n < 1 or abs(n * width - 2.0 * math.pi) > 0.01:
        raise ValueError(
            f"sector width {width:.6g} rad does not divide 2 pi (2 pi / width = "
            f"{2 * math.pi / width:.4f}); choose 2 pi / n, e.g. {2 * math.pi / max(n, 1):.6f}")
    return n


@_single_threaded
def build_table(cfg: Config, sector_width: float | None = None, *, psi_fixed: float = 0.0,
                progress=None, profile: VehicleProfile | None = None
                ) -> tuple[GainTable, list[SectorReport]]:
    """Design every sector of (6.1) and return the table with a per-sector report.

    Parameters
    ----------
    cfg : Config
    profile : VehicleProfile, optional
        Design for a vehicle flown through attitude setpoints with this inner loop (the profile
        model of :mod:`gs_core.profile_model`); default: the thesis model (4.4). The table's
        metadata records ``model = {"kind": ..., "profile": ...}``.
    sector_width : float, optional
        Width of the sectors, rad; default ``cfg.design.psi_tol``. Must be 2 pi / n (a value
        within 0.01 rad of n times 2 pi is snapped, e.g. 0.5236 -> pi/6).
    psi_fixed : float
        Linearisation yaw of the single design the ``fixed`` and ``exact`` schedulers use.
    progress : callable, optional
        Wraps the sector iterable (e.g. ``tqdm.tqdm``).

    Raises
    ------
    ValueError
        If a structural check fails or any sector's closed loop is unstable.
    """
    n = _n_sectors(cfg.design.psi_tol if sector_width is None else sector_width)
    width = 2.0 * math.pi / n
    centres = (np.arange(n) + 0.5) * width
    it = range(n) if progress is None else progress(range(n))
    Ks, Ls, reports = [], [], []
    for k in it:
        pd = design_point(float(centres[k]), cfg, profile)
        rep = _report(k, pd, cfg, profile)
        bad = {name: r for name, r in rep.ranks.items()
               if r != (NX + NY if name in ("rank_2_17", "ctrb_pi", "ctrb_pi_d") else NX)}
        if bad:
            raise ValueError(f"sector {k}: structural check failed at psi*={pd.psi:.4f}: {bad}")
        if max(rep.rho_state, rep.rho_output, rep.rho_observer) >= 1.0 or rep.abscissa_cont >= 0.0:
            raise ValueError(f"sector {k}: closed loop unstable at psi*={pd.psi:.4f}: {rep}")
        Ks.append(pd.K)
        Ls.append(pd.L)
        reports.append(rep)
    fixed = design_point(psi_fixed, cfg, profile)
    d_state = critical_yaw_deviation(fixed, cfg, "state", profile=profile)
    d_output = critical_yaw_deviation(fixed, cfg, "output", profile=profile)
    ob = cfg.observer
    p = cfg.params
    meta = cfg.to_dict()
    model = design_model(cfg, profile)
    if profile is not None:
        meta["model"] = model.to_meta()
        meta["model"]["delay_steps"] = list(model.delay_steps)
        meta["model"]["delay_margin"] = {fb: delay_margin(fixed, cfg, fb)
                                         for fb in ("state", "output")}
    meta.update(
        psi_fixed=float(psi_fixed),
        sector_width=width,
        delta_crit={"state": d_state, "output": d_output},
        yaw_symmetric=bool(p.k1 == p.k2 and cfg.design.wx == cfg.design.wy
                           and ob.meas_std[0] == ob.meas_std[1]
                           and ob.accel_std[0] == ob.accel_std[1]
                           and ob.pos_std[0] == ob.pos_std[1]),
        margins={
            "rho_state_max": max(r.rho_state for r in reports),
            "rho_output_max": max(r.rho_output for r in reports),
            "rho_observer_max": max(r.rho_observer for r in reports),
            "abscissa_cont_max": max(r.abscissa_cont for r in reports),
            "L_norm_max": float(max(np.linalg.norm(L, 2) for L in Ls)),
        },
    )
    table = GainTable(psi_star=centres, K=np.array(Ks), L=np.array(Ls),
                      K_fixed=fixed.K, L_fixed=fixed.L, meta=meta)
    return table, reports
