"""The one place where MAVLink frames are converted to and from the controller's model frame.

Frames
------
Model (``gs_core``)
    World ENU (x east, y north, z up), body FLU (x forward, y left, z up), ZYX Euler angles:
    yaw ``psi`` about z, then pitch ``theta`` about y, then roll ``phi`` about x.  The model's
    state order is ``(theta, phi, psi)`` = (pitch, roll, yaw), and every function here that
    takes or returns model angles uses that order.  Body -> world is eq. (4.1) of the thesis::

        Gamma = Rz(psi) Ry(theta) Rx(phi)

    so ``theta > 0`` tilts the thrust (body +z) towards world +x at yaw 0 (the nose goes
    *down*) and ``phi > 0`` tilts it towards world -y (the left side goes *up*).
MAVLink
    World NED (x north, y east, z down), body FRD (x forward, y right, z down), Euler
    ``(roll, pitch, yaw)`` as in ``ATTITUDE`` (ZYX, aerospace convention), quaternion
    ``q = [w, x, y, z]`` rotating FRD body vectors to NED (``ATTITUDE_QUATERNION``,
    ``SET_ATTITUDE_TARGET``), body rates ``(rollspeed, pitchspeed, yawspeed)`` in FRD, rad/s.

Vectors
-------
ENU <-> NED is ``(x, y, z) -> (y, x, -z)`` (matrix ``P``); FLU <-> FRD is
``(x, y, z) -> (x, -y, -z)`` (matrix ``D = diag(1, -1, -1)``).  Both are involutions, so
the same matrix converts in both directions.

Attitude (derived, and checked numerically in ``tests/mavwire/test_frames.py``)
------------------------------------------------------------------------------------
The physical attitude is the same in both conventions, hence::

    R_ned_frd = P @ Gamma @ D.

Write ``P = Rx(pi) Rz(-pi/2)`` (check: both equal ``[[0, 1, 0], [1, 0, 0], [0, 0, -1]]``) and
``D = Rx(pi)``.  Conjugation by ``Rx(pi)`` flips the sign of rotations about y and z and
leaves rotations about x alone (``Rx(pi) Rz(a) Rx(pi) = Rz(-a)``,
``Rx(pi) Ry(b) Rx(pi) = Ry(-b)``), so::

    R_ned_frd = Rx(pi) Rz(psi - pi/2) Ry(theta) Rx(phi) Rx(pi)
              = Rz(pi/2 - psi) Ry(-theta) Rx(phi),

which is again a ZYX product.  Therefore:

* MAVLink yaw   = wrap_pi(pi/2 - psi)   (east, psi = 0, is yaw +pi/2 in NED; north is 0);
* MAVLink pitch = -theta                (the model's positive pitch is nose *down*; MAVLink's
  positive pitch is nose *up*);
* MAVLink roll  = +phi                  (both are right side down: the model's phi > 0 tilts
  thrust towards body -y, i.e. to the right, which is MAVLink's positive roll).

Body rates
----------
The model's states are Euler angle *rates*.  With ZYX angles the FLU body rate is::

    omega_flu = [phi_dot - psi_dot sin(theta),
                 theta_dot cos(phi) + psi_dot cos(theta) sin(phi),
                 -theta_dot sin(phi) + psi_dot cos(theta) cos(phi)]

(``skew(omega_flu) = Gamma^T dGamma/dt``) and ``(p, q, r) = D @ omega_flu``.  The inverse is
singular at ``cos(theta) = 0`` (gimbal lock) and raises ``ValueError`` there.

Angles
------
:func:`wrap_pi` wraps to (-pi, pi]; :func:`unwrap` rebuilds a continuous yaw from wrapped
telemetry; :func:`shortest_angle` is the signed difference.

This module depends on numpy and the standard library only.  Every function validates
its inputs: a non-finite value or a wrong shape raises ``ValueError``.
"""
from __future__ import annotations

import math

import numpy as np

from gs_core.angles import wrap_pi as _wrap_scalar
from gs_core.angles import wrap_pi_array as _wrap_array

