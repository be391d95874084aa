"""Height steps of a mission flown as smooth transitions centred on the step (the flight plan's).

The thesis' Lissajous (§5.2) is piecewise constant in z: a 4 m step is not a reference a vehicle
can follow, so the core's thrust goes bang-bang between its limits (2 g, then the 0.3 g floor of
an autopilot in the air) for about 2 s. At the low end the tilt moves the vehicle little
(horizontal acceleration u1 sin(tilt)), the horizontal error grows, the linear law tilts up to
the limit, and when the thrust comes back at that tilt the vehicle is kicked sideways: on PX4
SIH a 10-15 deg tilt transient at 0.4 Hz after each step, decaying over 4-5 s (docs/bridge.md).

A flight plan knows the mission in advance, so it flies each step as the degree-7 transition::

    z(t) = z0 + (z1 - z0) s((t - t_step) / T + 1/2),
    s(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7     (s' = 140 tau^3 (1 - tau)^3)

centred on the step time (half before, half after: of the transitions of one shape and length,
the centred one is closest to the step in the squared error), with zero velocity, acceleration
and jerk at both ends, so the flatness feedforward carries the climb's thrust and the tilt that
goes with it. Its length T = sqrt(S2_PEAK |z1 - z0| / step_accel) makes the peak vertical
acceleration ``step_accel``; a transition that would overlap a neighbour or leave the mission is
shortened to fit (and accelerates harder). The mission's own reference, with its steps, stays
what tracking is scored against (:meth:`gs_core.flight_plan.FlightPlan.scored_output`).

Pure: no I/O.
"""
from __future__ import annotations

import math

from .flatness import FlatSample
from .reference import Trajectory

__all__ = ["ShapedSteps", "shaped", "transition_duration", "STEP_ACCEL", "S2_PEAK"]

#: peak vertical acceleration of a shaped height step, m/s^2 (the flight plan's default, 0.5 g)
STEP_ACCEL = 4.9
#: max |s''(tau)| of the transition: 420 tau^2 (1 - tau)^2 (1 - 2 tau) at tau = (5 - sqrt 5) / 10,
#: where tau (1 - tau) = 1/5 and 1 - 2 tau = sqrt(5) / 5
S2_PEAK = 420.0 * math.sqrt(5.0) / 125.0


def _jet(tau: float) -> tuple[float, float, float, float, float]:
    """s and its first four derivatives with respect to tau, tau in [0, 1]."""
    t2 = tau * tau
    t3 = t2 * tau
    return (t2 * t2 * (35.0 - 84.0 * tau + 70.0 * t2 - 20.0 * t3),
            t3 * (140.0 - 420.0 * tau + 420.0 * t2 - 140.0 * t3),
            t2 * (420.0 - 1680.0 * tau + 2100.0 * t2 - 840.0 * t3),
            tau * (840.0 - 5040.0 * tau + 8400.0 * t2 - 4200.0 * t3),
            840.0 - 10080.0 * tau + 25200.0 * t2 - 16800.0 * t3)


def transition_duration(dz: float, step_accel: float) -> float:
    """Length (s) of the transition of a height step ``dz`` (m) whose peak vertical
    acceleration is ``step_accel`` (m/s^2, > 0)."""
    return math.sqrt(S2_PEAK * abs(float(dz)) / float(step_accel))


class ShapedSteps(Trajectory):
    """``mission`` with each height step of ``mission.z_steps()`` flown as a centred transition
    (module docstring); equal to the mission outside the transitions.

    Parameters
    ----------
    mission : Trajectory
        With ``z_steps()``: (t, z_before, z_after) per step, times increasing in (0, duration).
    step_accel : float
        Peak vertical acceleration of a transition, m/s^2 (> 0).

    Attributes
    ----------
    transitions : tuple of (t_start, T, z0, z1)
        Each transition's start (s, mission time), length (s) and heights (m).
    """

    def __init__(self, mission: Trajectory, step_accel: float) -> None:
        if not (isinstance(step_accel, (int, float)) and math.isfinite(step_accel) and step_accel > 0):
            raise ValueError(f"step_accel must be a finite number > 0, got {step_accel!r}")
        super().__init__(mission.name, mission.duration,
                         {**mission.params_dict(), "step_accel": float(step_accel)})
        self.mission = mission
        steps = list(mission.z_steps())
        out = []
        for i, (ts, z0, z1) in enumerate(steps):
            T = transition_duration(z1 - z0, step_accel)
            room = [2.0 * ts, 2.0 * (mission.duration - ts)]  # within the mission
            if i > 0:
                room.append(ts - steps[i - 1][0])           # half the gap to each neighbour
            if i + 1 < len(steps):
                room.append(steps[i + 1][0] - ts)
            T = min([T] + room)
            if T > 0:
                out.append((ts - 0.5 * T, T, float(z0), float(z1)))
        self.transitions = tuple(out)

    def _flat(self, t: float) -> FlatSample:
        s = self.mission.flat(t)
        for t0, T, z0, z1 in self.transitions:
            tau = (t - t0) / T
            if 0.0 < tau < 1.0:
                dz = z1 - z0
                j = _jet(tau)
                return FlatSample(p=(s.p[0], s.p[1], z0 + dz * j[0]),
                                  v=(s.v[0], s.v[1], dz * j[1] / T),
                                  a=(s.a[0], s.a[1], dz * j[2] / T ** 2),
                                  jerk=(s.jerk[0], s.jerk[1], dz * j[3] / T ** 3),
                                  snap=(s.snap[0], s.snap[1], dz * j[4] / T ** 4),
                                  psi=s.psi, psi_dot=s.psi_dot, psi_ddot=s.psi_ddot)
        return s


def shaped(mission: Trajectory, step_accel: float = STEP_ACCEL) -> Trajectory:
    """``mission`` with its height steps shaped (:class:`ShapedSteps`), or ``mission`` itself
    when it has none or ``step_accel`` is 0.

    Raises
    ------
    ValueError
        ``step_accel`` negative or not finite.
    """
    if isinstance(step_accel, bool) or not isinstance(step_accel, (int, float)) or not (
            math.isfinite(step_accel) and step_accel >= 0):
        raise ValueError(f"step_accel must be a finite number >= 0, got {step_accel!r}")
    if step_accel == 0 or not mission.z_steps():
        return mission
    return ShapedSteps(mission, float(step_accel))
