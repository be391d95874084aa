"""Physical parameters of the quadcopter (thesis Appendix A).

All values are SI. The defaults are exactly the thesis' simulation parameters; a user
overrides any of them from the ``[params]`` table of a TOML config (see :mod:`gs_core.config`).
"""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, fields

__all__ = ["Params"]


@dataclass(frozen=True)
class Params:
    """Quadcopter parameters (thesis Appendix A).

    Attributes
    ----------
    g : float
        Gravitational acceleration, m/s^2.
    m : float
        Mass, kg.
    l : float
        Half of the distance between two adjacent rotors (the thesis' ell), m.
    I1, I2, I3 : float
        Principal moments of inertia about the body y (pitch), x (roll) and z (yaw)
        axes as the thesis orders them, kg m^2.
    k1, k2, k3 : float
        Translational drag coefficients, N s/m.
    k4, k5, k6 : float
        Rotational drag coefficients, as they appear in (4.2).
    c_moment : float
        Force-to-moment factor C of (4.3) (rotor torque T_i = C F_i), m. Not given in the
        thesis; used by the mixer only.
    """

    g: float = 9.8
    m: float = 2.0
    l: float = 0.2
    I1: float = 1.25
    I2: float = 1.25
    I3: float = 2.5
    k1: float = 0.010
    k2: float = 0.010
    k3: float = 0.010
    k4: float = 0.012
    k5: float = 0.012
    k6: float = 0.012
    c_moment: float = 0.05

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"params.{f.name} must be a number, got {v!r}")
            if not math.isfinite(v):
                raise ValueError(f"params.{f.name} must be finite, got {v!r}")
            object.__setattr__(self, f.name, float(v))
        for name in ("g", "m", "l", "I1", "I2", "I3", "c_moment"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"params.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("k1", "k2", "k3", "k4", "k5", "k6"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"params.{name} must be >= 0, got {getattr(self, name)!r}")

    @functools.cached_property
    def drag(self) -> tuple[float, float, float, float, float, float]:
        """Diagonal of Delta in (4.9): (k1/m, k2/m, k3/m, k4 l/I1, k5 l/I2, k6/I3), 1/s."""
        return (
            self.k1 / self.m,
            self.k2 / self.m,
            self.k3 / self.m,
            self.k4 * self.l / self.I1,
            self.k5 * self.l / self.I2,
            self.k6 / self.I3,
        )

    @property
    def yaw_symmetric(self) -> bool:
        """True when k1 == k2, the condition for K(psi) = K(0) T(psi) (with wx == wy)."""
        return self.k1 == self.k2

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Params":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown params key(s) {unknown}; known: {sorted(known)}")
        return cls(**d)
