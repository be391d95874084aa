"""Quadcopter model of the thesis, chapter 4: dynamics (4.4), hover equilibrium (4.7),
Jacobian linearisation (4.9)-(4.12) and the yaw rotation T(psi).

Frame and units (docs/design.md §Conventions): world ENU, body FLU, ZYX Euler angles, SI units, radians.
State x = (x, y, z, theta, phi, psi, xd, yd, zd, thetad, phid, psid) (12,),
input u = (u1, u2, u3, u4) (4,): u1 = total thrust / mass (m/s^2), u2, u3, u4 = pitch,
roll and yaw angular accelerations (rad/s^2).

Gravity: the thesis prints zdd = u1 cos(theta) cos(phi) - (k3/m) zd but uses the hover input
u_ss = (g, 0, 0, 0). The consistent model, used here, is
zdd = u1 cos(theta) cos(phi) - g - (k3/m) zd.
"""
from __future__ import annotations

import math

import numpy as np

from .params import Params

__all__ = [
    "NX", "NU", "NY", "IX", "IY", "IZ", "ITHETA", "IPHI", "IPSI",
    "IVX", "IVY", "IVZ", "ITHETAD", "IPHID", "IPSID", "IPOS", "IVEL",
    "f", "rk4_step", "jacobians", "linearise_hover", "C_OUT", "hover_equilibrium", "T_yaw",
    "augment_pi", "rk4_lists", "ThesisModel",
]

NX, NU, NY = 12, 4, 4
#: State indices by name, in the order of (4.4) (docs/design.md §Conventions):
#: position, ZYX Euler angles (pitch theta, roll phi, yaw psi), their rates.
IX, IY, IZ, ITHETA, IPHI, IPSI = range(6)
IVX, IVY, IVZ, ITHETAD, IPHID, IPSID = range(6, 12)
#: Slices of the position (x, y, z) and the velocity (xd, yd, zd).
IPOS, IVEL = slice(IX, IZ + 1), slice(IVX, IVZ + 1)

#: Output matrix C of (4.12): y = (x, y, z, psi).
C_OUT = np.zeros((NY, NX))
C_OUT[0, IX] = C_OUT[1, IY] = C_OUT[2, IZ] = C_OUT[3, IPSI] = 1.0
C_OUT.setflags(write=False)


def _f(x: list, u: list, p: Params, w: list | None) -> list:
    """(4.4) on plain float lists: the one implementation behind :func:`f` and
    :func:`rk4_step` (lists are several times faster than 12-element numpy arrays here)."""
    _, _, _, th, ph, ps, vx, vy, vz, thd, phd, psd = x
    u1, u2, u3, u4 = u
    d1, d2, d3, d4, d5, d6 = p.drag
    cth, sth = math.cos(th), math.sin(th)
    cph, sph = math.cos(ph), math.sin(ph)
    cps, sps = math.cos(ps), math.sin(ps)
    ax = u1 * (cps * sth * cph + sps * sph) - d1 * vx
    ay = u1 * (sps * sth * cph - cps * sph) - d2 * vy
    az = u1 * (cth * cph) - p.g - d3 * vz  # consistent gravity term (module docstring)
    if w is not None:
        ax += w[0]
        ay += w[1]
        az += w[2]
    return [vx, vy, vz, thd, phd, psd, ax, ay, az,
            u2 - d4 * thd, u3 - d5 * phd, u4 - d6 * psd]


def f(x: np.ndarray, u: np.ndarray, p: Params, w: np.ndarray | None = None) -> np.ndarray:
    """Nonlinear dynamics xdot = f(x, u) of (4.4), with the consistent gravity term.

    Parameters
    ----------
    x : ndarray, shape (12,)
        State in the model frame (ENU/FLU, ZYX Euler angles), SI units.
    u : ndarray, shape (4,)
        Input (thrust/mass m/s^2, pitch, roll, yaw angular accelerations rad/s^2).
    p : Params
        Physical parameters.
    w : ndarray, shape (3,), optional
        Constant external acceleration (force / mass) in world ENU, m/s^2: the thesis'
        perturbation w of (2.12). Default zero.

    Returns
    -------
    ndarray, shape (12,)
        Time derivative of the state.

    Notes
    -----
    A hot path of the observer and the plant: it does not validate its inputs (callers at
    the boundary do).
    """
    return np.array(_f(x.tolist(), u.tolist(), p, None if w is None else w.tolist()))


