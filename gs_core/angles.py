"""The one angle wrap of the project, convention (-pi, pi], for scalars (fast path) and arrays;
used by the core, the simulation, the metrics, the plots and the bridge (through
:func:`mavwire.frames.wrap_pi`, which adds input validation)."""
from __future__ import annotations

import math

import numpy as np

__all__ = ["wrap_pi", "wrap_pi_array", "TWO_PI"]

TWO_PI = 2.0 * math.pi


def wrap_pi(a: float) -> float:
    """Wrap an angle (rad) to (-pi, pi]."""
    a = math.fmod(a + math.pi, TWO_PI)
    if a <= 0.0:
        a += TWO_PI
    return a - math.pi


def wrap_pi_array(a) -> np.ndarray:
    """Wrap angles (rad, any shape) to (-pi, pi], as :func:`wrap_pi` does one."""
    r = np.pi - np.remainder(np.pi - np.asarray(a, dtype=float), TWO_PI)
    return np.where(r <= -np.pi, r + TWO_PI, r)
