"""The airframe: the offline simulation's plant plus what an autopilot and the ground add.

One step of ``h = 1 / rate`` (default 1 ms)::

    u_cmd = limits(attitude_loop(command, state))        # motors off when disarmed: u_cmd = 0
    u     = u + (1 - exp(-h / motor_tau)) (u_cmd - u)     # first-order motor lag (exact ZOH)
    ground contact, else  state = rk4_step(state, u, h)   # RK4 of (4.4), as sim.plant.Plant

An optional drag law beyond the model's linear k1..k3 (``aero``, e.g. ArduPilot SITL's frame
drag, :class:`sim.vehicle.aero.SitlFrameDrag`) is evaluated at the start of each step from the
state and the lagged thrust ``u1`` and held over the step with the wind (as u is): the drag held
differs from the drag at the step's end by about ``k h`` of itself (3e-4 for k = 0.3 1/s, h = 1
ms).

Ground: z = 0 is the ground and z >= 0 always. On the ground the vehicle rests level, at rest
(velocities, rates, roll and pitch zero) and is not integrated until its thrust lifts it,
``u1 + wind_z > g``. When a step ends below z = 0 it touches down: z = 0 and the velocities,
rates, roll and pitch are zeroed (a landing gear that absorbs the impact; ``touchdown_speed``
keeps the vertical speed of the last touchdown). A non-finite state (the integration blew up)
puts the vehicle back on the ground at its last finite position and counts ``resets``.

The integration is the plant's: :class:`sim.plant.Plant` holds the state, the wind and the
seeded measurement noise, and each step is :func:`gs_core.model.rk4_step` with the plant's
parameters, step and wind, the very function ``Plant.step`` calls. It is called directly
because u changes at every step here (attitude loop, motor lag), where ``Plant.step``'s input
validation would cost more than the integration itself (19 us against 8 us per step); the
plant's state is synchronised before every measurement.

Pure: no I/O, no clock; the same commands give the same states bit for bit.
"""
from __future__ import annotations

import math

import numpy as np

from gs_core.config import Limits
from gs_core.model import (IPHI, IPHID, IPSI, IPSID, ITHETA, ITHETAD, IVEL, IVX, IVY, IVZ, IZ, NX,
                           rk4_step)
from gs_core.params import Params
from sim.plant import Plant

from .attitude import AttitudeCommand, AttitudeLoop

__all__ = ["Airframe", "WanderingError", "BandError", "EstimateError", "SINES_PER_BAND"]


#: frequencies x tau of an estimate error's six sines: log-spaced over a factor 4, scaled so
#: that the mean of cos(2 pi c_i lag / tau) (the autocorrelation) is 1/e at lag = tau
HEIGHT_ERROR_SHAPE = (0.0817238, 0.1078352, 0.1422893, 0.1877519, 0.2477401, 0.3268951)


class WanderingError:
    """An autopilot estimator's slowly wandering error on one axis, smooth like a filter's: a
    sum of six sines of std ``sigma`` (m) whose frequencies (``HEIGHT_ERROR_SHAPE / tau``) give
    an autocorrelation that falls to 1/e at ``tau`` (s), their phases drawn from
    ``numpy.random.default_rng(stream)``. ``(0, 0)``: none (always 0).

    Raises
    ------
    ValueError
        ``sigma``, ``tau`` not finite, negative, or one of them 0 and not the other.
    """

    def __init__(self, sigma: float, tau: float, stream, name: str = "error") -> None:
        sigma, tau = float(sigma), float(tau)
        if not (math.isfinite(sigma) and math.isfinite(tau) and sigma >= 0 and tau >= 0
                and (sigma == 0) == (tau == 0)):
            raise ValueError(f"{name} must be (sigma, tau), both > 0 or both 0, got {(sigma, tau)!r}")
        self.amp = sigma * math.sqrt(2.0 / len(HEIGHT_ERROR_SHAPE))
        self.w = [2.0 * math.pi * c / tau for c in HEIGHT_ERROR_SHAPE] if tau else []
        self.phi = (2.0 * math.pi * np.random.default_rng(stream).random(len(HEIGHT_ERROR_SHAPE))).tolist()

    def __bool__(self) -> bool:
        return bool(self.w)

    def __call__(self, t: float) -> float:
        """The error at simulated time t, m."""
        return self.amp * sum(math.sin(w * t + p) for w, p in zip(self.w, self.phi))


