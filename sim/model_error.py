"""Model error: the simulated vehicle's true parameters off the design's by given fractions.

The controller is designed for ``Params`` p; the plant flies ``p`` with

- ``mass``: m (1 + e_m). The input u1 is thrust / nominal mass, so the vehicle accelerates by
  u1 m / m_true, and the translational drag per unit mass is k / m_true;
- ``inertia``: I1, I2, I3 each (1 + e_I). u2, u3, u4 are torque / nominal inertia, so the vehicle's
  angular accelerations are u_i I / I_true, and its rotational drag k l / I_true;
- ``drag``: k1 .. k6 each (1 + e_d).

The input gain (m / m_true, I1 / I1_true, I2 / I2_true, I3 / I3_true) is applied by
:class:`sim.plant.Plant` (``input_gain``) after its actuator limits.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from gs_core.params import Params

__all__ = ["KEYS", "perturbed"]

#: the parameters a model error can scale
KEYS = ("mass", "inertia", "drag")


def perturbed(p: Params, *, mass: float = 0.0, inertia: float = 0.0,
              drag: float = 0.0) -> tuple[Params, np.ndarray]:
    """The true parameters and the input gain (4,) of a vehicle off ``p`` by the fractions
    (module docstring); each fraction finite and > -1, else ``ValueError``."""
    for name, v in (("mass", mass), ("inertia", inertia), ("drag", drag)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v <= -1.0:
            raise ValueError(f"model error {name} must be a finite fraction > -1, got {v!r}")
    fm, fi, fd = 1.0 + mass, 1.0 + inertia, 1.0 + drag
    true = dataclasses.replace(
        p, m=p.m * fm, I1=p.I1 * fi, I2=p.I2 * fi, I3=p.I3 * fi,
        k1=p.k1 * fd, k2=p.k2 * fd, k3=p.k3 * fd, k4=p.k4 * fd, k5=p.k5 * fd, k6=p.k6 * fd)
    gain = np.array([p.m / true.m, p.I1 / true.I1, p.I2 / true.I2, p.I3 / true.I3])
    return true, gain
