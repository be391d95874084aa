"""The flatness map of the quadrotor: flat outputs (x, y, z, psi) and their derivatives to the
full reference (x_ref (12,), u_ref (4,)) that solves the nonlinear model (4.4) exactly.

Frame and units (docs/design.md, "Conventions"): world ENU (x east, y north, z up), SI units,
radians; the yaw psi is unwrapped. :class:`FlatSample` holds one time's flat outputs and
derivatives; :func:`full_reference` maps it to the state and input of the model (with the
consistent gravity term, see :mod:`gs_core.model`). The trajectories that produce flat samples
are in :mod:`gs_core.reference`.

Runtime module: numpy only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import Params

__all__ = ["FlatSample", "full_reference", "MIN_THRUST"]

#: Smallest specific thrust |a_req| (m/s^2) the feedforward accepts; below it the reference
#: commands free fall and the attitude is undefined.
MIN_THRUST = 1e-6

_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)


def _vec3(v, name: str) -> np.ndarray:
    a = np.array(v, dtype=float)  # a copy, made read-only below
    if a.shape != (3,):
        raise ValueError(f"FlatSample.{name} must have shape (3,), got {a.shape}")
    x, y, z = a.tolist()  # math on three floats: 1 us against numpy's 5-8 us (three per step)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"FlatSample.{name} holds non-finite values: {[x, y, z]}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class FlatSample:
    """The flat outputs (x, y, z, psi) of the quadrotor and their derivatives at one time.

    Attributes
    ----------
    p, v, a : ndarray, shape (3,)
        Position (m), velocity (m/s) and acceleration (m/s^2), world ENU.
    psi, psi_dot, psi_ddot : float
        Yaw (rad, unwrapped, counter-clockwise from east) and its first two derivatives
        (rad/s, rad/s^2).
    jerk, snap : ndarray, shape (3,), optional
        Third and fourth derivatives of the position (m/s^3, m/s^4), world ENU, needed for the
        attitude rates and angular accelerations of the feedforward. Default zero (a sample
        built without them is treated as having constant acceleration).

    Raises
    ------
    ValueError
        A vector not of shape (3,), or a non-finite value.
    """

    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    psi: float
    psi_dot: float
    psi_ddot: float
    jerk: np.ndarray = (0.0, 0.0, 0.0)  # converted to a read-only ndarray in __post_init__
    snap: np.ndarray = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("p", "v", "a", "jerk", "snap"):
            object.__setattr__(self, name, _vec3(getattr(self, name), name))
        for name in ("psi", "psi_dot", "psi_ddot"):
            x = float(getattr(self, name))
            if not math.isfinite(x):
                raise ValueError(f"FlatSample.{name} must be finite, got {x!r}")
            object.__setattr__(self, name, x)


def _yaw_frame(c: float, s: float, w) -> tuple[float, float, float]:
    """Rz(-psi) w: a world ENU vector expressed in the yaw frame (c, s = cos psi, sin psi)."""
    return c * w[0] + s * w[1], -s * w[0] + c * w[1], w[2]


def _perp(w) -> tuple[float, float, float]:
    """J w with J = d Rz(-psi)/d psi Rz(psi) = [[0, 1, 0], [-1, 0, 0], [0, 0, 0]]."""
    return w[1], -w[0], 0.0


def _in_yaw_frame(c: float, si: float, wd: float, wdd: float, x0, x1, x2):
    """y = Rz(-psi) x and its first two derivatives from x, x', x'' (world ENU) and psi',
    psi'': y' = Rz(-psi) x' + psi' J y, y'' = Rz(-psi) x'' + psi' J Rz(-psi) x' + psi'' J y
    + psi' J y'."""
    y0 = _yaw_frame(c, si, x0)
    r1 = _yaw_frame(c, si, x1)
    r2 = _yaw_frame(c, si, x2)
    y1 = [r + wd * q for r, q in zip(r1, _perp(y0))]
    y2 = [r + wd * q1 + wdd * q0 + wd * qq
          for r, q1, q0, qq in zip(r2, _perp(r1), _perp(y0), _perp(y1))]
    return y0, y1, y2


def _add_quadratic_drag(dq: float, c: float, si: float, wd: float, wdd: float, v, a, j,
                        b0, b1, b2):
    """b, b', b'' of :func:`full_reference` plus the yaw-frame quadratic drag dq w o |w| and its
    first two derivatives (w = Rz(-psi) v; the equations in full_reference's docstring)."""
    w0, w1, w2 = _in_yaw_frame(c, si, wd, wdd, v, a, j)
    q0 = [dq * x * abs(x) for x in w0]
    q1 = [2.0 * dq * abs(x) * x1 for x, x1 in zip(w0, w1)]
    q2 = [2.0 * dq * (abs(x) * x2 + math.copysign(1.0, x) * x1 * x1 if x else abs(x) * x2)
          for x, x1, x2 in zip(w0, w1, w2)]
    return ([p + q for p, q in zip(b0, q0)], [p + q for p, q in zip(b1, q1)],
            [p + q for p, q in zip(b2, q2)])


def full_reference(s: FlatSample, p: Params, drag_quadratic: float = 0.0) -> np.ndarray:
    """Flatness map: the state and input (x_ref, u_ref) that realise the flat sample s exactly.

    The quadrotor (4.4) is differentially flat in (x, y, z, psi). With D = diag(d1, d2, d3)
    the translational drag of ``p.drag``, the required specific thrust vector (world ENU) is

        f = a + D v + (0, 0, g),        u1 = |f|,

    and in the yaw frame b = Rz(-psi) f = u1 (sin(theta) cos(phi), -sin(phi),
    cos(theta) cos(phi)) (the rows of (4.4) for xdd, ydd, zdd), so

        theta = atan2(b_x, b_z),        phi = asin(-b_y / u1) = atan2(-b_y, hypot(b_x, b_z)).

    The attitude rates and angular accelerations are analytic, from the derivatives
    f' = jerk + D a, f'' = snap + D jerk and

        b' = Rz(-psi) f' + psi' J b,
        b'' = Rz(-psi) f'' + psi' J Rz(-psi) f' + psi'' J b + psi' J b',

    differentiating the two atan2 expressions twice (J of :func:`_perp`). The angular rows of
    (4.4) then give u2 = theta'' + d4 theta', u3 = phi'' + d5 phi', u4 = psi'' + d6 psi'.

    With a quadratic drag Dq = ``drag_quadratic`` (1/m; a vehicle profile's, per axis of the
    yaw frame, :mod:`gs_core.vehicle_profile`) the yaw-frame thrust gains Q = Dq w o |w| with
    w = Rz(-psi) v the yaw-frame velocity (o: per component):

        b = Rz(-psi) (a + D v + (0, 0, g)) + Dq w o |w|,      u1 = |b|,
        Q' = 2 Dq |w| o w',        Q'' = 2 Dq (|w| o w'' + sign(w) o w' o w'),
        w' = Rz(-psi) a + psi' J w,
        w'' = Rz(-psi) jerk + psi' J Rz(-psi) a + psi'' J w + psi' J w',

    added to b, b', b'' above (in world ENU: f = a + D v + Rz(psi) Dq w o |w| + (0, 0, g)).
    Dq = 0 (default) computes exactly what it did without the term, bit for bit.
    At a hover sample (v = a = jerk = snap = 0, psi' = psi'' = 0) the result is
    (C^T r, u_ss) of (4.7) exactly.

    Parameters
    ----------
    s : FlatSample
        Flat outputs and derivatives (world ENU, SI, rad).
    p : Params
        Physical parameters (g and the drag coefficients are used).
    drag_quadratic : float
        Quadratic drag per unit mass, 1/m (>= 0; default 0: none).

    Returns
    -------
    ndarray, shape (16,)
        (x_ref (12,), u_ref (4,)): x_ref = (x, y, z, theta, phi, psi, xd, yd, zd, thetad, phid,
        psid) with psi unwrapped as in s, theta in (-pi, pi], phi in [-pi/2, pi/2];
        u_ref = (u1 m/s^2, u2, u3, u4 rad/s^2).

    Raises
    ------
    ValueError
        If |f| < MIN_THRUST (free fall commanded: no attitude realises it), or if the thrust
        lies along the body y axis (b_x = b_z = 0, pitch undefined).
    """
    d1, d2, d3, d4, d5, d6 = p.drag
    v, a, j, sn = s.v.tolist(), s.a.tolist(), s.jerk.tolist(), s.snap.tolist()
    f0 = (a[0] + d1 * v[0], a[1] + d2 * v[1], a[2] + d3 * v[2] + p.g)
    f1 = (j[0] + d1 * a[0], j[1] + d2 * a[1], j[2] + d3 * a[2])
    f2 = (sn[0] + d1 * j[0], sn[1] + d2 * j[1], sn[2] + d3 * j[2])
    c, si = math.cos(s.psi), math.sin(s.psi)
    wd, wdd = s.psi_dot, s.psi_ddot
    b0, b1, b2 = _in_yaw_frame(c, si, wd, wdd, f0, f1, f2)
    if drag_quadratic:
        b0, b1, b2 = _add_quadratic_drag(float(drag_quadratic), c, si, wd, wdd, v, a, j,
                                         b0, b1, b2)
        u1 = math.sqrt(b0[0] ** 2 + b0[1] ** 2 + b0[2] ** 2)
    else:
        u1 = math.sqrt(f0[0] ** 2 + f0[1] ** 2 + f0[2] ** 2)
    if not u1 >= MIN_THRUST:
        raise ValueError(f"the reference commands free fall (|a + D v + g e3| = {u1:.3g} m/s^2 "
                         f"< {MIN_THRUST:g}): no attitude realises it")
    (bx, by, bz), (bx1, by1, bz1), (bx2, by2, bz2) = b0, b1, b2

    # pitch theta = atan2(bx, bz)
    q = bx * bx + bz * bz
    if q <= (1e-12 * u1) ** 2:
        raise ValueError("the reference thrust lies along the body y axis: pitch is undefined")
    theta = math.atan2(bx, bz)
    m = bx * bx1 + bz * bz1  # q' / 2
    theta_d = (bz * bx1 - bx * bz1) / q
    theta_dd = (bz * bx2 - bx * bz2) / q - 2.0 * theta_d * m / q
    # roll phi = atan2(w, rho), w = -by, rho = hypot(bx, bz); rho^2 + w^2 = u1^2
    rho = math.sqrt(q)
    w, w1, w2 = -by, -by1, -by2
    rho1 = m / rho
    rho2 = (bx1 * bx1 + bx * bx2 + bz1 * bz1 + bz * bz2 - rho1 * rho1) / rho
    uu = u1 * u1
    phi = math.atan2(w, rho)
    phi_d = (rho * w1 - w * rho1) / uu
    phi_dd = (rho * w2 - w * rho2) / uu - 2.0 * phi_d * (rho * rho1 + w * w1) / uu

    px, py, pz = s.p.tolist()
    return np.array([
        px, py, pz, theta, phi, s.psi, v[0], v[1], v[2], theta_d, phi_d, wd,
        u1, theta_dd + d4 * theta_d, phi_dd + d5 * phi_d, wdd + d6 * wd,
    ])
