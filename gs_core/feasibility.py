"""Is a reference flyable? Checked before take-off, with the first offending time.

A reference (a :class:`gs_core.flight_plan.FlightPlan` or any trajectory with ``flat(t)`` and
``duration``) is sampled at the controller's dt; velocities and accelerations are its flat
outputs' own derivatives (for a step reference, zero: the regulator, not the reference, decides
how fast the vehicle moves). Refused, as a ``ValueError`` naming the first offending time and
value:

- a height below ``ground_z + min_height`` after the take-off leg (``t_from`` .. ``t_to``),
  and anywhere below ``ground_z - 0.05`` m (the take-off and landing legs start and end on the
  ground, never under it), except in the ``pressing`` interval (a flight plan's touchdown leg,
  which presses the vehicle onto the ground), where ``PRESS_DEPTH`` below it is the limit;
- a speed above ``max_speed`` (m/s), an acceleration above ``max_accel`` (m/s^2), or the tilt
  the acceleration needs, ``atan(|a_h| / (g + a_z))``, above ``max_tilt`` (rad; and any
  reference that needs a_z <= -g, a free fall);
- non-finite samples.

Pure numpy; frame ENU, SI.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ReferenceLimits", "check_reference", "PRESS_DEPTH"]

#: how far below the ground a pressing (touchdown) reference may go, m
PRESS_DEPTH = 1.0


@dataclass(frozen=True)
class ReferenceLimits:
    """What a reference may ask of the vehicle (defaults: a small quadcopter near people).

    Attributes
    ----------
    min_height : float
        Least height above the take-off ground outside the take-off and landing legs, m.
    max_speed : float
        m/s.
    max_accel : float
        m/s^2.
    max_tilt : float
        rad.
    """

    min_height: float = 0.5
    max_speed: float = 15.0
    max_accel: float = 8.0
    max_tilt: float = math.radians(35.0)

    def __post_init__(self) -> None:
        for name in ("min_height", "max_speed", "max_accel", "max_tilt"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"reference limit {name} must be a finite number >= 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.max_tilt >= math.pi / 2:
            raise ValueError(f"reference limit max_tilt must be below pi/2, got {self.max_tilt}")


def check_reference(ref, *, dt: float, ground_z: float, g: float = 9.8,
                    limits: ReferenceLimits | None = None, airborne: tuple[float, float] | None = None,
                    pressing: tuple[float, float] | None = None, max_samples: int = 2_000_000) -> None:
    """Raise ``ValueError`` (first offending time) if ``ref`` asks for more than ``limits``.

    Parameters
    ----------
    ref
        ``flat(t) -> FlatSample`` (position, velocity, acceleration, ENU) and ``duration`` (s).
    dt : float
        Sampling step, s (the controller's).
    ground_z : float
        Height of the take-off ground, m (ENU z).
    g : float
        Gravity, m/s^2.
    limits : ReferenceLimits, optional
    airborne : (t_from, t_to), optional
        The interval in which the vehicle must be at least ``min_height`` above the ground
        (default: the whole reference).
    pressing : (t_from, t_to), optional
        The interval in which the reference may go down to ``PRESS_DEPTH`` below the ground.
    max_samples : int
        Refuse references longer than this many samples (a bound on the check's work).
    """
    lim = ReferenceLimits() if limits is None else limits
    duration = float(ref.duration)
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"reference duration must be a positive number, got {duration!r}")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be > 0, got {dt!r}")
    n = int(duration / dt) + 1
    if n > max_samples:
        raise ValueError(f"reference of {duration:g} s is longer than {max_samples} samples of {dt:g} s")
    t = np.arange(n) * dt
    samples = [ref.flat(float(ti)) for ti in t]
    P = np.array([s.p for s in samples], dtype=float)
    V = np.array([s.v for s in samples], dtype=float)
    A = np.array([s.a for s in samples], dtype=float)
    bad = ~(np.all(np.isfinite(P), axis=1) & np.all(np.isfinite(V), axis=1) & np.all(np.isfinite(A), axis=1))
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"reference is not finite at t = {t[i]:.2f} s")
    z = P[:, 2] - ground_z
    under = z < -0.05
    if pressing is not None:
        p0, p1 = pressing
        under &= ~((t >= p0) & (t <= p1) & (z >= -PRESS_DEPTH))
    if airborne is not None:
        a0, a1 = airborne
        inside = (t >= a0) & (t <= a1)
        under |= inside & (z < lim.min_height)
    if under.any():
        i = int(np.argmax(under))
        raise ValueError(f"reference goes to {z[i]:.2f} m above the take-off ground at t = {t[i]:.2f} s "
                         f"(at least {lim.min_height:g} m while airborne, never below the ground but to "
                         f"press the vehicle onto it in the touchdown leg)")
    speed = np.linalg.norm(V, axis=1)
    if (speed > lim.max_speed).any():
        i = int(np.argmax(speed > lim.max_speed))
        raise ValueError(f"reference speed {speed[i]:.1f} m/s at t = {t[i]:.2f} s exceeds "
                         f"{lim.max_speed:g} m/s")
    acc = np.linalg.norm(A, axis=1)
    if (acc > lim.max_accel).any():
        i = int(np.argmax(acc > lim.max_accel))
        raise ValueError(f"reference acceleration {acc[i]:.1f} m/s^2 at t = {t[i]:.2f} s exceeds "
                         f"{lim.max_accel:g} m/s^2")
    up = g + A[:, 2]
    tilt = np.where(up > 0, np.arctan2(np.linalg.norm(A[:, :2], axis=1), np.maximum(up, 1e-12)), math.pi)
    if (tilt > lim.max_tilt).any():
        i = int(np.argmax(tilt > lim.max_tilt))
        raise ValueError(f"reference needs a tilt of {math.degrees(tilt[i]):.0f} deg at t = {t[i]:.2f} s, "
                         f"beyond {math.degrees(lim.max_tilt):.0f} deg")
