"""A plant flown through attitude setpoints: the thesis plant (4.4) behind an inner loop that
realises a :class:`gs_core.vehicle_profile.VehicleProfile` (offline stand-in for an autopilot).

Each plant step h (1 kHz by default) the inner loop takes the command u = (u1, theta_sp,
phi_sp, psi_sp) (m/s^2, rad; ENU/FLU ZYX Euler angles) received ``delay`` seconds earlier
(a delay line per channel, rounded to plant steps) and commands the plant's angular
accelerations (4.4) so that every axis a in (theta, phi, psi) follows the profile's response::

    u_a = wn^2 (a_sp(t - D_a) - a) - 2 zeta wn a' + d_a a'

(d_a the plant's own rotational drag of ``Params.drag``, which the last term cancels; psi_sp - psi
the short way round). Thrust: u1 delayed by ``thrust_delay`` through a first-order lag
``thrust_tau``. With ``angle_boost`` the sender multiplies u1 by cos(tilt of the setpoint) (as
:func:`mavbridge.setpoint.profile_setpoint` does) and the inner loop divides by cos(tilt of the
setpoint it is acting on), like ArduCopter. The profile's ``drag`` is added to the plant's
translational drag (:func:`gs_core.profile_model.effective_params`), and its ``drag_quadratic``
acts as in the profile model (:func:`gs_core.profile_model.quadratic_drag`, per axis of the
yaw frame); without it (0) the plant integrates exactly what it did before.

``setpoint_of`` adapts another command: e.g. the thesis model's angular accelerations mapped like
today's bridge (attitude = the observer's next-step prediction), for comparing designs on the
same vehicle (:func:`thesis_bridge_setpoint`).
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from gs_core.angles import wrap_pi as wrap_angle
from gs_core.model import IPHI, IPHID, IPSI, IPSID, ITHETA, ITHETAD, NU, _f, rk4_lists, rk4_step
from gs_core.params import Params
from gs_core.profile_model import effective_params, quadratic_drag
from gs_core.vehicle_profile import VehicleProfile

from .plant import Plant, _std

__all__ = ["InnerLoopPlant", "thesis_bridge_setpoint"]


def _f_quadratic(x: list, u: list, p: Params, w: list | None, dq: float) -> list:
    """(4.4) with the yaw-frame quadratic drag dq (1/m) on the translational rows."""
    out = _f(x, u, p, w)
    psi = x[IPSI]
    qx, qy, qz = quadratic_drag(dq, x[6], x[7], x[8], math.cos(psi), math.sin(psi))
    out[6] += qx
    out[7] += qy
    out[8] += qz
    return out


def thesis_bridge_setpoint(controller):
    """``setpoint_of`` for a thesis-model controller: (u1, theta, phi, psi of the observer's
    next-step prediction ``controller.x_hat``), the mapping of
    :func:`mavbridge.setpoint.attitude_setpoint` (without its tilt clip)."""

    def setpoint_of(u: np.ndarray) -> np.ndarray:
        x = controller.x_hat
        return np.array([u[0], x[ITHETA], x[IPHI], x[IPSI]])

    return setpoint_of


class InnerLoopPlant(Plant):
    """The plant (4.4) behind the inner loop of ``profile`` (module docstring).

    Parameters
    ----------
    params : Params
        The vehicle's params (the profile's drag is added).
    profile : VehicleProfile
    setpoint_of : callable, optional
        Maps the input given to :meth:`advance` to the attitude setpoint command (4,);
        default: the input is the command (the profile model's u).
    attitude_noise : float, optional
        Std of the noise on the measured pitch and roll, rad (:meth:`measure_output`).
    measure_attitude : bool
        :meth:`measure_output` returns (x, y, z, theta, phi, psi) (6,) (default, for the profile
        model) or the thesis' (x, y, z, psi) (4,).
    **kw
        As :class:`sim.plant.Plant` (rate, x0, limits on the angular accelerations, wind,
        output_noise, state_noise, seed, wrap_yaw).

    Notes
    -----
    :meth:`measure_output` returns y = (x, y, z, theta, phi, psi) (6,) by default: what a
    vehicle flown through attitude setpoints reports (LOCAL_POSITION_NED and ATTITUDE).
    """

    def __init__(self, params: Params | None, profile: VehicleProfile, *, setpoint_of=None,
                 attitude_noise=None, measure_attitude: bool = True, **kw) -> None:
        if not isinstance(profile, VehicleProfile):
            raise ValueError(f"profile must be a VehicleProfile, got {type(profile).__name__}")
        if setpoint_of is not None and not callable(setpoint_of):
            raise ValueError("setpoint_of must be callable or None")
        self.profile = profile
        self.setpoint_of = setpoint_of
        self.attitude_noise = _std("attitude_noise", attitude_noise, 2)
        self.measure_attitude = bool(measure_attitude)
        base = Params() if params is None else params
        rate = kw.get("rate", 1000.0)
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not rate > 0:
            raise ValueError(f"plant rate must be a positive number of Hz, got {rate!r}")
        self._lag = tuple(int(round(d * rate)) for d in (
            profile.thrust_delay, profile.pitch.delay, profile.roll.delay, profile.yaw.delay))
        self._coef = [(ax.wn ** 2, 2.0 * ax.zeta * ax.wn) for ax in profile.axes]
        self._line: deque = deque()
        self._thrust = base.g
        super().__init__(effective_params(base, profile), **kw)

    # -- state -----------------------------------------------------------------
    def reset(self, x0=None, *, seed="keep") -> None:
        """As :meth:`Plant.reset`; the delay line starts at the command that holds the
        initial attitude at hover thrust."""
        super().reset(x0, seed=seed)
        x = self._x
        c = self._command(np.array([self.params.g, x[ITHETA], x[IPHI], x[IPSI]]))
        self._line = deque([c] * (max(self._lag) + 1), maxlen=max(self._lag) + 1)
        self._thrust = self._boosted(c, c)

    def _command(self, u) -> list:
        """What is sent: the setpoint command, u1 scaled by cos(tilt) with angle boost."""
        c = [float(v) for v in u]
        if self.profile.angle_boost:
            c[0] *= math.cos(c[1]) * math.cos(c[2])
        return c

    def _boosted(self, c_thrust: list, c_att: list) -> float:
        """Thrust/mass the autopilot makes of the sent thrust (angle boost: / cos(tilt of the
        setpoint it acts on), never more than 1 / cos(60 deg))."""
        t = c_thrust[0]
        if self.profile.angle_boost:
            t /= max(math.cos(c_att[1]) * math.cos(c_att[2]), 0.5)
        return t

    # -- integration -----------------------------------------------------------
    def step(self, u) -> np.ndarray:
        self._run(u, 1)
        return self._x.copy()

    def advance(self, u, duration: float) -> np.ndarray:
        """Send the command u for ``duration`` seconds (a whole number of plant steps); the
        inner loop acts at every plant step. Non-finite states stop the integration (NaN)."""
        self._run(u, self.steps_for(duration))
        return self._x.copy()

    def _run(self, u, n: int) -> None:
        u = np.asarray(u, dtype=float)
        if u.shape != (NU,) or not np.all(np.isfinite(u)):
            raise ValueError(f"u must be 4 finite numbers, got {u.tolist()}")
        sp = u if self.setpoint_of is None else np.asarray(self.setpoint_of(u), dtype=float)
        if sp.shape != (NU,) or not np.all(np.isfinite(sp)):
            raise ValueError(f"setpoint must be 4 finite numbers, got {sp.tolist()}")
        c = self._command(sp)
        p, h, w = self.params, self.h, self.wind
        d = p.drag
        line, lag = self._line, self._lag
        top = len(line) - 1
        tau = self.profile.thrust_tau
        dq = self.profile.drag_quadratic
        wl = None if w is None else w.tolist()
        a_thr = 1.0 - math.exp(-h / tau) if tau > 0 else 1.0
        x = self._x
        self.steps += n
        if not self._finite(x):
            return
        try:
            for _ in range(n):
                line.append(c)  # line[-1] is now, line[top - k] was sent k steps ago
                ct, cth, cph, cps = (line[top - k] for k in lag)
                self._thrust += a_thr * (self._boosted(ct, cth) - self._thrust)
                xl = x.tolist()
                (k0, k1), (k2, k3), (k4, k5) = self._coef
                ua = [self._thrust,
                      k0 * (cth[1] - xl[ITHETA]) - k1 * xl[ITHETAD] + d[3] * xl[ITHETAD],
                      k2 * (cph[2] - xl[IPHI]) - k3 * xl[IPHID] + d[4] * xl[IPHID],
                      k4 * wrap_angle(cps[3] - xl[IPSI]) - k5 * xl[IPSID] + d[5] * xl[IPSID]]
                self.u = self.apply_limits(ua)
                if dq:
                    x = np.array(rk4_lists(_f_quadratic, x.tolist(), self.u.tolist(), h, p, wl, dq))
                else:
                    x = rk4_step(x, self.u, p, h, w)
        except (ValueError, OverflowError):
            x = np.full(x.shape, np.nan)
        self._x = x if self._finite(x) else np.full(x.shape, np.nan)

    # -- measurements ----------------------------------------------------------
    def measure_output(self) -> np.ndarray:
        """y = (x, y, z, theta, phi, psi) (6,) plus noise (output_noise on x, y, z, psi;
        attitude_noise on theta, phi); yaw wrapped to (-pi, pi] if ``wrap_yaw``."""
        y4 = super().measure_output()
        if not self.measure_attitude:
            return y4
        x = self._x
        att = np.array([x[ITHETA], x[IPHI]])
        if np.any(self.attitude_noise):
            att += self.attitude_noise * self.rng.standard_normal(2)
        return np.array([y4[0], y4[1], y4[2], att[0], att[1], y4[3]])