__all__ = [
    "P_ENU_NED", "D_FLU_FRD",
    "wrap_pi", "unwrap", "shortest_angle",
    "enu_to_ned", "ned_to_enu", "flu_to_frd", "frd_to_flu",
    "gamma", "R_ned_frd_from_quat", "quat_from_R",
    "mavlink_euler_from_model", "model_euler_from_mavlink", "mavlink_yaw_rate_from_model",
    "quat_ned_frd_from_model", "model_euler_from_quat_ned_frd",
    "body_rates_frd_from_model_euler_rates", "model_euler_rates_from_body_rates_frd",
]

#: ENU <-> NED: (x, y, z) -> (y, x, -z).  Symmetric and its own inverse.
P_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
P_ENU_NED.setflags(write=False)
#: FLU <-> FRD: (x, y, z) -> (x, -y, -z).  Its own inverse.
D_FLU_FRD = np.diag([1.0, -1.0, -1.0])
D_FLU_FRD.setflags(write=False)

#: Tolerance on |q| - 1 and on the orthonormality of a rotation matrix.
UNIT_TOL = 1e-3
#: |cos(theta)| below which Euler rates are undefined (gimbal lock).
GIMBAL_TOL = 1e-9


# --------------------------------------------------------------------------- validation
def _finite(name: str, a) -> np.ndarray:
    try:
        arr = np.asarray(a, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric, got {a!r}") from exc
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr!r}")
    return arr


def _vectors(name: str, v, n: int) -> np.ndarray:
    """``v`` as a float array of shape (n,) or (N, n)."""
    arr = _finite(name, v)
    if arr.ndim not in (1, 2) or arr.shape[-1] != n:
        raise ValueError(f"{name} must have shape ({n},) or (N, {n}), got {arr.shape}")
    return arr


def _matrices(name: str, m) -> np.ndarray:
    """``m`` as a float array of shape (3, 3) or (N, 3, 3)."""
    arr = _finite(name, m)
    if arr.ndim not in (2, 3) or arr.shape[-2:] != (3, 3):
        raise ValueError(f"{name} must have shape (3, 3) or (N, 3, 3), got {arr.shape}")
    return arr


def _plain(vals) -> bool:
    """True when every value is a plain finite Python number: the scalar fast path (math
    instead of numpy: ``attitude_setpoint`` went from 146 us to 24 us per call)."""
    for v in vals:
        if type(v) is not float and (type(v) is not int) or not math.isfinite(v):
            return False
    return True


def _xp(vals):
    """The math backend for plain numbers, numpy otherwise (the formulas are shared)."""
    return math if _plain(vals) else np


def _angles(**named) -> list[np.ndarray]:
    """Scalars or equal-length 1-D arrays, broadcast together (plain floats pass through)."""
    if _plain(named.values()):
        return [float(v) for v in named.values()]
    arrs = [_finite(k, a) for k, a in named.items()]
    try:
        out = np.broadcast_arrays(*arrs)
    except ValueError as exc:
        shapes = {k: a.shape for k, a in zip(named, arrs)}
        raise ValueError(f"angle arguments do not broadcast: {shapes}") from exc
    if out[0].ndim > 1:
        raise ValueError(f"angle arguments must be scalars or 1-D, got shape {out[0].shape}")
    return [np.array(a) for a in out]


def _unit_quat(q) -> np.ndarray:
    """``q`` as unit quaternion(s) [w, x, y, z], shape (4,) or (N, 4); |q| must be 1 +- UNIT_TOL."""
    q = _vectors("q", q, 4)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(np.abs(norm - 1.0) > UNIT_TOL):
        raise ValueError(f"q must be a unit quaternion within {UNIT_TOL}, got norm {norm.ravel()}")
    return q / norm


def _scalar(a):
    """0-d arrays out as numpy floats, plain floats and other arrays unchanged."""
    return a if type(a) is float else a[()]