#: sines per frequency band of a :class:`BandError`
SINES_PER_BAND = 4


class BandError:
    """The faster part of an estimator's error on one axis: for each band ``(f_lo, f_hi, rms)``
    (Hz, Hz, m), ``SINES_PER_BAND`` = K sines, together of std ``rms``, one in each of the K
    log-spaced slices of the band (at f_lo (f_hi / f_lo)^((j + u_j) / K), u_j uniform in [0, 1):
    two axes share no frequency, so their errors are uncorrelated), the u_j and the phases drawn
    from ``numpy.random.default_rng(stream)``. Its spectrum is the bands' as measured (octave bands of
    PX4 SIH's EKF error in flight: ``sim.vehicle.config.PX4_ESTIMATE_BANDS``); ``()``: none.

    Raises
    ------
    ValueError
        A band that is not three finite numbers with 0 < f_lo < f_hi and rms >= 0.
    """

    def __init__(self, bands, stream, name: str = "estimate_bands") -> None:
        rng = np.random.default_rng(stream)
        freqs, amps = [], []
        for band in bands:
            try:
                lo, hi, rms = (float(v) for v in band)
            except (TypeError, ValueError):
                raise ValueError(f"{name}: a band must be (f_lo Hz, f_hi Hz, rms m), got {band!r}") from None
            if not (all(map(math.isfinite, (lo, hi, rms))) and 0.0 < lo < hi and rms >= 0.0):
                raise ValueError(f"{name}: a band needs 0 < f_lo < f_hi and rms >= 0, got {band!r}")
            if rms == 0.0:
                continue
            k = SINES_PER_BAND
            u = rng.random(k)
            freqs += [lo * (hi / lo) ** ((j + float(u[j])) / k) for j in range(k)]
            amps += [rms * math.sqrt(2.0 / k)] * k
        self.w = [2.0 * math.pi * f for f in freqs]
        self.amp = amps
        self.phi = (2.0 * math.pi * rng.random(len(freqs))).tolist()

    def __bool__(self) -> bool:
        return bool(self.w)

    def __call__(self, t: float) -> float:
        """The error at simulated time t, m."""
        return sum(a * math.sin(w * t + p) for a, w, p in zip(self.amp, self.w, self.phi))


class EstimateError:
    """One axis' estimator error: a :class:`WanderingError` plus a :class:`BandError`."""

    def __init__(self, wander: WanderingError, fast: BandError) -> None:
        self.parts = [e for e in (wander, fast) if e]

    def __bool__(self) -> bool:
        return bool(self.parts)

    def __call__(self, t: float) -> float:
        """The error at simulated time t, m."""
        return sum(e(t) for e in self.parts) if self.parts else 0.0