def rk4_lists(fun, x0: list, ul: list, h: float, *args) -> list:
    """One classical Runge-Kutta step of ``fun(x, u, *args) -> xdot`` on plain float lists,
    u held over h (ZOH): the one RK4 of the thesis model and the profile model."""
    hh = 0.5 * h
    k1 = fun(x0, ul, *args)
    k2 = fun([a + hh * b for a, b in zip(x0, k1)], ul, *args)
    k3 = fun([a + hh * b for a, b in zip(x0, k2)], ul, *args)
    k4 = fun([a + h * b for a, b in zip(x0, k3)], ul, *args)
    h6 = h / 6.0
    return [a + h6 * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(x0, k1, k2, k3, k4)]


def rk4_step(x: np.ndarray, u: np.ndarray, p: Params, h: float,
             w: np.ndarray | None = None) -> np.ndarray:
    """One classical Runge-Kutta step of (4.4) over h seconds with u held constant (ZOH).

    Used by the observer's prediction and by the simulated plant (one implementation).

    Parameters
    ----------
    x : ndarray, shape (12,)
    u : ndarray, shape (4,)
    p : Params
    h : float
        Step, s.
    w : ndarray, shape (3,), optional
        External acceleration, world ENU, m/s^2.

    Returns
    -------
    ndarray, shape (12,)
    """
    return np.array(rk4_lists(_f, x.tolist(), u.tolist(), h, p, None if w is None else w.tolist()))


