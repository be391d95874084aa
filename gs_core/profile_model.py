"""The design model of a vehicle flown through attitude setpoints (docs/design.md, "The
profile model"): (4.4)'s translational part behind the autopilot's attitude response of a
:class:`gs_core.vehicle_profile.VehicleProfile`.

State x = (x, y, z, theta, phi, psi, xd, yd, zd, thetad, phid, psid) (12,), the thesis' order;
input u = (u1, theta_sp, phi_sp, psi_sp) (4,): u1 = thrust / mass (m/s^2) as in (4.4), then the
attitude setpoint the bridge sends (rad, ENU/FLU ZYX Euler angles; psi_sp absolute, in the
turns of the yaw reference). Per attitude axis a in (theta, phi, psi), with the profile's
wn_a, zeta_a and delay D_a::

    a'' = wn_a^2 (a_sp(t - D_a) - a) - 2 zeta_a wn_a a'

and the translational rows of (4.4) with the drag of the params plus the profile's linear drag
(``profile.drag``, 1/s, x, y, z alike; folded into k1..k3 of :attr:`ProfileModel.params`) and
its quadratic drag ``profile.drag_quadratic`` (1/m): the acceleration loses
``Rz(psi) (Dq w o |w|)`` with ``w = Rz(-psi) (xd, yd, zd)`` the velocity in the yaw frame
(:mod:`gs_core.vehicle_profile`). That term and its slope vanish at v = 0, so the
linearisation about hover, A(psi*) and B, is the same with or without it.

Hover at yaw psi is the equilibrium x_ss = C^T r, u_ss(psi) = (g, 0, 0, psi): in deviation
coordinates (x - x_ss, u - u_ss(psi*)) the yaw input is the yaw setpoint relative to the
linearisation (= reference) yaw, and A(psi*) = T(psi*)^-1 A(0) T(psi*) exactly as for (4.4),
so the rotation law K(psi) = K(0) T(psi) carries over (checked in tests/gs_core).

The transport delays are not states of the design model: the controller equalises them to
``n_delay`` core steps and predicts over them (a state predictor, docs/design.md).

Measured outputs y = (x, y, z, theta, phi, psi) (6,): position, and the attitude of ATTITUDE.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .model import IPSI, ITHETA, ITHETAD, NX, jacobians, rk4_lists
from .params import Params
from .vehicle_profile import VehicleProfile

__all__ = ["ProfileModel", "C_MEAS", "NY_MEAS", "effective_params", "delay_steps",
           "quadratic_drag"]

NY_MEAS = 6
#: y = (x, y, z, theta, phi, psi): the first six states
C_MEAS = np.zeros((NY_MEAS, NX))
C_MEAS[np.arange(6), np.arange(6)] = 1.0
C_MEAS.setflags(write=False)


def effective_params(p: Params, profile: VehicleProfile) -> Params:
    """The params with the profile's linear drag (1/s) added to k1, k2, k3 (N s/m = m * 1/s)."""
    k = profile.drag * p.m
    return dataclasses.replace(p, k1=p.k1 + k, k2=p.k2 + k, k3=p.k3 + k)


def delay_steps(profile: VehicleProfile, dt: float) -> tuple[int, int, int, int]:
    """Per input channel (u1, theta_sp, phi_sp, psi_sp), the delay in whole steps of dt
    (nearest: the error is at most dt / 2). The thrust's first-order lag thrust_tau is counted
    as delay (a lag tau delays a slow signal by about tau)."""
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    d = (profile.thrust_delay + profile.thrust_tau, profile.pitch.delay, profile.roll.delay,
         profile.yaw.delay)
    return tuple(int(round(v / dt)) for v in d)


def quadratic_drag(dq: float, vx: float, vy: float, vz: float, cps: float,
                   sps: float) -> tuple[float, float, float]:
    """The quadratic drag acceleration per unit mass, world ENU, m/s^2: ``-Rz(psi) (dq w o |w|)``
    with ``w = Rz(-psi) v`` the velocity in the yaw frame (cps, sps = cos psi, sin psi)."""
    wx = cps * vx + sps * vy
    wy = -sps * vx + cps * vy
    qx, qy = dq * wx * abs(wx), dq * wy * abs(wy)
    return -(cps * qx - sps * qy), -(sps * qx + cps * qy), -dq * vz * abs(vz)


