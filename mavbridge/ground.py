"""The ground carries a vehicle that does not fall: a touchdown rule that needs no height.

Pressed onto the ground by the touchdown leg (gs_core.reference.flight_plan), the core commands
little thrust; a vehicle in the air would fall. If the commanded thrust per mass stayed at most
``GROUND_THRUST_G`` g for ``GROUND_CARRY_S`` s and the measured descent speed grew by less than
``GROUND_FALL_MPS`` in that time (in the air at 0.5 g it would grow by 2.5 m/s), the ground
carries the vehicle, whatever its height estimate says: PX4 SIH's EKF height rose 0.3 m with
the vertical speed reading 0.1-0.25 m/s up while the vehicle stood on the ground at 0.3 g of
thrust (docs/autopilots.md). Pure: no clock of its own, no I/O.
"""
from __future__ import annotations

__all__ = ["LowThrustCarry", "GROUND_THRUST_G", "GROUND_CARRY_S", "GROUND_FALL_MPS"]

#: the thrust per mass below which a vehicle in the air falls noticeably, in g
GROUND_THRUST_G = 0.5
#: how long the thrust must stay that low, s
GROUND_CARRY_S = 0.5
#: the least gain of descent speed over GROUND_CARRY_S that a falling vehicle shows, m/s
GROUND_FALL_MPS = 0.5


class LowThrustCarry:
    """Tells when the ground carries a vehicle pressed with little thrust (module docstring).

    Parameters
    ----------
    g : float
        Gravity, m/s^2 (the core's params).
    """

    def __init__(self, g: float) -> None:
        if not g > 0:
            raise ValueError(f"g must be > 0, got {g!r}")
        self.g = float(g)
        self._since: tuple[float, float] | None = None

    def update(self, now: float, vz_up: float, u1: float | None, pressing: bool) -> bool:
        """One control step: loop time ``now`` (s), measured vertical speed ``vz_up`` (m/s,
        up), the core's thrust per mass ``u1`` (m/s^2; None: not known) and whether the
        reference presses the vehicle down. True once carried."""
        if not pressing or u1 is None or u1 > GROUND_THRUST_G * self.g:
            self._since = None
            return False
        if self._since is None:
            self._since = (now, vz_up)
        t0, vz0 = self._since
        return now - t0 >= GROUND_CARRY_S and vz_up - vz0 > -GROUND_FALL_MPS
