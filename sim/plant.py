"""The simulated plant: the nonlinear quadcopter model (4.4) at a fixed RK4 rate of its own.

The dynamics are :func:`gs_core.model.rk4_step` (the one implementation of (4.4), shared
with the controller's observer), integrated at ``rate`` Hz (default 1 kHz). The input is
held constant (zero-order hold) over each call of :meth:`Plant.advance`, which must span a
whole number of plant steps. Options:

- actuator limits on u (a :class:`gs_core.config.Limits`; default none, i.e. only the
  controller's own saturation acts),
- a constant external acceleration ``wind`` (3,) in world ENU, m/s^2 (force / mass: the
  thesis' perturbation w of (2.12)/(5.3)),
- measurement noise: zero-mean Gaussian with standard deviations ``output_noise`` (4,) for
  y = (x, y, z, psi) and ``state_noise`` (12,) for the full state, drawn from a seeded
  :class:`numpy.random.Generator` (reproducible; :meth:`Plant.reset` re-seeds).

Measured yaw is wrapped to (-pi, pi] like telemetry (``wrap_yaw=True``, docs/design.md §Conventions); the
true state keeps the unwrapped yaw.

Pure: no I/O, no clock. State in, u in: the MAVLink simulated vehicle reuses this class.
"""
from __future__ import annotations

import math

import numpy as np

from gs_core.angles import wrap_pi as wrap_angle
from gs_core.config import Limits
from gs_core.model import IPSI, IX, IY, IZ, NU, NX, NY, rk4_step
from gs_core.params import Params

__all__ = ["Plant"]


def _c_integrator():
    """gs_cstep's compiled RK4 of (4.4) (bit-identical to rk4_step), or None."""
    try:
        from gs_cstep.plant import integrator
    except ImportError:  # pragma: no cover - gs_cstep is part of the project
        return None
    return integrator()



def _std(name: str, v, n: int) -> np.ndarray:
    """Noise std: None -> zeros, a number -> n copies, else a vector of n; all >= 0, finite."""
    if v is None:
        return np.zeros(n)
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name} must be a number or {n} numbers, got shape {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{name} must be finite and >= 0, got {a.tolist()}")
    return a


def _vec(name: str, v, n: int) -> np.ndarray:
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {n} numbers, got {v!r}") from None
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} holds non-finite values: {a.tolist()}")
    return a


