"""The take-off starts where the position estimate stands when the flight starts.

The bridge builds and checks its flight plan when it connects, from the ground height the
vehicle reports then; the handshake (mode, arming) takes seconds of vehicle time after that.
An autopilot's height estimate wanders on the ground too: PX4 SIH's EKF, disarmed on the
ground for 75 s, read 0.12-0.45 m (std 0.08 m) with a vertical speed of up to 0.05 m/s
(docs/bridge.md, "The take-off ground"); the built-in vehicle's ``--height-error`` wanders as
SIH's does in the air (0.35 m, 6 s). A spool or take-off reference held at the stale ground is
then a height error of a tenth of a metre at the first step: the core lifts the vehicle off for
an instant or presses it onto the ground with its integrator winding up, and PX4's land
detector, having seen it in the air, disarms it two seconds later (``COM_DISARM_LAND``).

:class:`GroundOffset` moves the start of the plan to the estimate at the flight's first step:
``dz`` (the estimate then minus the plan's ground) is added to the reference's height through
the spool leg and faded out over the take-off leg with a quintic (velocity and acceleration
continuous), so the plan from the end of the take-off on is the one that was checked. Re-planning instead would re-run the plan's
check (seconds for a long plan, during which nothing could be streamed and PX4's offboard
failsafe trips). An offset larger than ``MAX_GROUND_OFFSET_M`` is refused: the checked plan
would no longer describe the take-off.

The horizontal estimate wanders too (PX4 SIH's EKF: 0.04 m std on the ground, 0.15 m in the air;
docs/vehicle.md): ``dxy`` is the same for x and y, faded out the same way, so the vehicle does
not lean against the ground during the spool towards where the estimate stood at connect. A
horizontal move beyond ``MAX_GROUND_SHIFT_M`` is refused (an estimate that jumps that far on
the ground is not one to take off on).

Pure: no clock of its own, no I/O.
"""
from __future__ import annotations

import math
from dataclasses import replace

from gs_core.flatness import FlatSample

__all__ = ["GroundOffset", "MAX_GROUND_OFFSET_M", "MAX_GROUND_SHIFT_M"]

#: the largest change of the ground's height estimate between the plan's check and the flight's
#: first step that the take-off absorbs, m
MAX_GROUND_OFFSET_M = 0.5
#: the largest horizontal move of the position estimate on the ground that the take-off absorbs, m
MAX_GROUND_SHIFT_M = 1.0


class GroundOffset:
    """Position offset of the reference over the plan's spool and take-off legs.

    Parameters
    ----------
    dz : float
        Height estimate at the flight's first step minus the plan's ground, m (ENU z, up).
    t_fade : float
        Plan time at which the fade starts (the take-off leg's start; 0 without a spool), s.
    t_end : float
        Plan time at which the offset is gone (the take-off leg's end), s; > ``t_fade``.
    dxy : (2,) float
        Horizontal estimate (x, y) at the first step minus the plan's start, m (ENU).

    Raises
    ------
    ValueError
        ``dz`` not finite or larger in magnitude than ``MAX_GROUND_OFFSET_M``; ``dxy`` not two
        finite numbers or longer than ``MAX_GROUND_SHIFT_M``; times not finite or
        ``t_end <= t_fade``.
    """

    def __init__(self, dz: float, t_fade: float, t_end: float, dxy=(0.0, 0.0)) -> None:
        dz, t_fade, t_end = float(dz), float(t_fade), float(t_end)
        if not math.isfinite(dz) or abs(dz) > MAX_GROUND_OFFSET_M:
            raise ValueError(f"the height estimate moved {dz:+.2f} m on the ground since the plan was "
                             f"checked (at most {MAX_GROUND_OFFSET_M:g} m)")
        try:
            dx, dy = (float(v) for v in dxy)
        except (TypeError, ValueError):
            raise ValueError(f"ground offset: dxy must be two numbers (m), got {dxy!r}") from None
        if not (math.isfinite(dx) and math.isfinite(dy)) or math.hypot(dx, dy) > MAX_GROUND_SHIFT_M:
            raise ValueError(f"the position estimate moved ({dx:+.2f}, {dy:+.2f}) m on the ground since "
                             f"the plan was checked (at most {MAX_GROUND_SHIFT_M:g} m)")
        if not (math.isfinite(t_fade) and math.isfinite(t_end) and 0.0 <= t_fade < t_end):
            raise ValueError(f"ground offset: need 0 <= t_fade < t_end, got {t_fade!r}, {t_end!r}")
        self.dz, self.t_fade, self.t_end = dz, t_fade, t_end
        self.dxy = (dx, dy)

    def fade(self, t: float) -> tuple[float, float, float, float, float]:
        """The fraction of the offset left at plan time ``t`` and its first four time
        derivatives (1, 1/s, ..., 1/s^4): 1 up to ``t_fade``, 0 from ``t_end`` on, between them
        1 - q(s) with the quintic q = 10 s^3 - 15 s^4 + 6 s^5 (velocity and acceleration
        continuous at both ends)."""
        if t <= self.t_fade:
            return 1.0, 0.0, 0.0, 0.0, 0.0
        if t >= self.t_end:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        T = self.t_end - self.t_fade
        s = (t - self.t_fade) / T
        q = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
        q1 = 30.0 * s * s * (1.0 - s) ** 2
        q2 = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s)
        q3 = 60.0 - 360.0 * s + 360.0 * s * s
        q4 = -360.0 + 720.0 * s
        return 1.0 - q, -q1 / T, -q2 / T**2, -q3 / T**3, -q4 / T**4

    def derivatives(self, t: float) -> tuple[float, float, float, float, float]:
        """The height offset at plan time ``t`` and its first four time derivatives (m, m/s,
        m/s^2, m/s^3, m/s^4): ``dz`` times :meth:`fade`."""
        return tuple(self.dz * f for f in self.fade(t))

    def __call__(self, t: float) -> float:
        """The height offset at plan time ``t``, m."""
        return self.derivatives(t)[0]

    def apply(self, sample: FlatSample, t: float) -> FlatSample:
        """``sample`` (the plan's at time ``t``) with the offset added to its position and the
        offset's derivatives to the position's (the feedforward stays consistent)."""
        f = self.fade(t)
        if not f[0] and not any(f[1:]):
            return sample
        dx, dy = self.dxy
        add = lambda v, k: (v[0] + dx * f[k], v[1] + dy * f[k], v[2] + self.dz * f[k])  # noqa: E731
        return replace(sample, p=add(sample.p, 0), v=add(sample.v, 1), a=add(sample.a, 2),
                       jerk=add(sample.jerk, 3), snap=add(sample.snap, 4))
