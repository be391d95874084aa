"""From the core's command to an autopilot's attitude setpoint (SET_ATTITUDE_TARGET).

The core's input u = (u1, u2, u3, u4) is thrust per mass and three Euler angular accelerations
(4.4). An autopilot takes an attitude, body rates and a normalised thrust instead. The mapping
(docs/bridge.md):

- attitude and rates: the observer's *prediction for the next step*, x^-(k+1): the attitude the
  model reaches one step after applying u (theta, phi, psi and their rates). The autopilot's fast
  inner loop then realises the angular accelerations the core asked for;
- thrust: ``thrust = hover_thrust * u1 / g``, clipped to [thrust_min, thrust_max]; PX4 passes
  the normalised thrust straight to its attitude controller and ArduPilot (GUID_OPTIONS bit 3)
  treats it as raw throttle, so the hover thrust of the vehicle is a user parameter;
- limits: tilt (both pitch and roll) clipped to ``max_tilt``; body rates clipped to
  ``max_rate``; the quaternion is unit length (ArduPilot rejects others).

For a table designed with a vehicle profile (the profile model, :mod:`gs_core.profile_model`)
the core's u = (u1, theta_sp, phi_sp, psi_sp) already is the attitude setpoint;
:func:`profile_setpoint` sends it as it is (the commanded angles, not a prediction), thrust =
hover_thrust * u1 / g (times cos(tilt) with angle boost), no body rates (type_mask 7).

Frames: the model's ENU/FLU Euler angles become a NED/FRD quaternion and FRD body rates through
:mod:`mavwire.frames`, the one conversion module.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gs_core.model import IPHI, IPHID, IPSI, IPSID, ITHETA, ITHETAD

from mavwire import frames

__all__ = ["SetpointMapping", "AttitudeSetpoint", "attitude_setpoint", "profile_setpoint",
           "TYPE_MASK_ALL", "TYPE_MASK_NO_RATES"]

#: use attitude, body rates and thrust
TYPE_MASK_ALL = 0
#: ignore the three body rates (bits 1, 2, 4), use attitude and thrust
TYPE_MASK_NO_RATES = 1 | 2 | 4


@dataclass(frozen=True)
class SetpointMapping:
    """How u is turned into an attitude setpoint.

    Attributes
    ----------
    hover_thrust : float
        Normalised thrust (0..1) at which the vehicle hovers.
    g : float
        Gravity, m/s^2 (u1 = g hovers).
    max_tilt : float
        Largest commanded |pitch| and |roll|, rad.
    max_rate : float
        Largest commanded |body rate| per axis, rad/s.
    thrust_min, thrust_max : float
        Normalised thrust bounds.
    send_rates : bool
        Send body rates (type_mask 0) or attitude only (type_mask 7).
    """

    hover_thrust: float = 0.5
    g: float = 9.8
    max_tilt: float = math.radians(35.0)
    max_rate: float = math.radians(220.0)
    thrust_min: float = 0.0
    thrust_max: float = 1.0
    send_rates: bool = True

    def __post_init__(self) -> None:
        for name in ("hover_thrust", "g", "max_tilt", "max_rate", "thrust_max"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"setpoint mapping: {name} must be a finite number > 0, got {v!r}")
        if not 0.0 <= self.thrust_min < self.thrust_max <= 1.0:
            raise ValueError("setpoint mapping: need 0 <= thrust_min < thrust_max <= 1, "
                             f"got {self.thrust_min}, {self.thrust_max}")
        if not 0.0 < self.hover_thrust < 1.0:
            raise ValueError(f"setpoint mapping: hover_thrust must be in (0, 1), got {self.hover_thrust}")
        if self.max_tilt >= math.pi / 2:
            raise ValueError(f"setpoint mapping: max_tilt must be below 90 deg, got {self.max_tilt}")

    def thrust(self, u1: float) -> float:
        """Normalised thrust for u1 (m/s^2): hover_thrust * u1 / g, clipped."""
        return min(max(self.hover_thrust * u1 / self.g, self.thrust_min), self.thrust_max)


@dataclass(frozen=True)
class AttitudeSetpoint:
    """The fields of SET_ATTITUDE_TARGET (NED/FRD)."""

    q: tuple[float, float, float, float]        # [w, x, y, z], FRD -> NED, unit
    body_rates: tuple[float, float, float]      # roll, pitch, yaw rate, FRD, rad/s
    thrust: float                               # 0..1
    type_mask: int

    @property
    def euler(self) -> tuple[float, float, float]:
        """MAVLink (roll, pitch, yaw) of ``q``, rad (for logs and plots)."""
        th, ph, ps = frames.model_euler_from_quat_ned_frd(np.array(self.q))
        r, p, y = frames.mavlink_euler_from_model(th, ph, ps)
        return float(r), float(p), float(y)


def attitude_setpoint(u: np.ndarray, x_next: np.ndarray, mapping: SetpointMapping) -> AttitudeSetpoint:
    """Map the core's command to an attitude setpoint.

    Parameters
    ----------
    u : ndarray, shape (4,)
        The core's saturated input (u1 m/s^2, u2, u3, u4 rad/s^2).
    x_next : ndarray, shape (12,)
        The observer's prediction for the next step (``Controller.x_hat`` after ``step``),
        model frame (ENU/FLU, ZYX Euler angles).
    mapping : SetpointMapping

    Returns
    -------
    AttitudeSetpoint
    """
    u = np.asarray(u, dtype=float)
    x_next = np.asarray(x_next, dtype=float)
    if u.shape != (4,) or x_next.shape != (12,):
        raise ValueError(f"u must have shape (4,) and x_next (12,), got {u.shape} and {x_next.shape}")
    if not (np.isfinite(u).all() and np.isfinite(x_next).all()):
        raise ValueError("non-finite command or prediction: no setpoint")
    tilt = mapping.max_tilt
    theta = min(max(float(x_next[ITHETA]), -tilt), tilt)
    phi = min(max(float(x_next[IPHI]), -tilt), tilt)
    psi = float(x_next[IPSI])
    q = frames.quat_ned_frd_from_model(theta, phi, psi)
    if mapping.send_rates:
        p, qr, r = frames.body_rates_frd_from_model_euler_rates(
            theta, phi, psi, float(x_next[ITHETAD]), float(x_next[IPHID]), float(x_next[IPSID]))
        m = mapping.max_rate
        rates = tuple(min(max(float(v), -m), m) for v in (p, qr, r))
        mask = TYPE_MASK_ALL
    else:
        rates = (0.0, 0.0, 0.0)
        mask = TYPE_MASK_NO_RATES
    return AttitudeSetpoint(q=tuple(float(v) for v in q), body_rates=rates,
                            thrust=mapping.thrust(float(u[0])), type_mask=mask)


def profile_setpoint(u: np.ndarray, profile, mapping: SetpointMapping | None = None) -> AttitudeSetpoint:
    """Map the profile model's command to an attitude setpoint.

    Parameters
    ----------
    u : ndarray, shape (4,)
        The core's saturated input for a profile table: (u1 thrust / mass m/s^2, theta_sp,
        phi_sp, psi_sp rad), model frame (ENU/FLU, ZYX Euler angles; psi_sp any number of turns).
    profile : gs_core.vehicle_profile.VehicleProfile
        Its ``hover_thrust`` and ``angle_boost`` are used (``mapping.hover_thrust`` is not).
    mapping : SetpointMapping, optional
        g, max_tilt (|(theta_sp, phi_sp)| is scaled back to it, as the core does) and the thrust
        bounds; default :class:`SetpointMapping` ().

    Returns
    -------
    AttitudeSetpoint
        q = the commanded attitude (unit, FRD -> NED); body rates zero and ignored
        (type_mask 7: ArduPilot rejects a partial set); thrust = hover_thrust * u1 / g, times
        cos(theta_sp) cos(phi_sp) when the autopilot applies angle boost (it divides by the same
        cosine), clipped to [thrust_min, thrust_max].
    """
    from gs_core.vehicle_profile import VehicleProfile

    if not isinstance(profile, VehicleProfile):
        raise ValueError(f"profile must be a VehicleProfile, got {type(profile).__name__}")
    mapping = SetpointMapping() if mapping is None else mapping
    u = np.asarray(u, dtype=float)
    if u.shape != (4,):
        raise ValueError(f"u must have shape (4,), got {u.shape}")
    if not np.isfinite(u).all():
        raise ValueError("non-finite command: no setpoint")
    u1, theta, phi, psi = (float(v) for v in u)
    n = math.hypot(theta, phi)
    if n > mapping.max_tilt:
        theta, phi = theta * mapping.max_tilt / n, phi * mapping.max_tilt / n
    q = frames.quat_ned_frd_from_model(theta, phi, frames.wrap_pi(psi))
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q)
    f = u1 * (math.cos(theta) * math.cos(phi) if profile.angle_boost else 1.0)
    thrust = min(max(profile.hover_thrust * f / mapping.g, mapping.thrust_min), mapping.thrust_max)
    return AttitudeSetpoint(q=tuple(float(v) for v in q), body_rates=(0.0, 0.0, 0.0),
                            thrust=thrust, type_mask=TYPE_MASK_NO_RATES)