class Plant:
    """Nonlinear quadcopter (4.4), fixed-step RK4 at ``rate`` Hz, ZOH input.

    Parameters
    ----------
    params : Params, optional
        Physical parameters (default: the thesis' Appendix A).
    rate : float
        Integration rate, Hz (default 1000). The plant step is ``h = 1 / rate``.
    x0 : array (12,), optional
        Initial state (default: hovering at the origin, yaw 0).
    limits : Limits, optional
        Actuator limits applied to every input (default: none).
    wind : array (3,), optional
        Constant external acceleration in world ENU, m/s^2 (default zero).
    output_noise : float or array (4,), optional
        Std of the noise on :meth:`measure_output` (x, y, z m; psi rad).
    state_noise : float or array (12,), optional
        Std of the noise on :meth:`measure_state`, model state order.
    seed : int or None
        Seed of the noise generator (``None``: fresh entropy, not reproducible).
    wrap_yaw : bool
        Report measured yaw wrapped to (-pi, pi] (default True, like telemetry).
    input_gain : array (4,), optional
        Multiplies every input after the limits (a model error: the vehicle's true mass and
        inertia differ from the ones the input is computed for; :mod:`sim.model_error`).

    Attributes
    ----------
    t : float
        Simulated time, s (``steps * h``, no accumulated rounding).
    steps : int
        Plant steps taken since the last reset.
    u : ndarray (4,)
        The input applied during the last step (after the actuator limits).
    """

    def __init__(self, params: Params | None = None, *, rate: float = 1000.0, x0=None,
                 limits: Limits | None = None, wind=None, output_noise=None, state_noise=None,
                 seed: int | None = None, wrap_yaw: bool = True, input_gain=None) -> None:
        self.input_gain = None if input_gain is None else _vec("input_gain", input_gain, NU)
        self.params = Params() if params is None else params
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not math.isfinite(rate) \
                or rate <= 0:
            raise ValueError(f"plant rate must be a positive number of Hz, got {rate!r}")
        self.rate = float(rate)
        self.h = 1.0 / self.rate
        if limits is not None and not isinstance(limits, Limits):
            raise ValueError(f"limits must be a gs_core.config.Limits or None, got {limits!r}")
        self.limits = limits
        self._lo = None if limits is None else np.array(limits.lower)
        self._hi = None if limits is None else np.array(limits.upper)
        self.wind = None if wind is None else _vec("wind", wind, 3)
        if self.wind is not None and not np.any(self.wind):
            self.wind = None
        self.output_noise = _std("output_noise", output_noise, NY)
        self.state_noise = _std("state_noise", state_noise, NX)
        self.seed = seed
        self.wrap_yaw = bool(wrap_yaw)
        self.reset(x0)

    # -- state -----------------------------------------------------------------
    def reset(self, x0=None, *, seed: int | None | str = "keep") -> None:
        """Set the state (default: hover at the origin), time 0, and re-seed the noise
        generator (with the constructor's seed unless ``seed`` is given)."""
        if seed != "keep":
            self.seed = seed
        self.rng = np.random.default_rng(self.seed)
        self._x = np.zeros(NX) if x0 is None else _vec("x0", x0, NX)
        self.steps = 0
        self.u = np.array([self.params.g, 0.0, 0.0, 0.0])

    @property
    def x(self) -> np.ndarray:
        """True state (12,), a copy (yaw unwrapped)."""
        return self._x.copy()

    @x.setter
    def x(self, value) -> None:
        self._x = _vec("x", value, NX)

    @property
    def t(self) -> float:
        return self.steps * self.h

    @property
    def finite(self) -> bool:
        """False once the integration blew up (the state is then NaN and frozen)."""
        return self._finite(self._x)

    # -- input -----------------------------------------------------------------
    def apply_limits(self, u) -> np.ndarray:
        """u (4,) clipped to the actuator limits (a validated copy)."""
        u = _vec("u", u, NU)
        if self._lo is not None:
            np.clip(u, self._lo, self._hi, out=u)
        if self.input_gain is not None:
            u *= self.input_gain
        return u

    def steps_for(self, duration: float) -> int:
        """Number of plant steps in ``duration`` seconds; ``ValueError`` unless it is a
        positive whole multiple of the plant step (to 1e-6 of a step)."""
        if isinstance(duration, bool) or not isinstance(duration, (int, float, np.floating)) \
                or not math.isfinite(duration) or duration <= 0:
            raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
        n = round(duration * self.rate)
        if n < 1 or abs(duration * self.rate - n) > 1e-6:
            raise ValueError(
                f"period {duration:.9g} s is not a whole number of plant steps of {self.h:.9g} s "
                f"(plant rate {self.rate:g} Hz); choose a plant rate that is a multiple of the "
                f"control rate")
        return int(n)

    # -- integration -----------------------------------------------------------
    def step(self, u) -> np.ndarray:
        """One plant step h with input u (after limits). Returns the new state (a copy)."""
        self.u = self.apply_limits(u)
        self._integrate(1)
        return self._x.copy()

    def advance(self, u, duration: float) -> np.ndarray:
        """Hold u (after the actuator limits) for ``duration`` seconds, a whole number of
        plant steps (``ValueError`` otherwise), and return the new state (a copy).

        If the state becomes non-finite the integration stops there: the state is NaN and
        :attr:`finite` is False (the caller decides what divergence means)."""
        n = self.steps_for(duration)
        self.u = self.apply_limits(u)
        self._integrate(n)
        return self._x.copy()

    def _integrate(self, n: int) -> None:
        x, u, p, h, w = self._x, self.u, self.params, self.h, self.wind
        self.steps += n
        if not self._finite(x):
            return
        fast = _c_integrator()  # the same RK4 in C where built (gs_cstep.plant; same bits)
        try:
            if fast is not None:
                x = fast(x, u, p, h, n, w)
            else:
                for _ in range(n):
                    x = rk4_step(x, u, p, h, w)
        except (ValueError, OverflowError):  # math.cos(inf) and the like
            x = np.full(NX, np.nan)
        # NaN propagates through the remaining steps, so one check at the end suffices
        self._x = x if self._finite(x) else np.full(NX, np.nan)

    @staticmethod
    def _finite(x: np.ndarray) -> bool:
        return all(map(math.isfinite, x.tolist()))

    # -- measurements ----------------------------------------------------------
    def measure_output(self) -> np.ndarray:
        """y = (x, y, z, psi) (4,) plus noise; yaw wrapped to (-pi, pi] if ``wrap_yaw``."""
        x = self._x
        y = np.array([x[IX], x[IY], x[IZ], x[IPSI]])
        if np.any(self.output_noise):
            y += self.output_noise * self.rng.standard_normal(NY)
        if self.wrap_yaw and math.isfinite(y[3]):
            y[3] = wrap_angle(float(y[3]))
        return y

    def measure_state(self) -> np.ndarray:
        """The full state (12,) plus noise; yaw wrapped to (-pi, pi] if ``wrap_yaw``."""
        y = self._x.copy()
        if np.any(self.state_noise):
            y += self.state_noise * self.rng.standard_normal(NX)
        if self.wrap_yaw and math.isfinite(y[IPSI]):
            y[IPSI] = wrap_angle(float(y[IPSI]))
        return y

    def measure(self, feedback: str) -> np.ndarray:
        """:meth:`measure_output` for ``"output"``, :meth:`measure_state` for ``"state"``."""
        if feedback == "output":
            return self.measure_output()
        if feedback == "state":
            return self.measure_state()
        raise ValueError(f"feedback must be 'output' or 'state', got {feedback!r}")
