"""Identification of a vehicle's inner loop from sampled data (``gsq identify``).

Given what was sent to an autopilot (attitude setpoints, thrust) and what it did (measured
attitude, position), estimate the :class:`~gs_core.vehicle_profile.VehicleProfile`:

Attitude, per axis (pitch theta, roll phi, yaw psi; any consistent angle convention)
    The model of :class:`~gs_core.vehicle_profile.AxisResponse`,
    ``a'' = wn^2 (a_sp(t - delay) - a) - 2 zeta wn a'``, is simulated on the recorded setpoint
    (held between its samples, as the autopilot holds it) from the first measured angle at
    rest, on a uniform grid of ``dt`` (2 ms; exact ZOH discretisation, ``scipy.signal``), and
    sampled at the measurement times. ``(wn, zeta, delay)`` minimise the sum of squared
    differences to the measured angle (``scipy.optimize.least_squares``, bounded, from a small
    grid of starts; a delay between two grid shifts is the linear blend of their responses,
    which keeps the cost smooth in the delay). Reported with the rms residual, the fraction of
    the variance explained (``r2``) and the model's 63 % step time ``lag63``.
Hover thrust
    From the vertical balance of (4.4), ``z'' + g = (g / hover) thrust cos(theta) cos(phi)``
    (``angle_boost``: the autopilot divides by the cosine itself, so without the cosine): a
    least-squares line through the origin over the samples in the air, ``hover = g / slope``.
    When the log carries the autopilot's own estimate (ArduCopter CTUN.ThH) its median is
    used instead.
Drag (linear, per unit mass, x, y, z alike)
    From the horizontal balance of (4.4): the specific thrust ``(z'' + g) / (cos theta cos
    phi)`` along the tilted body axis minus the measured horizontal acceleration is ``drag *
    v``; a least-squares line through the origin. Velocity and acceleration come from the
    positions by a Savitzky-Golay filter on a uniform 50 Hz grid.
Quadratic drag (``drag_quadratic``, 1/m, per axis of the yaw frame)
    Where the flight covers a speed range (:func:`speed_range`: the 95th percentile of the
    horizontal speed at least ``QUADRATIC_MIN_SPEED``, and a tenth of the moving samples at
    half of it or slower), the same balance turned into the yaw frame, per axis ``r_i = drag
    w_i + drag_quadratic w_i |w_i|`` (w = Rz(-psi) v), is fitted for both coefficients (least
    squares through the origin). Otherwise, or when either coefficient comes out negative,
    the linear fit stands and ``drag_quadratic`` is 0, with the reason in the fit's ``note``.

Frames: model ENU/FLU, ZYX Euler angles (thesis §4.1); positions world ENU, m; times s.
Pure computation (numpy, scipy imported inside the functions that need it); no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .vehicle_profile import AxisResponse, VehicleProfile

__all__ = ["AxisFit", "simulate_axis", "fit_axis", "fit_hover", "fit_drag", "fit_drag_quadratic",
           "speed_range", "drag_fit", "profile_drag", "drag_samples", "kinematics", "step_time",
           "IdentifyData", "IdentifyResult", "identify", "AXES", "QUADRATIC_MIN_SPEED"]

#: axis names in the model's Euler order (theta, phi, psi)
AXES = ("pitch", "roll", "yaw")
_DT = 0.002
_DELAY_MAX = 1.0
#: the horizontal speed (95th percentile, m/s) a flight must reach for the quadratic drag fit:
#: at 2 m/s ArduCopter SITL's quadratic term (0.033 v|v|) is a fifth of its drag
QUADRATIC_MIN_SPEED = 2.0


def _vec(name: str, v, n: int | None = None) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array, got shape {a.shape}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{name} must have {n} samples, got {a.shape[0]}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} has non-finite values")
    return a


def _times(name: str, t) -> np.ndarray:
    t = _vec(name, t)
    if t.shape[0] < 2 or np.any(np.diff(t) <= 0):
        raise ValueError(f"{name} must hold at least 2 strictly increasing times")
    return t


# --------------------------------------------------------------------------- the model
def _filter(wn: float, zeta: float, dt: float):
    from scipy.signal import cont2discrete

    b, a, _ = cont2discrete(([wn * wn], [1.0, 2.0 * zeta * wn, wn * wn]), dt, method="zoh")
    return np.asarray(b, dtype=float).reshape(-1), np.asarray(a, dtype=float).reshape(-1)


def _grid_input(grid: np.ndarray, sp_t: np.ndarray, sp: np.ndarray, shift: float) -> np.ndarray:
    """The setpoint held between samples and delayed by ``shift`` s, on ``grid`` (before the
    first sample: the first value)."""
    j = np.searchsorted(sp_t + shift, grid, side="right") - 1
    return sp[np.maximum(j, 0)]


def simulate_axis(t, sp_t, sp, wn: float, zeta: float, delay: float, *, a0: float | None = None,
                  dt: float = _DT) -> np.ndarray:
    """Response of the :class:`AxisResponse` model at times ``t`` (s) to setpoint samples
    ``sp`` (rad) at ``sp_t`` (s), held between samples, starting at rest at ``a0`` (default
    the first setpoint) at ``min(t[0], sp_t[0])``.

    Returns
    -------
    ndarray, shape like ``t``: the model angle, rad.
    """
    from scipy.signal import lfilter

    t = _times("t", t)
    sp_t = _times("sp_t", sp_t)
    sp = _vec("sp", sp, sp_t.shape[0])
    if not (wn > 0 and zeta > 0 and delay >= 0 and dt > 0):
        raise ValueError(f"need wn > 0, zeta > 0, delay >= 0, dt > 0; got {wn}, {zeta}, "
                         f"{delay}, {dt}")
    a0 = float(sp[0]) if a0 is None else float(a0)
    t_start = min(t[0], sp_t[0])
    n = int(math.ceil((t[-1] - t_start) / dt)) + 2
    grid = t_start + dt * np.arange(n)
    b, a = _filter(wn, zeta, dt)
    k = int(math.floor(delay / dt))
    frac = delay / dt - k
    y0 = lfilter(b, a, _grid_input(grid, sp_t, sp, k * dt) - a0)
    y = y0 if frac < 1e-9 else (1 - frac) * y0 + frac * lfilter(
        b, a, _grid_input(grid, sp_t, sp, (k + 1) * dt) - a0)
    return np.interp(t, grid, y) + a0


def step_time(wn: float, zeta: float, delay: float, frac: float = 1.0 - math.exp(-1.0)) -> float:
    """Time at which the model's unit-step response first reaches ``frac``, s (63 %: the
    "lag" that ../shared/autopilots/README.md and docs/vehicle.md report)."""
    t = np.arange(0.0, delay + 20.0 / (zeta * wn) + 1.0, 0.0005)
    y = simulate_axis(t, np.array([-1.0, 0.0]), np.array([0.0, 1.0]), wn, zeta, delay)
    i = int(np.argmax(y >= frac))
    if y[i] < frac:
        return math.nan
    if i == 0:
        return float(t[0])
    return float(t[i - 1] + (frac - y[i - 1]) / (y[i] - y[i - 1]) * (t[i] - t[i - 1]))


@dataclass(frozen=True)
class AxisFit:
    """The fitted response of one axis.

    Attributes
    ----------
    wn, zeta, delay : float
        rad/s, -, s.
    rms : float
        Root-mean-square residual, rad.
    r2 : float
        Fraction of the measured angle's variance (about its mean) the model explains.
    lag63 : float
        Time to 63 % of a step of the fitted model, s.
    n : int
        Samples fitted.
    excitation : float
        Standard deviation of the setpoint over the window, rad.
    """

    wn: float
    zeta: float
    delay: float
    rms: float
    r2: float
    lag63: float
    n: int
    excitation: float

    @property
    def response(self) -> AxisResponse:
        return AxisResponse(self.wn, self.zeta, self.delay)

    def as_dict(self) -> dict:
        return {"wn": self.wn, "zeta": self.zeta, "delay": self.delay, "rms_deg": math.degrees(self.rms),
                "r2": self.r2, "lag63": self.lag63, "samples": self.n,
                "excitation_deg": math.degrees(self.excitation)}


def fit_axis(t, angle, sp_t, sp, *, delay_max: float = _DELAY_MAX, dt: float = _DT,
             min_excitation: float = math.radians(1.0), name: str = "axis") -> AxisFit:
    """Least-squares fit of ``(wn, zeta, delay)`` (module docstring).

    Parameters
    ----------
    t, angle : (N,)
        Measured angle, rad, at times s (strictly increasing).
    sp_t, sp : (M,)
        Setpoint, rad, at times s (strictly increasing), on the same clock.
    delay_max : float
        Largest delay considered, s.
    min_excitation : float
        The setpoint must vary by at least this (std, rad), else ``ValueError``: a setpoint
        that does not move identifies nothing.
    """
    from scipy.optimize import least_squares

    t = _times(f"{name}: t", t)
    angle = _vec(f"{name}: angle", angle, t.shape[0])
    sp_t = _times(f"{name}: sp_t", sp_t)
    sp = _vec(f"{name}: sp", sp, sp_t.shape[0])
    if t.shape[0] < 20:
        raise ValueError(f"{name}: {t.shape[0]} attitude samples are too few to fit (need 20)")
    exc = float(np.std(sp))
    if exc < min_excitation:
        raise ValueError(f"{name}: the setpoint hardly moves (std {math.degrees(exc):.2f} deg < "
                         f"{math.degrees(min_excitation):.2f} deg): nothing to identify")
    a0 = float(angle[0])

    def resid(p):
        return simulate_axis(t, sp_t, sp, p[0], p[1], p[2], a0=a0, dt=dt) - angle

    lo, hi = [0.3, 0.1, 0.0], [200.0, 3.0, delay_max]
    best = None
    for wn0 in (3.0, 8.0, 20.0):
        for d0 in (0.0, 0.05, 0.15, 0.3):
            if d0 > delay_max:
                continue
            try:
                r = least_squares(resid, [wn0, 0.8, d0], bounds=(lo, hi), x_scale=[5.0, 0.3, 0.05],
                                  diff_step=[1e-3, 1e-3, 2e-2], max_nfev=200)
            except ValueError:
                continue
            if best is None or r.cost < best.cost:
                best = r
    if best is None:
        raise ValueError(f"{name}: the fit failed")
    wn, zeta, delay = (float(v) for v in best.x)
    res = best.fun
    var = float(np.var(angle))
    r2 = 1.0 - float(np.mean(res ** 2)) / var if var > 0 else math.nan
    return AxisFit(wn, zeta, delay, float(np.sqrt(np.mean(res ** 2))), r2,
                   step_time(wn, zeta, delay), int(t.shape[0]), exc)


# --------------------------------------------------------------------------- thrust, drag
def kinematics(t_pos, pos, *, rate: float = 50.0, window: float = 0.5):
    """Velocity and acceleration (world ENU) from positions by Savitzky-Golay differentiation.

    Returns
    -------
    (tg, v, a) : uniform times (s), (K, 3) m/s, (K, 3) m/s^2
    """
    from scipy.signal import savgol_filter

    t_pos = _times("t_pos", t_pos)
    pos = np.asarray(pos, dtype=float)
    if pos.shape != (t_pos.shape[0], 3) or not np.all(np.isfinite(pos)):
        raise ValueError(f"pos must be finite with shape ({t_pos.shape[0]}, 3), got {pos.shape}")
    tg = np.arange(t_pos[0], t_pos[-1], 1.0 / rate)
    if tg.shape[0] < 10:
        raise ValueError("positions span too short a time for velocities (need 0.2 s)")
    p = np.column_stack([np.interp(tg, t_pos, pos[:, i]) for i in range(3)])
    w = max(5, int(round(window * rate)) | 1)
    w = min(w, tg.shape[0] - (1 - tg.shape[0] % 2))
    v = savgol_filter(p, w, 2, deriv=1, delta=1.0 / rate, axis=0)
    a = savgol_filter(p, w, 2, deriv=2, delta=1.0 / rate, axis=0)
    return tg, v, a


def fit_hover(thrust, theta, phi, az, g: float, *, angle_boost: bool) -> tuple[float, float]:
    """Hover thrust from the vertical balance (module docstring).

    Parameters
    ----------
    thrust : (N,) normalised thrust sent (0..1)
    theta, phi : (N,) measured pitch and roll, rad (model)
    az : (N,) vertical acceleration, m/s^2 (up)
    g : float

    Returns
    -------
    (hover, rms) : hover thrust, rms residual of the vertical acceleration (m/s^2)
    """
    thrust = _vec("thrust", thrust)
    n = thrust.shape[0]
    c = np.cos(_vec("theta", theta, n)) * np.cos(_vec("phi", phi, n))
    az = _vec("az", az, n)
    if n < 10:
        raise ValueError(f"{n} in-air thrust samples are too few for the hover thrust (need 10)")
    x = thrust if angle_boost else thrust * c
    y = az + g
    sxx = float(x @ x)
    if sxx <= 0:
        raise ValueError("the thrust sent is zero throughout: no hover thrust")
    k = float(x @ y) / sxx
    if not k > 0:
        raise ValueError("the vertical acceleration does not follow the thrust: no hover thrust")
    hover = g / k
    return hover, float(np.sqrt(np.mean((k * x - y) ** 2)))


def fit_drag(v, a, theta, phi, psi, g: float) -> tuple[float, float]:
    """Linear drag per unit mass (1/s) from the horizontal balance (module docstring).

    Parameters
    ----------
    v, a : (N, 3) velocity and acceleration, world ENU
    theta, phi, psi : (N,) measured attitude, rad (model ZYX)

    Returns
    -------
    (drag, rms) : 1/s, rms residual of the horizontal acceleration (m/s^2)
    """
    v, rx, ry, _, _ = _horizontal_balance(v, a, theta, phi, psi, g)
    n = v.shape[0]
    r = np.concatenate([rx, ry])
    vh = np.concatenate([v[:, 0], v[:, 1]])
    svv = float(vh @ vh)
    if svv < 1e-6 * max(n, 1):
        raise ValueError("the vehicle hardly moved horizontally: no drag estimate")
    d = float(vh @ r) / svv
    return d, float(np.sqrt(np.mean((r - d * vh) ** 2)))


def _horizontal_balance(v, a, theta, phi, psi, g: float):
    """(v, rx, ry, cos psi, sin psi): the checked velocity (N, 3) and the drag acceleration of
    the horizontal balance (specific thrust minus measured acceleration, world ENU x and y)."""
    v = np.asarray(v, dtype=float)
    a = np.asarray(a, dtype=float)
    n = v.shape[0]
    if v.shape != (n, 3) or a.shape != (n, 3):
        raise ValueError(f"v and a must have shape (N, 3), got {v.shape}, {a.shape}")
    th, ph, ps = _vec("theta", theta, n), _vec("phi", phi, n), _vec("psi", psi, n)
    cth, sth, cph, sph, cps, sps = np.cos(th), np.sin(th), np.cos(ph), np.sin(ph), np.cos(ps), np.sin(ps)
    u1 = (a[:, 2] + g) / (cth * cph)
    rx = u1 * (cps * sth * cph + sps * sph) - a[:, 0]
    ry = u1 * (sps * sth * cph - cps * sph) - a[:, 1]
    return v, rx, ry, cps, sps


def _yaw_frame_balance(v, a, theta, phi, psi, g: float):
    """(w, r): the horizontal velocity and the drag acceleration of the horizontal balance
    (specific thrust minus measured acceleration), both in the yaw frame, stacked (2N,)."""
    v, rx, ry, cps, sps = _horizontal_balance(v, a, theta, phi, psi, g)
    w = np.concatenate([cps * v[:, 0] + sps * v[:, 1], -sps * v[:, 0] + cps * v[:, 1]])
    r = np.concatenate([cps * rx + sps * ry, -sps * rx + cps * ry])
    return w, r


def fit_drag_quadratic(v, a, theta, phi, psi, g: float) -> tuple[float, float, float]:
    """Linear (1/s) and quadratic (1/m) drag per unit mass from the horizontal balance in the
    yaw frame (module docstring), both fitted; no sign constraint (the caller judges).

    Returns
    -------
    (drag, drag_quadratic, rms) : 1/s, 1/m, rms residual of the horizontal acceleration (m/s^2)
    """
    w, r = _yaw_frame_balance(v, a, theta, phi, psi, g)
    X = np.column_stack([w, w * np.abs(w)])
    if float(w @ w) < 1e-6 * max(w.shape[0], 1):
        raise ValueError("the vehicle hardly moved horizontally: no drag estimate")
    coef, *_ = np.linalg.lstsq(X, r, rcond=None)
    d, q = (float(c) for c in coef)
    return d, q, float(np.sqrt(np.mean((r - X @ coef) ** 2)))


def speed_range(v, min_speed: float = QUADRATIC_MIN_SPEED) -> tuple[bool, dict]:
    """Whether the horizontal speeds in ``v`` (N, 3) span enough range for the quadratic drag
    fit, and the numbers: ``speed_p95`` (the 95th percentile, m/s) at least ``min_speed``, and
    ``speed_p10`` (the 10th percentile of the samples moving faster than 0.2 m/s) at most half
    of ``speed_p95`` (one speed alone cannot tell v from v|v|)."""
    v = np.asarray(v, dtype=float)
    s = np.hypot(v[:, 0], v[:, 1])
    moving = s[s > 0.2]
    p95 = float(np.percentile(s, 95)) if s.shape[0] else 0.0
    p10 = float(np.percentile(moving, 10)) if moving.shape[0] else 0.0
    info = {"speed_p95": p95, "speed_p10": p10, "min_speed": float(min_speed)}
    return bool(p95 >= min_speed and moving.shape[0] >= 10 and p10 <= 0.5 * p95), info


def drag_fit(v, a, theta, phi, psi, g: float, *, params_drag: float = 0.0,
             min_speed: float = QUADRATIC_MIN_SPEED) -> dict:
    """The drag part of a profile from in-air samples: the ``[profile.fit.drag]`` table.

    Keys: ``drag_total`` (1/s, the linear-only fit, params' drag included), ``rms_accel``
    (m/s^2, of the linear fit), ``samples``, ``params_drag``, the speed range (``speed_p95``,
    ``speed_p10``, ``min_speed``), and ``drag_quadratic`` (1/m, 0 unless fitted) with
    ``drag_linear_total`` and ``rms_accel_quadratic`` when both were fitted, else ``note``
    (why not). The profile's ``drag`` is ``drag_linear_total`` (or ``drag_total``) minus
    ``params_drag``, never below 0.

    Raises
    ------
    ValueError
        The vehicle hardly moved horizontally.
    """
    d, rms = fit_drag(v, a, theta, phi, psi, g)
    out = {"drag_total": d, "rms_accel": rms, "samples": int(np.asarray(v).shape[0]),
           "params_drag": float(params_drag)}
    ok, info = speed_range(v, min_speed)
    out.update(info)
    out["drag_quadratic"] = 0.0
    if not ok:
        out["note"] = (f"linear drag only: the horizontal speed (95th percentile "
                       f"{info['speed_p95']:.2f} m/s, 10th of the moving samples "
                       f"{info['speed_p10']:.2f} m/s) needs {min_speed:g} m/s or more with a "
                       "tenth of the moving samples at half of it or slower: too narrow a range "
                       "to tell v from v|v|")
        return out
    d2, q, rms2 = fit_drag_quadratic(v, a, theta, phi, psi, g)
    if q < 0 or d2 < 0:
        out["note"] = (f"linear drag only: the two-coefficient fit came out negative "
                       f"({d2:.4g} 1/s, {q:.4g} 1/m)")
        return out
    out.update(drag_quadratic=q, drag_linear_total=d2, rms_accel_quadratic=rms2)
    return out


def profile_drag(fit: dict) -> tuple[float, float]:
    """(drag, drag_quadratic) of a profile from a :func:`drag_fit` table: the linear part in
    excess of the params' (never below 0) and the quadratic coefficient."""
    total = fit.get("drag_linear_total", fit.get("drag_total", fit.get("params_drag", 0.0)))
    return max(0.0, total - fit.get("params_drag", 0.0)), float(fit.get("drag_quadratic", 0.0))


def _in_air(tk, t_pos, pos):
    """Which samples of the grid ``tk`` are in the air: 0.5 m above the lowest point of the
    positions (all of them when the log never shows the ground, i.e. starts and ends
    airborne)."""
    z = np.interp(tk, _times("t_pos", t_pos), np.asarray(pos, float)[:, 2])
    return (z > np.min(z) + 0.5) | (np.ptp(z) < 0.5)


def _attitude_at(tk, t_att, att):
    """theta, phi, psi (rad; psi unwrapped) of ``att`` (N, 3) at the times ``tk``."""
    return (np.interp(tk, t_att, att[:, 0]), np.interp(tk, t_att, att[:, 1]),
            np.interp(tk, t_att, np.unwrap(att[:, 2])))


def drag_samples(t_pos, pos, t_att, att, window=None):
    """In-air samples for the drag balance: (v, a, theta, phi, psi) on the 50 Hz grid of
    :func:`kinematics`, where the vehicle is 0.5 m above its lowest point (all of it when it
    never was lower) within ``window`` (t0, t1) s. ``att`` (N, 3): (theta, phi, psi), rad."""
    t_att = _times("t_att", t_att)
    att = np.asarray(att, dtype=float)
    tk, v, a = kinematics(t_pos, pos)
    air = _in_air(tk, t_pos, pos)
    air &= (tk >= t_att[0]) & (tk <= t_att[-1])
    if window is not None:
        air &= (tk >= window[0]) & (tk <= window[1])
    if np.count_nonzero(air) < 10:
        raise ValueError("the vehicle was not 0.5 m above its lowest point long enough: "
                         "no drag fit")
    tk, v, a = tk[air], v[air], a[air]
    return (v, a, *_attitude_at(tk, t_att, att))


# --------------------------------------------------------------------------- all of it
@dataclass
class IdentifyData:
    """Inputs of :func:`identify`, one clock (s), model frame.

    Attributes
    ----------
    t_att : (N,) ; att : (N, 3) measured (theta, phi, psi), rad
    t_sp : (M,) ; sp : (M, 3) setpoint (theta, phi, psi), rad ; thrust : (M,) 0..1 (NaN: none)
    t_pos : (K,) ; pos : (K, 3) world ENU, m (optional: no hover or drag without it)
    hover_estimate : float or None
        The autopilot's own hover-thrust estimate (ArduCopter CTUN.ThH), used as is.
    window : (t0, t1) or None
        The part to fit, s (default: where setpoints and attitude overlap).
    """

    t_att: np.ndarray
    att: np.ndarray
    t_sp: np.ndarray
    sp: np.ndarray
    thrust: np.ndarray
    t_pos: np.ndarray | None = None
    pos: np.ndarray | None = None
    hover_estimate: float | None = None
    window: tuple[float, float] | None = None
    notes: list = field(default_factory=list)


@dataclass
class IdentifyResult:
    """What :func:`identify` found: the profile, per-axis fits, and the series for the plot."""

    profile: VehicleProfile
    axes: dict
    hover: dict
    drag: dict
    series: dict
    notes: list


def _unwrap_to(ref_t, ref, t, a):
    """``a`` unwrapped and shifted by whole turns to start near ``ref`` at the same time."""
    a = np.unwrap(a)
    r0 = float(np.interp(t[0], ref_t, ref))
    return a + 2 * math.pi * round((r0 - a[0]) / (2 * math.pi))


def identify(data: IdentifyData, *, name: str, source: str, g: float = 9.8,
             params_drag: float = 0.0, angle_boost: bool | None = False,
             delay_max: float = _DELAY_MAX,
             quadratic_min_speed: float = QUADRATIC_MIN_SPEED) -> IdentifyResult:
    """Fit every part of a :class:`VehicleProfile` (module docstring).

    Parameters
    ----------
    data : IdentifyData
    name, source : str
        The profile's name and ``source`` (the command that produced it).
    g : float
    params_drag : float
        The linear drag per unit mass the design's params already have (``Params.drag[0]``);
        the profile's ``drag`` is the excess, never below 0.
    angle_boost : bool or None
        Whether the autopilot divides the thrust by cos(tilt) (ArduCopter in GUIDED_NOGPS);
        None: the hypothesis whose vertical balance fits better, by 10 % at least (else
        False).
    quadratic_min_speed : float
        The speed (m/s) the flight must reach for the quadratic drag fit (:func:`speed_range`).

    Raises
    ------
    ValueError
        Too little data or excitation (the message names the axis and what is missing).
    """
    t_att = _times("t_att", data.t_att)
    att = np.asarray(data.att, dtype=float)
    t_sp = _times("t_sp", data.t_sp)
    sp = np.asarray(data.sp, dtype=float)
    if att.shape != (t_att.shape[0], 3) or sp.shape != (t_sp.shape[0], 3):
        raise ValueError(f"att and sp must have shape (N, 3); got {att.shape}, {sp.shape}")
    thrust = _vec("thrust", np.nan_to_num(np.asarray(data.thrust, float), nan=-1.0), t_sp.shape[0])
    w0 = max(t_att[0], t_sp[0])
    w1 = min(t_att[-1], t_sp[-1])
    if data.window is not None:
        w0, w1 = max(w0, data.window[0]), min(w1, data.window[1])
    if not w1 - w0 > 1.0:
        raise ValueError(f"setpoints and attitude overlap for {max(w1 - w0, 0):.2f} s only "
                         "(need more than 1 s)")
    ma = (t_att >= w0) & (t_att <= w1)
    ms = (t_sp >= w0 - delay_max) & (t_sp <= w1)
    ta, aa = t_att[ma], att[ma]
    ts, ss = t_sp[ms], sp[ms]
    fits, series = {}, {"t": ta}
    for i, ax in enumerate(AXES):
        s_i, a_i = ss[:, i], aa[:, i]
        if ax == "yaw":
            s_i = np.unwrap(s_i)
            a_i = _unwrap_to(ts, s_i, ta, a_i)
        f = fit_axis(ta, a_i, ts, s_i, delay_max=delay_max, name=ax)
        fits[ax] = f
        series[ax] = {"measured": a_i, "model": simulate_axis(ta, ts, s_i, f.wn, f.zeta, f.delay,
                                                               a0=float(a_i[0])),
                      "t_sp": ts, "setpoint": s_i}
    notes = list(data.notes)
    hover: dict = {}
    drag: dict = {}
    if data.hover_estimate is not None:
        hover = {"hover_thrust": float(data.hover_estimate), "method": "autopilot estimate"}
    if data.t_pos is not None and data.pos is not None:
        tk, v, a = kinematics(data.t_pos, data.pos)
        air = (tk >= w0) & (tk <= w1) & _in_air(tk, data.t_pos, data.pos)
        if np.count_nonzero(air) < 10:
            notes.append("the vehicle was not 0.5 m above its lowest point long enough: "
                         "no hover thrust or drag fit")
        else:
            tk, v, a = tk[air], v[air], a[air]
            th, ph, ps = _attitude_at(tk, ta, aa)
            if not hover:
                j = np.searchsorted(t_sp, tk, side="right") - 1
                thr = thrust[np.maximum(j, 0)]
                ok = thr >= 0
                if np.count_nonzero(ok) >= 10:
                    args = (thr[ok], th[ok], ph[ok], a[ok, 2], g)
                    if angle_boost is None:
                        h0, r0 = fit_hover(*args, angle_boost=False)
                        h1, r1 = fit_hover(*args, angle_boost=True)
                        angle_boost = bool(r1 < 0.9 * r0)
                        notes.append(f"angle boost {'detected' if angle_boost else 'not detected'}: "
                                     f"vertical rms {r1:.3f} m/s^2 with, {r0:.3f} without")
                    h, rms = fit_hover(*args, angle_boost=angle_boost)
                    hover = {"hover_thrust": h, "rms_accel": rms, "samples": int(np.count_nonzero(ok)),
                             "method": "vertical balance"}
                else:
                    notes.append("no thrust in the setpoints: no hover thrust fit")
            try:
                drag = drag_fit(v, a, th, ph, ps, g, params_drag=params_drag,
                                min_speed=quadratic_min_speed)
            except ValueError as e:
                notes.append(f"drag: {e}")
    else:
        notes.append("no positions: no hover thrust (unless the log has the autopilot's) or drag fit")
    angle_boost = bool(angle_boost)
    if "hover_thrust" not in hover:
        raise ValueError("no hover thrust: " + "; ".join(notes or ["no thrust or position data"]))
    h = float(hover["hover_thrust"])
    if not 0 < h < 1:
        raise ValueError(f"the fitted hover thrust {h:.3f} is outside (0, 1): the thrust does not "
                         "explain the vertical motion")
    d_excess, d_quad = profile_drag(drag) if drag else (0.0, 0.0)
    fit = {ax: fits[ax].as_dict() for ax in AXES}
    fit["hover"] = hover
    if drag:
        fit["drag"] = drag
    fit["window_s"] = [float(w0), float(w1)]
    prof = VehicleProfile(name=name, hover_thrust=h, angle_boost=angle_boost, drag=d_excess,
                          drag_quadratic=d_quad, roll=fits["roll"].response, pitch=fits["pitch"].response,
                          yaw=fits["yaw"].response, source=source, fit=fit)
    return IdentifyResult(prof, fits, hover, drag, series, notes)