# --------------------------------------------------------------------------- angles
def wrap_pi(a):
    """Wrap angles to (-pi, pi].

    Parameters
    ----------
    a : float or ndarray
        Angle(s), rad.

    Returns
    -------
    float or ndarray
        ``a`` plus a multiple of 2 pi, in (-pi, pi], rad; same shape as ``a``.
    """
    if _plain((a,)):
        return _wrap_scalar(a)
    return _scalar(_wrap_array(_finite("a", a)))


def unwrap(prev_unwrapped, new_wrapped):
    """The angle equal to ``new_wrapped`` modulo 2 pi that is closest to ``prev_unwrapped``.

    Feeding each telemetry yaw through ``prev = unwrap(prev, yaw)`` reconstructs a continuous
    yaw, provided consecutive samples differ by less than pi.

    Parameters
    ----------
    prev_unwrapped : float or ndarray
        Previous continuous angle, rad (any magnitude).
    new_wrapped : float or ndarray
        New angle, rad (any representative modulo 2 pi).

    Returns
    -------
    float or ndarray
        Continuous angle, rad.
    """
    prev = _finite("prev_unwrapped", prev_unwrapped)
    new = _finite("new_wrapped", new_wrapped)
    return _scalar(prev + wrap_pi(new - prev))


def shortest_angle(a, b):
    """Signed shortest rotation from ``b`` to ``a``: ``wrap_pi(a - b)``, rad, in (-pi, pi]."""
    return wrap_pi(_finite("a", a) - _finite("b", b))


# --------------------------------------------------------------------------- vectors
def enu_to_ned(v) -> np.ndarray:
    """World ENU -> NED: (east, north, up) -> (north, east, down).

    Parameters
    ----------
    v : array_like, shape (3,) or (N, 3)
        Position (m) or velocity (m/s) in world ENU.

    Returns
    -------
    ndarray, same shape
        The same vector(s) in world NED.
    """
    return _vectors("v", v, 3) @ P_ENU_NED.T


def ned_to_enu(v) -> np.ndarray:
    """World NED -> ENU: (north, east, down) -> (east, north, up).

    Parameters
    ----------
    v : array_like, shape (3,) or (N, 3)
        Position (m) or velocity (m/s) in world NED.

    Returns
    -------
    ndarray, same shape
        The same vector(s) in world ENU.
    """
    return _vectors("v", v, 3) @ P_ENU_NED.T


def flu_to_frd(v) -> np.ndarray:
    """Body FLU -> FRD: (x, y, z) -> (x, -y, -z).

    Parameters
    ----------
    v : array_like, shape (3,) or (N, 3)
        Body vector(s) in FLU (any unit: m, m/s, body rates rad/s, ...).

    Returns
    -------
    ndarray, same shape
        The same vector(s) in FRD.
    """
    return _vectors("v", v, 3) @ D_FLU_FRD


def frd_to_flu(v) -> np.ndarray:
    """Body FRD -> FLU: (x, y, z) -> (x, -y, -z).

    Parameters
    ----------
    v : array_like, shape (3,) or (N, 3)
        Body vector(s) in FRD, e.g. MAVLink (rollspeed, pitchspeed, yawspeed) in rad/s.

    Returns
    -------
    ndarray, same shape
        The same vector(s) in FLU.
    """
    return _vectors("v", v, 3) @ D_FLU_FRD


