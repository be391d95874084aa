"""The ground carries a vehicle that does not fall: a touchdown rule that needs no height.

A vehicle in the air that gets less thrust than it hovers with accelerates downward: over a
window its descent speed grows by the integrated shortfall, ``S = integral (u1_hover - u1) dt``
(the vertical acceleration is ``u1 cos(tilt) - g``; near the ground the tilt is small). On the
ground the ground's reaction makes up the shortfall and the descent speed does not grow. So once
the touchdown leg's reference lies below the ground (gs_core.flight_plan.flight_plan), the vehicle
stands on the ground when, within the last ``GROUND_WINDOW_S`` s, the shortfall reached
``GROUND_SHORTFALL_MPS`` and the measured descent speed grew by less than ``GROUND_SEEN_FRACTION``
of it, whatever the height estimate says.

``u1_hover`` is the thrust the core commanded before the rule was armed (a moving average over
``HOVER_TAU_S``, the touchdown leg's constant-speed descent), not the model's g: a thrust map off
by some percent would otherwise integrate into a predicted fall. It is bounded to
``[HOVER_MIN_G, HOVER_MAX_G]`` g, so a transient can only delay the rule, never fire it early.

What it catches, from PX4 SIH (docs/autopilots.md):

- the EKF height rose 0.3 m with the vertical speed reading 0.1-0.25 m/s up while the vehicle
  stood on the ground at 0.3 g of thrust;
- after the helix' 10 m descent the EKF height went on falling with the touchdown reference at
  0.25 m/s, to 0.65 m below the take-off ground, while the vehicle stood on the ground at
  0.65-0.8 g: the reference never pressed 0.2 m below the estimate and the estimate never stood
  still, so the bridge handed over to PX4's LAND. Here the shortfall reaches 2.45 m/s 1.6 s after
  the reference went below the ground, with 0.17 m/s of measured gain.

Pure: no clock of its own, no I/O.
"""
from __future__ import annotations

from collections import deque

__all__ = ["ThrustShortfall", "GROUND_SHORTFALL_MPS", "GROUND_WINDOW_S", "GROUND_MIN_S",
           "GROUND_SEEN_FRACTION", "HOVER_TAU_S", "HOVER_MIN_G", "HOVER_MAX_G"]

#: the integrated thrust shortfall that a vehicle in the air would show as descent, m/s
#: (0.5 g for 0.5 s)
GROUND_SHORTFALL_MPS = 2.45
#: the window over which the shortfall and the descent are compared, s
GROUND_WINDOW_S = 1.5
#: the shortest window: a shortfall is judged over at least this long, s
GROUND_MIN_S = 0.5
#: a falling vehicle shows (nearly) all of the shortfall as descent; the ground carries one that
#: shows less than this fraction of it
GROUND_SEEN_FRACTION = 0.2
#: time constant of the hover-thrust average, s
HOVER_TAU_S = 2.0
#: bounds of the hover thrust, in g: (HOVER_MAX_G - 1) g over GROUND_WINDOW_S stays below
#: GROUND_SHORTFALL_MPS, so a vehicle hovering at g is never taken for carried
HOVER_MIN_G = 0.5
HOVER_MAX_G = 1.1


class ThrustShortfall:
    """Tells when the ground carries a vehicle given less thrust than it hovers with (module
    docstring).

    Parameters
    ----------
    g : float
        Gravity, m/s^2 (the core's params): the hover thrust before any is seen, and the unit
        of its bounds.
    """

    def __init__(self, g: float) -> None:
        if not g > 0:
            raise ValueError(f"g must be > 0, got {g!r}")
        self.g = float(g)
        self._hover: float | None = None   # the average thrust while not armed, m/s^2
        self._last: float | None = None    # time of the last update, s
        self._cum = 0.0                    # shortfall integrated since armed, m/s
        self._window: deque[tuple[float, float, float]] = deque()  # (t, vz_up, cum)

    @property
    def hover(self) -> float:
        """The hover thrust per mass the shortfall is measured from, m/s^2."""
        h = self.g if self._hover is None else self._hover
        return min(max(h, HOVER_MIN_G * self.g), HOVER_MAX_G * self.g)

    def update(self, now: float, vz_up: float, u1: float | None, armed: bool) -> bool:
        """One control step: loop time ``now`` (s), measured vertical speed ``vz_up`` (m/s, up),
        the core's thrust per mass ``u1`` (m/s^2; None: not known) and whether the rule is
        armed (the reference lies below the ground). True once the ground carries the vehicle.

        While not armed, ``u1`` feeds the hover-thrust average; arming starts a new window.
        """
        dt = 0.0 if self._last is None else max(now - self._last, 0.0)
        self._last = now
        if u1 is None:
            self._window.clear()
            return False
        if not armed:
            self._window.clear()
            a = min(dt / HOVER_TAU_S, 1.0)
            self._hover = u1 if self._hover is None else self._hover + a * (u1 - self._hover)
            return False
        w = self._window
        if w:
            self._cum += (self.hover - u1) * dt
        w.append((now, vz_up, self._cum))
        while now - w[0][0] > GROUND_WINDOW_S:
            w.popleft()
        t0, vz0, cum0 = w[0]
        shortfall = self._cum - cum0
        descent = vz0 - vz_up
        return (now - t0 >= GROUND_MIN_S - 1e-9 and shortfall >= GROUND_SHORTFALL_MPS
                and descent < GROUND_SEEN_FRACTION * shortfall)
