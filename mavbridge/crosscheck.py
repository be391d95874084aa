"""Is somebody else commanding our vehicle? Two independent signs, both counted.

1. **The vehicle's own target disagrees with ours.** The bridge requests ATTITUDE_TARGET (the
   attitude and thrust the autopilot is tracking) and compares each one with the setpoints it
   sent during the last ``window`` seconds: a target whose attitude is more than ``angle_tol``
   from all of them, or whose thrust is more than ``thrust_tol`` from all of them, is a mismatch.
   The window covers the autopilot's input shaping (ArduCopter's ATC_INPUT_TC, 0.15 s, shapes
   the target it reports) and the link's delay. ``mismatches`` of the last ``of`` targets
   trigger.
2. **Another source's setpoints reach our link** (SET_ATTITUDE_TARGET or SET_POSITION_TARGET_*
   addressed to our vehicle from other ids, counted by :class:`mavbridge.link.Link` as
   ``rx_foreign_setpoint``): ``foreign_max`` of them trigger.

Pure: fed times and values, no clock.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

__all__ = ["CrossCheck", "CrossCheckConfig"]


@dataclass(frozen=True)
class CrossCheckConfig:
    """Thresholds of :class:`CrossCheck` (module docstring)."""

    window: float = 0.6
    angle_tol: float = math.radians(12.0)
    thrust_tol: float = 0.15
    mismatches: int = 6
    of: int = 10
    foreign_max: int = 3


def _angle(q1, q2) -> float:
    """Rotation angle between two unit quaternions (w, x, y, z), rad."""
    d = abs(sum(a * b for a, b in zip(q1, q2)))
    return 2.0 * math.acos(min(1.0, d))


class CrossCheck:
    """Flags a second controller (module docstring)."""

    def __init__(self, cfg: CrossCheckConfig | None = None) -> None:
        self.cfg = CrossCheckConfig() if cfg is None else cfg
        self._sent: deque = deque()
        self._recent: deque = deque(maxlen=self.cfg.of)
        self.targets = 0
        self.mismatched = 0
        self.reason = ""

    def sent(self, t: float, q, thrust: float) -> None:
        """We sent a setpoint (q [w, x, y, z] NED/FRD, thrust 0..1) at time ``t``, s."""
        self._sent.append((t, tuple(q), float(thrust)))
        while self._sent and t - self._sent[0][0] > self.cfg.window:
            self._sent.popleft()

    def target(self, t: float, q, thrust: float) -> str:
        """The vehicle reported ATTITUDE_TARGET at ``t``; returns a reason ("" = fine)."""
        c = self.cfg
        sent = [s for s in self._sent if t - s[0] <= c.window]
        if not sent:
            return self.reason
        self.targets += 1
        ang = min(_angle(q, s[1]) for s in sent)
        dthr = min(abs(thrust - s[2]) for s in sent)
        bad = ang > c.angle_tol or dthr > c.thrust_tol
        self.mismatched += bad
        self._recent.append(bad)
        if not self.reason and sum(self._recent) >= c.mismatches:
            self.reason = (f"the vehicle's ATTITUDE_TARGET disagrees with our setpoints in "
                           f"{sum(self._recent)} of the last {len(self._recent)} reports (attitude "
                           f"{math.degrees(ang):.0f} deg, thrust {dthr:.2f} off): another controller?")
        return self.reason

    def foreign(self, count: int) -> str:
        """``count`` setpoints from other sources seen so far; returns a reason ("" = fine)."""
        if not self.reason and count >= self.cfg.foreign_max:
            self.reason = f"{count} setpoints from another source addressed to our vehicle"
        return self.reason