# --------------------------------------------------------------------------- rotations
def _R_zyx(z: np.ndarray, y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Rz(z) Ry(y) Rx(x), shape (3, 3) or (N, 3, 3)."""
    cz, sz, cy, sy, cx, sx = np.cos(z), np.sin(z), np.cos(y), np.sin(y), np.cos(x), np.sin(x)
    R = np.array([
        [cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
        [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
        [-sy, cy * sx, cy * cx],
    ])
    return np.moveaxis(R, (0, 1), (-2, -1))


def _zyx_from_R(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(z, y, x) with R = Rz(z) Ry(y) Rx(x), y in [-pi/2, pi/2]."""
    y = np.arctan2(-R[..., 2, 0], np.hypot(R[..., 0, 0], R[..., 1, 0]))
    return np.arctan2(R[..., 1, 0], R[..., 0, 0]), y, np.arctan2(R[..., 2, 1], R[..., 2, 2])


def gamma(theta, phi, psi) -> np.ndarray:
    """The model's body FLU -> world ENU rotation Gamma = Rz(psi) Ry(theta) Rx(phi), eq. (4.1).

    Parameters
    ----------
    theta, phi, psi : float or ndarray, shape () or (N,)
        Model pitch, roll, yaw (rad).

    Returns
    -------
    ndarray, shape (3, 3) or (N, 3, 3)
        ``v_enu = Gamma @ v_flu``.
    """
    theta, phi, psi = _angles(theta=theta, phi=phi, psi=psi)
    return _R_zyx(psi, theta, phi)


def R_ned_frd_from_quat(q) -> np.ndarray:
    """Rotation matrix of a MAVLink quaternion.

    Parameters
    ----------
    q : array_like, shape (4,) or (N, 4)
        Unit quaternion [w, x, y, z] rotating body FRD to world NED (|q| = 1 within 1e-3;
        it is renormalised).

    Returns
    -------
    ndarray, shape (3, 3) or (N, 3, 3)
        ``v_ned = R @ v_frd``.
    """
    w, x, y, z = np.moveaxis(_unit_quat(q), -1, 0)
    R = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
    return np.moveaxis(R, (0, 1), (-2, -1))


def quat_from_R(R) -> np.ndarray:
    """Unit quaternion [w, x, y, z] of a rotation matrix, with w >= 0.

    Parameters
    ----------
    R : array_like, shape (3, 3) or (N, 3, 3)
        Proper rotation matrix (orthonormal within 1e-3, det > 0), e.g. R_ned_frd.

    Returns
    -------
    ndarray, shape (4,) or (N, 4)
        ``q`` with ``R_ned_frd_from_quat(q) == R``.
    """
    R = _matrices("R", R)
    err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-2, -1))
    if np.any(err > UNIT_TOL) or np.any(np.linalg.det(R) <= 0):
        raise ValueError("R must be a proper rotation matrix (orthonormal, det +1)")
    t = np.trace(R, axis1=-2, axis2=-1)
    r = lambda i, j: R[..., i, j]  # noqa: E731
    # Four algebraically equal candidates (Shepperd); keep the best-conditioned one per matrix.
    cand = np.stack([
        np.stack([1 + t, r(2, 1) - r(1, 2), r(0, 2) - r(2, 0), r(1, 0) - r(0, 1)], -1),
        np.stack([r(2, 1) - r(1, 2), 1 + 2 * r(0, 0) - t, r(0, 1) + r(1, 0), r(0, 2) + r(2, 0)], -1),
        np.stack([r(0, 2) - r(2, 0), r(0, 1) + r(1, 0), 1 + 2 * r(1, 1) - t, r(1, 2) + r(2, 1)], -1),
        np.stack([r(1, 0) - r(0, 1), r(0, 2) + r(2, 0), r(1, 2) + r(2, 1), 1 + 2 * r(2, 2) - t], -1),
    ], -2)
    best = np.argmax(np.stack([t, r(0, 0), r(1, 1), r(2, 2)], -1), axis=-1)
    q = np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


# --------------------------------------------------------------------------- attitude
def mavlink_euler_from_model(theta, phi, psi):
    """Model Euler angles -> MAVLink ``ATTITUDE`` Euler angles.

    Parameters
    ----------
    theta, phi, psi : float or ndarray, shape () or (N,)
        Model pitch, roll, yaw (rad; ENU/FLU, ZYX, psi counter-clockwise from east).

    Returns
    -------
    roll, pitch, yaw : float or ndarray
        MAVLink roll = phi, pitch = -theta, yaw = wrap_pi(pi/2 - psi) (rad; NED/FRD, ZYX,
        yaw clockwise from north, in (-pi, pi]).
    """
    theta, phi, psi = _angles(theta=theta, phi=phi, psi=psi)
    return _scalar(phi), _scalar(-theta), wrap_pi(np.pi / 2 - psi)