def _f_profile(x: list, u: list, p: Params, c: tuple, w: list | None, dq: float = 0.0) -> list:
    """The profile model on float lists (module docstring); c = (wn^2, 2 zeta wn) per axis
    (theta, phi, psi); dq the quadratic drag (1/m, 0: none). psi_sp - psi is taken the short way
    round."""
    _, _, _, th, ph, ps, vx, vy, vz, thd, phd, psd = x
    u1, th_sp, ph_sp, ps_sp = u
    d1, d2, d3 = p.drag[:3]
    cth, sth = math.cos(th), math.sin(th)
    cph, sph = math.cos(ph), math.sin(ph)
    cps, sps = math.cos(ps), math.sin(ps)
    ax = u1 * (cps * sth * cph + sps * sph) - d1 * vx
    ay = u1 * (sps * sth * cph - cps * sph) - d2 * vy
    az = u1 * (cth * cph) - p.g - d3 * vz
    if dq:
        qx, qy, qz = quadratic_drag(dq, vx, vy, vz, cps, sps)
        ax += qx
        ay += qy
        az += qz
    if w is not None:
        ax += w[0]
        ay += w[1]
        az += w[2]
    e = ps_sp - ps
    if not -math.pi <= e <= math.pi:
        e = math.remainder(e, 2.0 * math.pi)
    return [vx, vy, vz, thd, phd, psd, ax, ay, az,
            c[0] * (th_sp - th) - c[1] * thd,
            c[2] * (ph_sp - ph) - c[3] * phd,
            c[4] * e - c[5] * psd]


class ProfileModel:
    """The profile model (module docstring) with the interface of :class:`gs_core.model.ThesisModel`.

    Parameters
    ----------
    p : Params
        The vehicle's physical parameters (the profile's drag is added, :attr:`params`).
    profile : VehicleProfile
    dt : float
        The core's step, s (for the delay in steps).

    Attributes
    ----------
    params : Params
        Effective params (k1..k3 include the profile's drag): the flatness feedforward and the
        observer use these.
    drag_quadratic : float
        The profile's quadratic drag, 1/m (in the nonlinear model and the feedforward
        :func:`gs_core.flatness.full_reference`, not in the linearisation: its slope is 0 at
        hover).
    delay_steps : tuple of 4 int
        Per input channel, in steps of dt.
    n_delay : int
        The largest: every channel is equalised to it (docs/design.md).
    """

    kind = "profile"
    C_meas = C_MEAS

    def __init__(self, p: Params, profile: VehicleProfile, dt: float) -> None:
        if not isinstance(profile, VehicleProfile):
            raise ValueError(f"profile must be a VehicleProfile, got {type(profile).__name__}")
        self.base_params = p
        self.profile = profile
        self.params = effective_params(p, profile)
        self.coef = tuple(v for ax in profile.axes for v in (ax.wn ** 2, 2.0 * ax.zeta * ax.wn))
        self.drag_quadratic = float(profile.drag_quadratic)
        self.delay_steps = delay_steps(profile, dt)
        self.n_delay = max(self.delay_steps)

    def linearise(self, psi: float) -> tuple[np.ndarray, np.ndarray]:
        """A(psi*), B at hover with yaw psi* (x_ss = C^T r, u_ss = (g, 0, 0, psi*))."""
        x_ss = np.zeros(NX)
        x_ss[IPSI] = float(psi)
        A, B = jacobians(x_ss, np.array([self.params.g, 0.0, 0.0, 0.0]), self.params)
        c = self.coef
        A[9:12, 9:12] = -np.diag(c[1::2])
        A[9, 3], A[10, 4], A[11, 5] = -c[0], -c[2], -c[4]
        B[9:12, 1:4] = np.diag(c[0::2])
        return A, B

    def u_ss(self, psi: float) -> list:
        """Hover input at yaw psi: (g, 0, 0, psi)."""
        return [self.params.g, 0.0, 0.0, float(psi)]

    def step_lists(self, x: list, u: list, h: float, w: list | None = None) -> list:
        """RK4 of the profile model over h on float lists, u held (no delay: the caller
        passes the input that acts during the step)."""
        if self.drag_quadratic:
            return rk4_lists(_f_profile, x, u, h, self.params, self.coef, w, self.drag_quadratic)
        return rk4_lists(_f_profile, x, u, h, self.params, self.coef, w)

    def rk4_step(self, x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
        """:meth:`step_lists` on arrays (12,), (4,)."""
        return np.array(self.step_lists(np.asarray(x, float).tolist(),
                                        np.asarray(u, float).tolist(), h))

    def u_ref(self, x_ref: list, u_ref: list) -> list:
        """The attitude setpoint that realises a full reference (x_ref, u_ref) of (4.4) (the
        flatness feedforward of :func:`gs_core.reference.full_reference` with :attr:`params`).

        (4.4) gives the angular accelerations a'' = u_i - d_i a'; inverting the lag,
        a_sp = a + 2 zeta / wn a' + a'' / wn^2 (the thrust u1 is unchanged)."""
        d = self.params.drag
        c = self.coef
        out = [u_ref[0]]
        for i in range(3):
            a, ad = x_ref[ITHETA + i], x_ref[ITHETAD + i]  # theta, phi, psi and their rates
            add = u_ref[1 + i] - d[3 + i] * ad
            out.append(a + (c[2 * i + 1] * ad + add) / c[2 * i])
        return out

    def to_meta(self) -> dict:
        return {"kind": self.kind, "profile": self.profile.to_dict()}
