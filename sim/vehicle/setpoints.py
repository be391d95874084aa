"""SET_ATTITUDE_TARGET in: checks, then the one conversion to the model frame.

A setpoint is checked in this order and the first failure is its rejection reason (counted
by the server, never acted on):

``nan``
    a used field (the quaternion unless bit 128, the body rates not masked by bits 1/2/4,
    thrust unless bit 64) is NaN or infinite;
``thrust_ignored``
    ArduPilot only: bit 64 set (ArduCopter requires thrust);
``partial_rates``
    ArduPilot only: some but not all of bits 1, 2, 4 set;
``out_of_range``
    thrust outside [0, 1], a used body rate above ``max_body_rate``, or the attitude at gimbal
    lock (|pitch| = 90 deg, where body rates have no Euler-rate equivalent);
``non_unit_quaternion``
    | |q| - 1 | above the personality's tolerance (PX4 0.1, then normalised; ArduPilot 1e-3).

The quaternion q = [w, x, y, z] (FRD body -> NED) becomes the model's Euler angles with
:func:`mavwire.frames.model_euler_from_quat_ned_frd`; the FRD body rates become Euler-rate
feed-forward with :func:`mavwire.frames.model_euler_rates_from_body_rates_frd` at the
setpoint's attitude (or, with bit 128, at the current reference).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from mavwire import frames

from .personality import Personality

__all__ = ["AttitudeTarget", "decode_setpoint", "IGNORE_ROLL_RATE", "IGNORE_PITCH_RATE",
           "IGNORE_YAW_RATE", "IGNORE_RATES", "IGNORE_THRUST", "IGNORE_ATTITUDE"]

IGNORE_ROLL_RATE, IGNORE_PITCH_RATE, IGNORE_YAW_RATE = 1, 2, 4
IGNORE_RATES = 7
IGNORE_THRUST = 64
IGNORE_ATTITUDE = 128


@dataclass(frozen=True)
class AttitudeTarget:
    """An accepted setpoint, in the model frame.

    Attributes
    ----------
    angles : (theta, phi, psi) or None
        Model Euler angles (rad); None when the setpoint ignores the attitude (bit 128).
    euler_rates : (theta_dot, phi_dot, psi_dot)
        Feed-forward (rad/s); zeros where rates are ignored.
    thrust : float or None
        Normalised thrust 0..1; None when ignored (bit 64).
    q : (w, x, y, z) or None
        The normalised quaternion as received (NED/FRD).
    body_rates : (p, q, r)
        FRD body rates as received (ignored ones zero).
    type_mask : int
    """

    angles: tuple[float, float, float] | None
    euler_rates: tuple[float, float, float]
    thrust: float | None
    q: tuple[float, float, float, float] | None
    body_rates: tuple[float, float, float]
    type_mask: int


@functools.lru_cache(maxsize=256)
def _angles_of(q: tuple) -> tuple[float, float, float]:
    """Model Euler angles of a unit quaternion (memoised: setpoint streams repeat values)."""
    th, ph, ps = frames.model_euler_from_quat_ned_frd(q)  # plain floats: the math path
    return float(th), float(ph), float(ps)


@functools.lru_cache(maxsize=256)
def _euler_rates_of(at: tuple, rates: tuple) -> tuple[float, float, float]:
    er = frames.model_euler_rates_from_body_rates_frd(at[0], at[1], at[2], *rates)
    return tuple(float(v) for v in er)


def _finite(*v) -> bool:
    return all(map(math.isfinite, v))


def decode_setpoint(msg, personality: Personality, *, max_body_rate: float,
                    reference=None) -> tuple[AttitudeTarget | None, str | None]:
    """Check and convert a SET_ATTITUDE_TARGET (targeting is checked by the caller).

    Parameters
    ----------
    msg
        A pymavlink SET_ATTITUDE_TARGET (fields q, body_roll_rate, body_pitch_rate,
        body_yaw_rate, thrust, type_mask).
    personality : Personality
    max_body_rate : float
        Largest accepted |body rate|, rad/s.
    reference : (theta, phi, psi), optional
        The current reference attitude, for body rates of an attitude-ignored setpoint.

    Returns
    -------
    (target, None) or (None, reason)
    """
    mask = int(msg.type_mask)
    use_att = not mask & IGNORE_ATTITUDE
    use_thrust = not mask & IGNORE_THRUST
    rate_bits = mask & IGNORE_RATES
    rates_in = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
    used_rates = tuple(0.0 if mask & b else float(r)
                       for b, r in zip((IGNORE_ROLL_RATE, IGNORE_PITCH_RATE, IGNORE_YAW_RATE),
                                       rates_in))
    q = tuple(float(v) for v in msg.q)
    thrust = float(msg.thrust)
    if (use_att and not _finite(*q)) or not _finite(*used_rates) or (use_thrust and not _finite(thrust)):
        return None, "nan"
    if personality.strict_setpoints:
        if not use_thrust:
            return None, "thrust_ignored"
        if rate_bits not in (0, IGNORE_RATES):
            return None, "partial_rates"
    if use_thrust and not 0.0 <= thrust <= 1.0:
        return None, "out_of_range"
    if any(abs(r) > max_body_rate for r in used_rates):
        return None, "out_of_range"
    angles = None
    qn = None
    if use_att:
        n = math.sqrt(sum(v * v for v in q))
        if abs(n - 1.0) > personality.quat_tol:
            return None, "non_unit_quaternion"
        qn = tuple(v / n for v in q)
        angles = _angles_of(qn)
    at = angles if angles is not None else (tuple(reference) if reference is not None else (0.0, 0.0, 0.0))
    if any(used_rates):
        try:
            euler_rates = _euler_rates_of(tuple(at), used_rates)
        except ValueError:
            return None, "out_of_range"
    else:
        euler_rates = (0.0, 0.0, 0.0)
    return AttitudeTarget(angles=angles, euler_rates=euler_rates,
                          thrust=thrust if use_thrust else None, q=qn,
                          body_rates=used_rates, type_mask=mask), None