def mavlink_yaw_rate_from_model(psi_dot):
    """Model yaw rate -> MAVLink yaw rate (``SET_POSITION_TARGET_LOCAL_NED.yaw_rate``).

    Parameters
    ----------
    psi_dot : float or ndarray
        d psi / dt, rad/s (counter-clockwise about world up).

    Returns
    -------
    float or ndarray
        d yaw / dt = -psi_dot, rad/s (clockwise about world down, the derivative of the MAVLink
        yaw of :func:`mavlink_euler_from_model`).
    """
    return _scalar(-_finite("psi_dot", psi_dot))


def model_euler_from_mavlink(roll, pitch, yaw):
    """MAVLink ``ATTITUDE`` Euler angles -> model Euler angles (inverse of
    :func:`mavlink_euler_from_model`).

    Parameters
    ----------
    roll, pitch, yaw : float or ndarray, shape () or (N,)
        MAVLink roll, pitch, yaw (rad; NED/FRD, ZYX).

    Returns
    -------
    theta, phi, psi : float or ndarray
        Model pitch = -pitch, roll = roll, yaw = wrap_pi(pi/2 - yaw) (rad; ENU/FLU, ZYX,
        psi in (-pi, pi]).
    """
    roll, pitch, yaw = _angles(roll=roll, pitch=pitch, yaw=yaw)
    return _scalar(-pitch), _scalar(roll), wrap_pi(np.pi / 2 - yaw)


def quat_ned_frd_from_model(theta, phi, psi) -> np.ndarray:
    """Model Euler angles -> MAVLink quaternion (``SET_ATTITUDE_TARGET``).

    Parameters
    ----------
    theta, phi, psi : float or ndarray, shape () or (N,)
        Model pitch, roll, yaw (rad).

    Returns
    -------
    ndarray, shape (4,) or (N, 4)
        Unit quaternion [w, x, y, z] rotating body FRD to world NED, w >= 0.

    Notes
    -----
    Built as qz(yaw) qy(pitch) qx(roll) from the MAVLink Euler angles, independently of the
    matrix path, so that the tests can check it against ``P @ gamma(...) @ D``.
    """
    roll, pitch, yaw = mavlink_euler_from_model(theta, phi, psi)
    xp = _xp((roll, pitch, yaw))
    if xp is np:
        roll, pitch, yaw = (np.asarray(a) for a in (roll, pitch, yaw))
    cr, sr = xp.cos(roll / 2), xp.sin(roll / 2)
    cp, sp = xp.cos(pitch / 2), xp.sin(pitch / 2)
    cy, sy = xp.cos(yaw / 2), xp.sin(yaw / 2)
    wxyz = [
        cy * cp * cr + sy * sp * sr,
        cy * cp * sr - sy * sp * cr,
        cy * sp * cr + sy * cp * sr,
        sy * cp * cr - cy * sp * sr,
    ]
    if xp is math:
        q = np.array(wxyz)
        return -q if wxyz[0] < 0 else q
    q = np.stack(wxyz, axis=-1)
    return np.where(q[..., :1] < 0, -q, q)


def model_euler_from_quat_ned_frd(q):
    """MAVLink quaternion (``ATTITUDE_QUATERNION``) -> model Euler angles.

    Parameters
    ----------
    q : array_like, shape (4,) or (N, 4)
        Quaternion [w, x, y, z] rotating body FRD to world NED; |q| must be 1 within 1e-3.

    Returns
    -------
    theta, phi, psi : float or ndarray, shape () or (N,)
        Model pitch in [-pi/2, pi/2], roll and yaw in (-pi, pi] (rad), from
        ``Gamma = P @ R_ned_frd @ D``.
    """
    if type(q) in (list, tuple) and len(q) == 4 and _plain(q):
        return _model_euler_from_plain_quat(*q)
    G = P_ENU_NED @ R_ned_frd_from_quat(q) @ D_FLU_FRD
    psi, theta, phi = _zyx_from_R(G)
    return _scalar(theta), wrap_pi(phi), wrap_pi(psi)


