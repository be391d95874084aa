"""The bridge's setpoint mapping (:func:`mavbridge.setpoint.attitude_setpoint`) for many replay
steps at once: the same formulas and :mod:`mavwire.frames` functions on arrays."""
from __future__ import annotations

import numpy as np

from gs_core.model import IPHI, IPHID, IPSI, IPSID, ITHETA, ITHETAD
from mavwire import frames
from ..setpoint import TYPE_MASK_ALL, TYPE_MASK_NO_RATES, SetpointMapping

__all__ = ["attitude_setpoints", "euler_of"]


def attitude_setpoints(u: np.ndarray, x_next: np.ndarray, mapping: SetpointMapping):
    """:func:`mavbridge.setpoint.attitude_setpoint` for N steps at once.

    Parameters
    ----------
    u : ndarray, (N, 4)
        The core's saturated inputs.
    x_next : ndarray, (N, 12)
        The observer's predictions for the next step (``Controller.x_hat`` after each step).
    mapping : SetpointMapping

    Returns
    -------
    q : ndarray, (N, 4)
        Unit quaternions [w, x, y, z] FRD -> NED.
    rates : ndarray, (N, 3)
        Body rates FRD, rad/s (zeros when ``mapping.send_rates`` is off).
    thrust : ndarray, (N,)
        Normalised thrust.
    type_mask : int
    """
    u = np.asarray(u, dtype=float).reshape(-1, 4)
    x = np.asarray(x_next, dtype=float).reshape(-1, 12)
    n = u.shape[0]
    mask = TYPE_MASK_ALL if mapping.send_rates else TYPE_MASK_NO_RATES
    if n == 0:
        return np.zeros((0, 4)), np.zeros((0, 3)), np.zeros(0), mask
    tilt = mapping.max_tilt
    theta = np.minimum(np.maximum(x[:, ITHETA], -tilt), tilt)
    phi = np.minimum(np.maximum(x[:, IPHI], -tilt), tilt)
    psi = x[:, IPSI]
    q = np.asarray(frames.quat_ned_frd_from_model(theta, phi, psi), dtype=float).reshape(n, 4)
    if mapping.send_rates:
        p, qr, r = frames.body_rates_frd_from_model_euler_rates(theta, phi, psi, x[:, ITHETAD], x[:, IPHID], x[:, IPSID])
        m = mapping.max_rate
        rates = np.minimum(np.maximum(np.column_stack([p, qr, r]), -m), m)
    else:
        rates = np.zeros((n, 3))
    thrust = np.minimum(np.maximum(mapping.hover_thrust * u[:, 0] / mapping.g, mapping.thrust_min),
                        mapping.thrust_max)
    return q, rates, thrust, mask


def euler_of(q: np.ndarray) -> np.ndarray:
    """MAVLink (roll, pitch, yaw) of quaternions (N, 4), as ``AttitudeSetpoint.euler``."""
    if q.shape[0] == 0:
        return np.zeros((0, 3))
    th, ph, ps = frames.model_euler_from_quat_ned_frd(q)
    r, p, y = frames.mavlink_euler_from_model(th, ph, ps)
    return np.column_stack([np.asarray(a, dtype=float).reshape(-1) for a in (r, p, y)])
