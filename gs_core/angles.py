"""Angle helpers shared by the core, the simulation and the bridge (scalar, fast path)."""
from __future__ import annotations

import math

__all__ = ["wrap_pi", "TWO_PI"]

TWO_PI = 2.0 * math.pi


def wrap_pi(a: float) -> float:
    """Wrap an angle (rad) to (-pi, pi]."""
    a = math.fmod(a + math.pi, TWO_PI)
    if a <= 0.0:
        a += TWO_PI
    return a - math.pi