class Airframe:
    """Plant + attitude loop + motor limits + motor lag + ground (module docstring).

    Parameters
    ----------
    params : Params
        Physical parameters (thesis Appendix A by default).
    rate : float
        Plant (and attitude loop) rate, Hz.
    limits : Limits or None
        Motor limits on u (None: none).
    motor_tau : float
        Motor time constant, s (0: no lag).
    loop : AttitudeLoop, optional
        Default: wn 25, zeta 0.8 (roll/pitch), 12 / 0.9 (yaw), with the params' drag.
    wind : (3,) or None
        Constant disturbance acceleration, world ENU, m/s^2.
    noise : (pos_std, yaw_std)
        Measurement noise of :meth:`measure` (m, rad), seeded with ``seed``.
    height_error : (sigma, tau)
        An autopilot estimator's slowly wandering height error added to the measured z
        (:class:`WanderingError`: std ``sigma`` m, 1/e time ``tau`` s, phases seeded with
        ``seed``, its own stream); (0, 0): none. PX4 SIH's EKF measured 0.31-0.39 m, 5.6-6.9 s
        and about 0.011 m per 0.1 s in the air (docs/vehicle.md).
    horizontal_error : (sigma, tau)
        The same on the measured x and on y (each its own stream); (0, 0): none. PX4 SIH's EKF
        in the air: 0.15 m, 4.5 s (docs/vehicle.md).
    estimate_bands : dict or None
        The errors' faster part (:class:`BandError`): ``{"horizontal": bands, "vertical":
        bands}`` added to x and y, and to z (each axis its own stream); None: none.
    x0 : (12,), optional
        Initial state (default: at rest on the ground at the origin, yaw 0).
    aero : callable or None
        Extra drag ``aero(vx, vy, vz, theta, phi, psi, u1) -> (ax, ay, az)`` (world ENU,
        m/s^2) added to the wind each step (module docstring); None: none (the model's k1..k3
        only).
    """

    def __init__(self, params: Params | None = None, *, rate: float = 1000.0,
                 limits: Limits | None = None, motor_tau: float = 0.02,
                 loop: AttitudeLoop | None = None, wind=None, noise=(0.0, 0.0),
                 height_error=(0.0, 0.0), horizontal_error=(0.0, 0.0), estimate_bands=None,
                 seed: int | None = 0, x0=None, aero=None) -> None:
        self.params = Params() if params is None else params
        self.aero = aero
        pos, yaw = (float(v) for v in noise)
        self.plant = Plant(self.params, rate=rate, wind=wind, output_noise=(pos, pos, pos, yaw),
                           seed=seed)
        self.rate = self.plant.rate
        self.h = self.plant.h
        if motor_tau < 0 or not math.isfinite(motor_tau):
            raise ValueError(f"motor_tau must be >= 0, got {motor_tau!r}")
        self.motor_tau = float(motor_tau)
        self._alpha = 1.0 if motor_tau == 0 else 1.0 - math.exp(-self.h / motor_tau)
        self.limits = limits
        self._lo = None if limits is None else tuple(limits.lower)
        self._hi = None if limits is None else tuple(limits.upper)
        self.loop = loop if loop is not None else AttitudeLoop(drag=self.params.drag[3:])
        self._wind = self.plant.wind  # validated (None when zero)
        self._wz = 0.0 if self._wind is None else float(self._wind[2])
        self._w_aero = np.zeros(3)  # wind + aero drag of the current step
        s0 = 0 if seed is None else int(seed)
        # per axis x, y, z: streams [seed, 2], [seed, 3], [seed, 1] (z's as before x and y
        # came), the faster parts' [seed, 4], [seed, 5], [seed, 6]
        bands = estimate_bands or {}
        unknown = set(bands) - {"horizontal", "vertical"}
        if unknown:
            raise ValueError(f"estimate_bands: unknown keys {sorted(unknown)}; known: horizontal, vertical")
        hb, vb = bands.get("horizontal", ()), bands.get("vertical", ())
        self._est_err = [EstimateError(WanderingError(*horizontal_error, [s0, 2], "horizontal_error"),
                                       BandError(hb, [s0, 4], "estimate_bands.horizontal")),
                         EstimateError(WanderingError(*horizontal_error, [s0, 3], "horizontal_error"),
                                       BandError(hb, [s0, 5], "estimate_bands.horizontal")),
                         EstimateError(WanderingError(*height_error, [s0, 1], "height_error"),
                                       BandError(vb, [s0, 6], "estimate_bands.vertical"))]
        self._est_err_on = [(i, e) for i, e in enumerate(self._est_err) if e]
        self.reset(x0)

    def set_motor_tau(self, tau: float) -> None:
        """Change the motor time constant (a parameter write)."""
        if tau < 0 or not math.isfinite(tau):
            raise ValueError(f"motor_tau must be >= 0, got {tau!r}")
        self.motor_tau = float(tau)
        self._alpha = 1.0 if tau == 0 else 1.0 - math.exp(-self.h / tau)

    def reset(self, x0=None) -> None:
        """State ``x0`` (default: on the ground at the origin), motors off, time 0."""
        x0 = np.zeros(NX) if x0 is None else np.array(x0, dtype=float)
        if x0[IZ] < 0:
            raise ValueError(f"initial altitude must be >= 0, got {x0[IZ]}")
        self.plant.reset(x0)
        self._x = self.plant.x.tolist()

        self.steps = 0
        self.u = [0.0, 0.0, 0.0, 0.0]      # actual (lagged) input
        self.u_cmd = [0.0, 0.0, 0.0, 0.0]  # commanded input after limits
        self.on_ground = x0[IZ] <= 0.0 and not np.any(x0[IVEL])
        if self.on_ground:
            self._settle()
        self.touchdown_speed = 0.0
        self.resets = 0

    # -- state -----------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulated time, s (``steps * h``)."""
        return self.steps * self.h

    @property
    def x(self) -> list[float]:
        """True state (12,) as a list (a copy), model frame, yaw unwrapped."""
        return list(self._x)

    def measure(self) -> list[float]:
        """(x, y, z, psi) plus the seeded noise and the estimate errors (``horizontal_error`` on
        x, y, ``height_error`` on z, each with its ``estimate_bands``); psi wrapped to (-pi, pi]."""
        self.plant.x = np.array(self._x)
        y = self.plant.measure_output().tolist()
        t = self.t
        for i, e in self._est_err_on:
            y[i] += e(t)
        return y

    def height_error(self, t: float) -> float:
        """The estimator's height error at simulated time t, m (``height_error`` and its
        ``estimate_bands``; 0 if none)."""
        return self._est_err[2](t)

    def horizontal_error(self, t: float) -> tuple[float, float]:
        """The estimator's (x, y) error at simulated time t, m (``horizontal_error`` and its
        ``estimate_bands``; 0 if none)."""
        return self._est_err[0](t), self._est_err[1](t)

    def _settle(self) -> None:
        """Rest on the ground: z = 0, level, no motion (x, y, yaw kept)."""
        x = self._x
        x[IZ] = 0.0
        x[ITHETA] = x[IPHI] = 0.0
        for i in range(6, 12):
            x[i] = 0.0

    # -- stepping --------------------------------------------------------------
    def step(self, cmd: AttitudeCommand | None) -> None:
        """One plant step with the attitude loop tracking ``cmd`` (None: motors off)."""
        x = self._x
        if cmd is None:
            c1 = c2 = c3 = c4 = 0.0
            off = getattr(self.loop, "motors_off", None)
            if off is not None:
                off()
        else:
            c1, c2, c3, c4 = self.loop(cmd, x[ITHETA], x[IPHI], x[IPSI], x[ITHETAD], x[IPHID], x[IPSID])
            if self._lo is not None:  # unrolled: this runs at 1 kHz
                lo, hi = self._lo, self._hi
                c1 = lo[0] if c1 < lo[0] else hi[0] if c1 > hi[0] else c1
                c2 = lo[1] if c2 < lo[1] else hi[1] if c2 > hi[1] else c2
                c3 = lo[2] if c3 < lo[2] else hi[2] if c3 > hi[2] else c3
                c4 = lo[3] if c4 < lo[3] else hi[3] if c4 > hi[3] else c4
        self.u_cmd = [c1, c2, c3, c4]
        a = self._alpha
        u = self.u
        u[0] += a * (c1 - u[0])
        u[1] += a * (c2 - u[1])
        u[2] += a * (c3 - u[2])
        u[3] += a * (c4 - u[3])
        self.steps += 1
        if self.on_ground:
            if u[0] + self._wz <= self.params.g:
                return  # resting: nothing moves
            self.on_ground = False
        w = self._wind
        if self.aero is not None:
            ax, ay, az = self.aero(x[IVX], x[IVY], x[IVZ], x[ITHETA], x[IPHI], x[IPSI], u[0])
            w = self._w_aero
            w0 = self._wind
            if w0 is None:
                w[0], w[1], w[2] = ax, ay, az
            else:
                w[0], w[1], w[2] = w0[0] + ax, w0[1] + ay, w0[2] + az
        try:
            xn = rk4_step(np.array(x), np.array(u), self.params, self.h, w).tolist()
        except (ValueError, OverflowError):
            xn = [math.nan]
        if not all(map(math.isfinite, xn)):
            self.resets += 1
            self.on_ground = True
            self._settle()
            return
        if xn[IZ] < 0.0:
            self.touchdown_speed = -xn[IVZ]
            self._x = xn
            self.on_ground = True
            self._settle()
            return
        self._x = xn

    def advance(self, cmd: AttitudeCommand | None, n: int) -> None:
        """``n`` steps with the same command."""
        for _ in range(n):
            self.step(cmd)
