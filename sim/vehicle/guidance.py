"""What the autopilot flies by itself (hold, land, climb-rate, levelled hover): attitude
commands computed from the true state at the guidance rate (100 Hz).

All in the model frame (ENU, z up). Laws:

- vertical: ``u1 = (g + kv (vz_ref - vz)) / max(cos(theta) cos(phi), 0.5)``, clipped to
  [0, 2 g]; altitude hold uses ``vz_ref = clip(kz (z_ref - z), +-vz_max)``;
- horizontal brake (hold and land): desired acceleration ``-kh v`` turned into pitch and roll
  in the yaw frame (``theta = a_forward / g``, ``phi = -a_left / g``), tilt clipped to
  ``max_tilt``;
- level: ``theta = phi = 0`` (no horizontal control at all).

Yaw is held at the value given (the yaw when the mode was entered).

Pure functions of floats.
"""
from __future__ import annotations

import math

from gs_core.model import IPHI, IPSI, ITHETA, IVX, IVY, IVZ, IZ

from .attitude import AttitudeCommand

__all__ = ["Guidance"]


class Guidance:
    """Simple outer loops for the autopilot's own modes (module docstring)."""

    def __init__(self, g: float = 9.8, *, kv: float = 4.0, kz: float = 1.5, kh: float = 1.0,
                 max_tilt: float = math.radians(15.0), vz_max: float = 1.0) -> None:
        self.g = float(g)
        self.kv, self.kz, self.kh = float(kv), float(kz), float(kh)
        self.max_tilt = float(max_tilt)
        self.vz_max = float(vz_max)

    def u1_for_climb(self, x, vz_ref: float) -> float:
        """Thrust / mass that drives the vertical speed to ``vz_ref`` (m/s, up)."""
        c = math.cos(x[ITHETA]) * math.cos(x[IPHI])
        u1 = (self.g + self.kv * (vz_ref - x[IVZ])) / max(c, 0.5)
        return min(max(u1, 0.0), 2.0 * self.g)

    def brake(self, x) -> tuple[float, float]:
        """(theta, phi) that bring the horizontal velocity to zero."""
        ax, ay = -self.kh * x[IVX], -self.kh * x[IVY]
        c, s = math.cos(x[IPSI]), math.sin(x[IPSI])
        fwd, left = c * ax + s * ay, -s * ax + c * ay
        m = self.max_tilt
        th = min(max(math.atan2(fwd, self.g), -m), m)
        ph = min(max(math.atan2(-left, self.g), -m), m)
        return th, ph

    def climb(self, x, vz_ref: float, psi: float, *, theta: float = 0.0, phi: float = 0.0,
              rates=(0.0, 0.0, 0.0)) -> AttitudeCommand:
        """Given attitude (default level) with the vertical speed loop on thrust."""
        return AttitudeCommand(theta, phi, psi, rates[0], rates[1], rates[2],
                               self.u1_for_climb(x, vz_ref))

    def hold(self, x, z_ref: float, psi: float) -> AttitudeCommand:
        """Brake horizontally and hold altitude ``z_ref`` (m, up)."""
        vz = min(max(self.kz * (z_ref - x[IZ]), -self.vz_max), self.vz_max)
        th, ph = self.brake(x)
        return AttitudeCommand(th, ph, psi, 0.0, 0.0, 0.0, self.u1_for_climb(x, vz))

    def land(self, x, speed: float, psi: float) -> AttitudeCommand:
        """Brake horizontally and descend at ``speed`` (m/s)."""
        th, ph = self.brake(x)
        return AttitudeCommand(th, ph, psi, 0.0, 0.0, 0.0, self.u1_for_climb(x, -abs(speed)))

    def level(self, psi: float, u1: float) -> AttitudeCommand:
        """Level attitude, fixed thrust (the PX4 failsafe's first phase: hover thrust)."""
        return AttitudeCommand(0.0, 0.0, psi, 0.0, 0.0, 0.0, u1)

    def idle(self, psi: float) -> AttitudeCommand:
        """Armed on the ground: motors at idle (20 % of hover), level."""
        return AttitudeCommand(0.0, 0.0, psi, 0.0, 0.0, 0.0, 0.2 * self.g)