def _model_euler_from_plain_quat(w: float, x: float, y: float, z: float):
    """The scalar path of :func:`model_euler_from_quat_ned_frd` for four plain floats (a
    pymavlink message's ``q``): the same formulas with ``math`` (the vehicle decodes one per
    setpoint; numpy took about 0.3 ms). Gamma = P R D only permutes and negates R's entries:
    G00 = R10, G10 = R00, G20 = -R20, G21 = R21, G22 = R22."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if abs(n - 1.0) > UNIT_TOL:
        raise ValueError(f"q must be a unit quaternion within {UNIT_TOL}, got norm [{n}]")
    w, x, y, z = w / n, x / n, y / n, z / n
    r00 = 1 - 2 * (y * y + z * z)
    r10 = 2 * (x * y + w * z)
    r20 = 2 * (x * z - w * y)
    r21 = 2 * (y * z + w * x)
    r22 = 1 - 2 * (x * x + y * y)
    theta = math.atan2(r20, math.hypot(r10, r00))
    return theta, wrap_pi(math.atan2(r21, r22)), wrap_pi(math.atan2(r00, r10))


# --------------------------------------------------------------------------- rates
def body_rates_frd_from_model_euler_rates(theta, phi, psi, theta_dot, phi_dot, psi_dot):
    """Model Euler angle rates -> MAVLink body rates.

    Parameters
    ----------
    theta, phi, psi : float or ndarray, shape () or (N,)
        Model pitch, roll, yaw (rad).  ``psi`` does not enter the result.
    theta_dot, phi_dot, psi_dot : float or ndarray, shape () or (N,)
        Their time derivatives (rad/s).

    Returns
    -------
    p, q, r : float or ndarray
        Body rates in FRD (rad/s): MAVLink rollspeed, pitchspeed, yawspeed.
    """
    th, ph, _, thd, phd, psd = _angles(theta=theta, phi=phi, psi=psi, theta_dot=theta_dot,
                                       phi_dot=phi_dot, psi_dot=psi_dot)
    xp = _xp((th, ph))
    cth, sth, cph, sph = xp.cos(th), xp.sin(th), xp.cos(ph), xp.sin(ph)
    wx = phd - psd * sth
    wy = thd * cph + psd * cth * sph
    wz = -thd * sph + psd * cth * cph
    # FLU -> FRD: (x, y, z) -> (x, -y, -z)
    return _scalar(wx), _scalar(-wy), _scalar(-wz)


def model_euler_rates_from_body_rates_frd(theta, phi, psi, p, q, r):
    """MAVLink body rates -> model Euler angle rates (inverse of
    :func:`body_rates_frd_from_model_euler_rates`).

    Parameters
    ----------
    theta, phi, psi : float or ndarray, shape () or (N,)
        Model pitch, roll, yaw (rad); |cos(theta)| must exceed 1e-9.
    p, q, r : float or ndarray, shape () or (N,)
        Body rates in FRD (rad/s): MAVLink rollspeed, pitchspeed, yawspeed.

    Returns
    -------
    theta_dot, phi_dot, psi_dot : float or ndarray
        Model Euler angle rates (rad/s).

    Raises
    ------
    ValueError
        At gimbal lock, |cos(theta)| <= 1e-9, where the Euler rates are undefined.
    """
    th, ph, _, wx, wy, wz = _angles(theta=theta, phi=phi, psi=psi, p=p, q=q, r=r)
    wy, wz = -wy, -wz  # FRD -> FLU
    cth, sth, cph, sph = np.cos(th), np.sin(th), np.cos(ph), np.sin(ph)
    if np.any(np.abs(cth) <= GIMBAL_TOL):
        raise ValueError("Euler rates are undefined at gimbal lock (cos(theta) == 0)")
    psd = (sph * wy + cph * wz) / cth
    thd = cph * wy - sph * wz
    phd = wx + psd * sth
    return _scalar(thd), _scalar(phd), _scalar(psd)