def jacobians(x: np.ndarray, u: np.ndarray, p: Params) -> tuple[np.ndarray, np.ndarray]:
    """Analytic Jacobians A = df/dx, B = df/du of (4.4) at an arbitrary (x, u).

    Parameters
    ----------
    x : ndarray, shape (12,)
    u : ndarray, shape (4,)
    p : Params

    Returns
    -------
    A : ndarray, shape (12, 12)
    B : ndarray, shape (12, 4)
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if x.shape != (NX,) or u.shape != (NU,):
        raise ValueError(f"x must have shape (12,) and u (4,), got {x.shape} and {u.shape}")
    th, ph, ps = x[ITHETA], x[IPHI], x[IPSI]
    u1 = u[0]
    cth, sth = math.cos(th), math.sin(th)
    cph, sph = math.cos(ph), math.sin(ph)
    cps, sps = math.cos(ps), math.sin(ps)
    A = np.zeros((NX, NX))
    A[0:6, 6:12] = np.eye(6)
    A[6:12, 6:12] = np.diag(p.drag)  # Delta of (4.9), negated below
    A[6:12, 6:12] *= -1.0
    # d(xdd)/d(theta, phi, psi)
    A[6, ITHETA] = u1 * cps * cth * cph
    A[6, IPHI] = u1 * (-cps * sth * sph + sps * cph)
    A[6, IPSI] = u1 * (-sps * sth * cph + cps * sph)
    # d(ydd)/d(theta, phi, psi)
    A[7, ITHETA] = u1 * sps * cth * cph
    A[7, IPHI] = u1 * (-sps * sth * sph - cps * cph)
    A[7, IPSI] = u1 * (cps * sth * cph + sps * sph)
    # d(zdd)/d(theta, phi)
    A[8, ITHETA] = -u1 * sth * cph
    A[8, IPHI] = -u1 * cth * sph
    B = np.zeros((NX, NU))
    B[6, 0] = cps * sth * cph + sps * sph
    B[7, 0] = sps * sth * cph - cps * sph
    B[8, 0] = cth * cph
    B[9:12, 1:4] = np.eye(3)
    return A, B


def hover_equilibrium(r: np.ndarray, p: Params) -> tuple[np.ndarray, np.ndarray]:
    """Hover equilibrium (4.7) for an output reference r = (x, y, z, psi).

    Returns
    -------
    x_ss : ndarray, shape (12,)
        C^T r: position and yaw from r, zero attitude and rates.
    u_ss : ndarray, shape (4,)
        (g, 0, 0, 0).
    """
    r = np.asarray(r, dtype=float)
    if r.shape != (NY,):
        raise ValueError(f"r must have shape (4,), got {r.shape}")
    return C_OUT.T @ r, np.array([p.g, 0.0, 0.0, 0.0])


def linearise_hover(psi: float, p: Params) -> tuple[np.ndarray, np.ndarray]:
    """A(psi*), B of (4.9), (4.10): the Jacobians of (4.4) at hover with yaw psi*.

    Parameters
    ----------
    psi : float
        Hover yaw psi* (rad, ENU, counter-clockwise from east).
    p : Params

    Returns
    -------
    A : ndarray, shape (12, 12)
    B : ndarray, shape (12, 4)
    """
    x_ss, u_ss = hover_equilibrium(np.array([0.0, 0.0, 0.0, float(psi)]), p)
    return jacobians(x_ss, u_ss, p)


def T_yaw(psi: float, n: int = NX) -> np.ndarray:
    """The yaw rotation T(psi) (docs/design.md §The yaw rotation T(psi)): rotates horizontal position and velocity by -psi.

    With k1 == k2, A(psi) = T(psi)^-1 A(0) T(psi), and the LQR gain satisfies
    K(psi) = K(0) T(psi). For the PI-augmented state (n = 16) the integrator states
    (x, y, z, psi) are rotated the same way.

    Parameters
    ----------
    psi : float
        Yaw, rad.
    n : {12, 16}
        Size of the (augmented) state.

    Returns
    -------
    ndarray, shape (n, n)
    """
    if n not in (NX, NX + NY):
        raise ValueError(f"n must be 12 or 16, got {n}")
    c, s = math.cos(psi), math.sin(psi)
    R = np.array([[c, s], [-s, c]])  # rotation by -psi
    T = np.eye(n)
    blocks = [(0, 1), (6, 7)] + ([(12, 13)] if n == NX + NY else [])
    for i, j in blocks:
        T[np.ix_([i, j], [i, j])] = R
    return T


def augment_pi(A: np.ndarray, B: np.ndarray, C: np.ndarray = C_OUT) -> tuple[np.ndarray, np.ndarray]:
    """Integral-augmented system of (2.16): [[A, 0], [C, 0]], [[B], [0]].

    Works for continuous-time (A, B) as printed; for a discrete-time pair use
    :func:`gs_core.design.discretise` which augments with the sampled integrator.
    """
    n, m = B.shape
    p_ = C.shape[0]
    Aa = np.zeros((n + p_, n + p_))
    Aa[:n, :n] = A
    Aa[n:, :n] = C
    Ba = np.zeros((n + p_, m))
    Ba[:n] = B
    return Aa, Ba


class ThesisModel:
    """The design model (4.4) behind a table: inputs are thrust/mass and three angular
    accelerations, measured y = (x, y, z, psi) (4.12), no transport delay.

    :class:`gs_core.profile_model.ProfileModel` has the same interface for a vehicle flown
    through attitude setpoints; :func:`gs_core.design.build_table` and the controller only use
    this interface.
    """

    kind = "thesis"
    #: no quadratic drag in (4.4) (the profile model's :attr:`ProfileModel.drag_quadratic`)
    drag_quadratic = 0.0
    C_meas = C_OUT                 # measured outputs (4, 12)
    delay_steps = (0, 0, 0, 0)     # per input channel, in core steps
    n_delay = 0

    def __init__(self, p: Params) -> None:
        self.params = p
        self.base_params = p

    def linearise(self, psi: float) -> tuple[np.ndarray, np.ndarray]:
        """A(psi*), B of (4.9), (4.10)."""
        return linearise_hover(psi, self.params)

    def u_ss(self, psi: float) -> list:
        """Hover input (4.7): (g, 0, 0, 0) at any yaw."""
        return [self.params.g, 0.0, 0.0, 0.0]

    def step_lists(self, x: list, u: list, h: float) -> list:
        """RK4 of (4.4) over h on float lists (the observer's prediction)."""
        return rk4_lists(_f, x, u, h, self.params, None)

    def u_ref(self, x_ref: list, u_ref: list) -> list:
        """The input that realises a full reference of :func:`gs_core.reference.full_reference`:
        (4.4)'s own u_ref."""
        return u_ref

    def to_meta(self) -> dict:
        return {"kind": self.kind}
