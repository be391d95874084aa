"""Flight plans: the legs a real flight flies around a mission (:mod:`gs_core.reference`'s
scenarios): take-off and landing transfers, run-in and run-out legs into and out of a moving
mission, the descent to touchdown, and the plan that joins them (:func:`flight_plan`; the
bridge's plan, docs/bridge.md).

Frame and units as :mod:`gs_core.reference`: world ENU, SI units, radians, the yaw unwrapped.

Runtime module: numpy only.
"""
from __future__ import annotations

import math

import numpy as np

from .flatness import _ZERO3, FlatSample
from .reference import Trajectory

__all__ = ["TransferTrajectory", "RunTrajectory", "DescentTrajectory", "YawShifted", "FlightPlan",
           "flight_plan", "run_duration"]


def _smoothstep7(tau: float) -> tuple[float, float, float, float, float]:
    """s(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7 and its derivatives d^k s / d tau^k,
    k = 1..4: a 0 -> 1 transfer with zero velocity, acceleration and jerk at both ends."""
    t2, t3 = tau * tau, tau * tau * tau
    s = t2 * t2 * (35.0 - 84.0 * tau + 70.0 * t2 - 20.0 * t3)
    s1 = 140.0 * t3 - 420.0 * t2 * t2 + 420.0 * t2 * t3 - 140.0 * t3 * t3
    s2 = 420.0 * t2 - 1680.0 * t3 + 2100.0 * t2 * t2 - 840.0 * t2 * t3
    s3 = 840.0 * tau - 5040.0 * t2 + 8400.0 * t3 - 4200.0 * t2 * t2
    s4 = 840.0 - 10080.0 * tau + 25200.0 * t2 - 16800.0 * t3
    return s, s1, s2, s3, s4


class TransferTrajectory(Trajectory):
    """A smooth point-to-point transfer (p0, psi0) -> (p1, psi1) in ``duration`` seconds, at
    rest at both ends (zero velocity, acceleration and jerk): take-off and landing legs.

    Parameters
    ----------
    p0, p1 : sequence of 3 floats
        Start and end position, m, world ENU.
    psi0, psi1 : float
        Start and end yaw, rad (unwrapped: the turn is psi1 - psi0 exactly).
    duration : float
        s, > 0.
    name : str
    """

    def __init__(self, p0, psi0: float, p1, psi1: float, duration: float, name: str = "transfer") -> None:
        p0 = np.array(p0, dtype=float)
        p1 = np.array(p1, dtype=float)
        if p0.shape != (3,) or p1.shape != (3,) or not (np.isfinite(p0).all() and np.isfinite(p1).all()):
            raise ValueError(f"{name}: p0 and p1 must be 3 finite numbers")
        for v in (psi0, psi1):
            if not math.isfinite(v):
                raise ValueError(f"{name}: yaw must be finite, got {v!r}")
        super().__init__(name, duration, {"p0": p0.tolist(), "psi0": float(psi0),
                                          "p1": p1.tolist(), "psi1": float(psi1)})
        self._p0, self._dp = p0, p1 - p0
        self._psi0, self._dpsi = float(psi0), float(psi1) - float(psi0)

    def _flat(self, t: float) -> FlatSample:
        T = self.duration
        s, s1, s2, s3, s4 = _smoothstep7(t / T)
        dp, dpsi = self._dp, self._dpsi
        return FlatSample(p=self._p0 + s * dp, v=(s1 / T) * dp, a=(s2 / T ** 2) * dp,
                          psi=self._psi0 + s * dpsi, psi_dot=s1 / T * dpsi,
                          psi_ddot=s2 / T ** 2 * dpsi, jerk=(s3 / T ** 3) * dp,
                          snap=(s4 / T ** 4) * dp)


def _hermite7(T: float, y0, y1) -> np.ndarray:
    """Coefficients c (8,) of y(t) = sum_k c_k (t/T)^k with d^i y/dt^i = y0[i] at t = 0 and
    y1[i] at t = T, i = 0..3 (two-point Hermite interpolation of degree 7)."""
    M, b = np.zeros((8, 8)), np.zeros(8)
    for i in range(4):
        M[i, i] = math.factorial(i)                                   # tau = 0
        M[4 + i, i:] = [math.factorial(k) / math.factorial(k - i) for k in range(i, 8)]  # tau = 1
        b[i], b[4 + i] = y0[i] * T ** i, y1[i] * T ** i               # d/dt = (1/T) d/dtau
    return np.linalg.solve(M, b)


#: per derivative order 0..4: the powers k = order..7 of tau^k and the falling factorials
#: k! / (k - order)! that the order-th derivative of tau^k carries
_FALL7 = tuple((np.arange(o, 8), np.array([math.factorial(j) / math.factorial(j - o) for j in range(o, 8)]))
               for o in range(5))

#: Gram matrix of the second tau-derivatives of 1, tau, ..., tau^7 over [0, 1]
_H7 = np.array([[j * (j - 1) * k * (k - 1) / (j + k - 3) if j >= 2 and k >= 2 else 0.0
                 for k in range(8)] for j in range(8)])


class RunTrajectory(Trajectory):
    """A run-in or run-out leg: from rest into a moving state, or from a moving state to rest.

    A mission that starts (or ends) moving cannot be entered from hover without a jump of the
    reference's velocity: the Lissajous starts at 5 m/s. This leg is a degree-7 polynomial per flat
    output (x, y, z, psi) that matches the moving state's value and first three derivatives
    (position: p, v, a, jerk; yaw: psi, psi_dot, psi_ddot and 0) at one end and is at rest (zero
    velocity, acceleration and jerk) at the other. The rest point is the one that minimises the
    integral of the squared acceleration over the leg (for a state moving at constant velocity
    v, about v * duration / 2 behind or ahead of it); its height is raised to ``floor_z`` where
    it would lie below.

    Parameters
    ----------
    moving : FlatSample
        The moving end's state: the mission's first sample (``end="in"``) or its last
        (``end="out"``). World ENU, SI, psi unwrapped.
    duration : float
        s (> 0).
    end : {"in", "out"}
        "in": rest at t = 0, ``moving`` at t = duration; "out": ``moving`` at t = 0, rest at the end.
    floor_z : float, optional
        Lowest height of the rest point, m (world z).
    name : str

    Attributes
    ----------
    rest_p : ndarray (3,)
        The rest point, m, world ENU.
    rest_psi : float
        The yaw at rest, rad (unwrapped).
    """

    def __init__(self, moving: FlatSample, duration: float, end: str = "in",
                 floor_z: float | None = None, name: str = "run") -> None:
        if end not in ("in", "out"):
            raise ValueError(f"{name}: end must be 'in' or 'out', got {end!r}")
        super().__init__(name, duration, {"end": end})
        T = self.duration
        axes = [(moving.p[i], moving.v[i], moving.a[i], moving.jerk[i]) for i in range(3)]
        axes.append((moving.psi, moving.psi_dot, moving.psi_ddot, 0.0))
        self._c, rest = [], []
        for i, m in enumerate(axes):
            def coeffs(r, m=m):
                rest_state = (r, 0.0, 0.0, 0.0)
                return _hermite7(T, rest_state, m) if end == "in" else _hermite7(T, m, rest_state)
            c0, g = coeffs(0.0), coeffs(1.0) - coeffs(0.0)      # c(r) = c0 + r g
            r = -float(g @ _H7 @ c0) / float(g @ _H7 @ g)       # min int (d^2 y / dtau^2)^2
            if i == 2 and floor_z is not None:
                r = max(r, float(floor_z))
            rest.append(r)
            self._c.append(c0 + r * g)
        self.rest_p, self.rest_psi = np.array(rest[:3]), float(rest[3])

    def _flat(self, t: float) -> FlatSample:
        T, tau = self.duration, t / self.duration
        d = np.zeros((4, 5))      # d[axis, order]: the value and derivatives 1..4 in t
        for ax, c in enumerate(self._c):
            for order, (k, fall) in enumerate(_FALL7):
                d[ax, order] = float(np.sum(c[order:] * fall * tau ** (k - order))) / T ** order
        return FlatSample(p=d[:3, 0].copy(), v=d[:3, 1].copy(), a=d[:3, 2].copy(), psi=d[3, 0],
                          psi_dot=d[3, 1], psi_ddot=d[3, 2], jerk=d[:3, 3].copy(), snap=d[:3, 4].copy())


class DescentTrajectory(Trajectory):
    """A vertical descent at constant ``rate`` from rest at ``p0``, its speed ramped up smoothly
    over ``ramp`` seconds (velocity 0 -> rate by the 7th-order smoothstep, so acceleration, jerk
    and snap are continuous): the touchdown leg of a flight plan, which goes on below the ground
    to press the vehicle onto it.

    Parameters
    ----------
    p0 : sequence of 3 floats
        Start position (at rest), m, world ENU.
    psi : float
        Yaw held, rad.
    rate : float
        Descent speed after the ramp, m/s (> 0).
    ramp : float
        s (> 0, at most ``duration``).
    duration : float
        s (> 0).
    name : str
    """

    def __init__(self, p0, psi: float, rate: float, ramp: float, duration: float,
                 name: str = "descent") -> None:
        p0 = np.array(p0, dtype=float)
        if p0.shape != (3,) or not np.isfinite(p0).all() or not math.isfinite(psi):
            raise ValueError(f"{name}: p0 must be 3 finite numbers and psi finite")
        for key, v in (("rate", rate), ("ramp", ramp), ("duration", duration)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: {key} must be > 0, got {v!r}")
        if ramp > duration:
            raise ValueError(f"{name}: ramp ({ramp:g} s) longer than the leg ({duration:g} s)")
        super().__init__(name, duration, {"p0": p0.tolist(), "psi": float(psi), "rate": float(rate),
                                          "ramp": float(ramp)})
        self._p0, self._psi, self._rate, self._ramp = p0, float(psi), float(rate), float(ramp)

    def _flat(self, t: float) -> FlatSample:
        T, w = self._ramp, -self._rate
        if t < T:
            tau = t / T
            s, s1, s2, s3, _ = _smoothstep7(tau)
            t4 = tau ** 4
            dist = T * t4 * tau * (7.0 - 14.0 * tau + 10.0 * tau * tau - 2.5 * tau ** 3)  # T * int_0^tau s
            dz, vz, az, jz, sz = w * dist, w * s, w * s1 / T, w * s2 / T ** 2, w * s3 / T ** 3
        else:
            dz, vz, az, jz, sz = w * (0.5 * T + (t - T)), w, 0.0, 0.0, 0.0
        e = np.array([0.0, 0.0, 1.0])
        return FlatSample(p=self._p0 + dz * e, v=vz * e, a=az * e, psi=self._psi, psi_dot=0.0,
                          psi_ddot=0.0, jerk=jz * e, snap=sz * e)


class YawShifted(Trajectory):
    """A trajectory with its yaw shifted by a constant (e.g. 2 pi k, to start next to the
    vehicle's current unwrapped yaw)."""

    def __init__(self, inner: Trajectory, dpsi: float) -> None:
        super().__init__(inner.name, inner.duration, inner._params)
        self.inner, self.dpsi = inner, float(dpsi)

    def _flat(self, t: float) -> FlatSample:
        s = self.inner.flat(t)
        return FlatSample(p=s.p, v=s.v, a=s.a, psi=s.psi + self.dpsi, psi_dot=s.psi_dot,
                          psi_ddot=s.psi_ddot, jerk=s.jerk, snap=s.snap)


class FlightPlan(Trajectory):
    """Trajectories flown one after the other; ``phase(t)`` names the active one.

    Parameters
    ----------
    legs : sequence of (str, Trajectory)
        Phase name and trajectory, in order; each leg's own time starts at 0.
    scored : dict of str to Trajectory, optional
        Per leg name, the reference tracking is scored against where it differs from the one
        flown (the mission before its height steps were shaped, :mod:`gs_core.step_shaping`);
        same duration as the leg.
    """

    def __init__(self, legs, scored: dict | None = None) -> None:
        legs = [(str(n), tr) for n, tr in legs]
        if not legs:
            raise ValueError("a flight plan needs at least one leg")
        self.scored = dict(scored or {})
        for name, tr in self.scored.items():
            flown = [t for n, t in legs if n == name]
            if not flown or any(abs(f.duration - tr.duration) > 1e-9 for f in flown):
                raise ValueError(f"flight plan: the scored reference of leg {name!r} needs a leg "
                                 "of that name and its duration")
        self.legs = legs
        self.starts = np.cumsum([0.0] + [tr.duration for _, tr in legs[:-1]]).tolist()
        total = self.starts[-1] + legs[-1][1].duration
        super().__init__("plan", total, {"legs": [n for n, _ in legs]})

    def _index(self, t: float) -> int:
        i = len(self.starts) - 1
        while i > 0 and t < self.starts[i]:
            i -= 1
        return i

    def phase(self, t: float) -> str:
        """Name of the leg active at t (clamped like :meth:`flat`)."""
        return self.legs[self._index(min(max(float(t), 0.0), self.duration))][0]

    def leg_start(self, name: str) -> float:
        """Start time of the first leg called ``name``, s."""
        for (n, _), t0 in zip(self.legs, self.starts):
            if n == name:
                return t0
        raise ValueError(f"no leg {name!r} in the plan")

    def _flat(self, t: float) -> FlatSample:
        i = self._index(t)
        return self.legs[i][1].flat(t - self.starts[i])

    def scored_output(self, t: float) -> np.ndarray:
        """The reference tracking is scored against at plan time t, (x, y, z, psi) (4,): the
        flown :meth:`output`, except in a leg with a ``scored`` reference (time clamped like
        :meth:`flat`)."""
        t = min(max(float(t), 0.0), self.duration)
        i = self._index(t)
        alt = self.scored.get(self.legs[i][0])
        return self.output(t) if alt is None else alt.output(t - self.starts[i])


#: the take-off leg climbs at least this high before it moves sideways, m
TAKEOFF_MIN_HEIGHT = 1.0
#: the landing leg ends at rest this high above the take-off ground, m; the touchdown leg
#: descends from there at TOUCHDOWN_RATE (after a TOUCHDOWN_RAMP s ramp) to TOUCHDOWN_DEPTH m
#: below the ground: the vehicle meets the ground at that speed, whatever its height estimate
#: says, and the reference keeps pressing it down until the land detector sees it (a reference
#: that stops at the ground leaves the vehicle hovering at the estimate's error above it)
FLARE_HEIGHT = 0.5
TOUCHDOWN_RATE = 0.3
TOUCHDOWN_RAMP = 1.0
TOUCHDOWN_DEPTH = 0.5
#: mean acceleration of the run-in and run-out legs, m/s^2 (:func:`flight_plan`'s default); the
#: yaw's and the acceleration's own bounds on those legs' length (rad/s^2, m/s^3); below
#: RUN_AT_REST (m/s, m/s^2, rad/s) a mission's end counts as at rest and gets no run leg
RUN_ACCEL = 1.0
RUN_YAW_ACCEL = 0.5
RUN_JERK = 1.0
RUN_AT_REST = 0.05


def run_duration(sample: FlatSample, run_accel: float) -> float:
    """Length of the run-in or run-out leg into or out of ``sample``, s; 0 when the sample is
    (nearly) at rest or ``run_accel`` is 0.

    The longest of 2 s, speed / ``run_accel`` (the leg's mean acceleration; its peak is about
    1.7 times that), acceleration / ``RUN_JERK`` and yaw rate / ``RUN_YAW_ACCEL``.
    """
    if run_accel == 0.0:
        return 0.0
    speed, accel = float(np.linalg.norm(sample.v)), float(np.linalg.norm(sample.a))
    if max(speed, accel, abs(sample.psi_dot)) < RUN_AT_REST:
        return 0.0
    return max(2.0, speed / run_accel, accel / RUN_JERK, abs(sample.psi_dot) / RUN_YAW_ACCEL)


def flight_plan(mission: Trajectory, start, psi_start: float, *, climb_rate: float = 1.0,
                descent_rate: float = 0.5, hold: float = 2.0, spool: float = 0.0,
                run_accel: float = RUN_ACCEL, step_accel: float | None = None) -> FlightPlan:
    """Take off from ``start``, fly ``mission``, land below its end point.

    The mission's height steps (``mission.z_steps()``, the Lissajous') are flown as smooth
    transitions centred on each step with a peak vertical acceleration ``step_accel``
    (:mod:`gs_core.step_shaping`); the plan's :meth:`FlightPlan.scored_output` is the mission
    as given, steps and all.

    Legs: ``spool`` (``spool`` seconds on the ground at ``start``, left out when 0: the motors of
    a real autopilot spool up before the reference climbs; ArduCopter lifts off 1.5-2 s after
    its first command), ``takeoff`` (straight up from the ground position ``start`` at yaw ``psi_start`` to the
    height of the mission's first point, at least ``TAKEOFF_MIN_HEIGHT`` above the ground, at about
    ``climb_rate``), ``approach`` (a smooth transfer from there to the mission's first point and
    yaw, yaw at most 0.5 rad/s on average; left out when there is nothing to approach), ``hold`` (``hold`` seconds at
    rest there), ``runin`` (:class:`RunTrajectory` from rest into the mission's first state, its
    position, velocity, acceleration, jerk and yaw rate, :func:`run_duration` seconds; left out
    when the mission starts at rest or ``run_accel`` is 0: the take-off, approach and hold then
    end at the mission's first point, and the reference's velocity jumps there),
    ``mission``, ``settle`` (from the mission's last state to rest: a :class:`RunTrajectory` out
    of it when it ends moving, else ``hold`` seconds at rest at its last point), ``land`` (down to
    ``FLARE_HEIGHT`` above the ground height of ``start`` at about ``descent_rate``, at rest
    there), ``touchdown`` (:class:`DescentTrajectory` at ``TOUCHDOWN_RATE`` m/s down to
    ``TOUCHDOWN_DEPTH`` below the ground: it meets the ground about
    ``FLARE_HEIGHT / TOUCHDOWN_RATE + TOUCHDOWN_RAMP / 2`` s into the leg and then presses).

    The mission's yaw is shifted by the multiple of 2 pi nearest to ``psi_start`` so the
    take-off never turns more than half a turn.

    Parameters
    ----------
    mission : Trajectory
    start : sequence of 3 floats
        Position on the ground, m, ENU (its z is the ground height).
    psi_start : float
        Current (unwrapped) yaw, rad.
    climb_rate, descent_rate : float
        Average vertical speeds of the take-off and landing legs, m/s (> 0).
    hold : float
        Seconds at rest before the mission and before the landing (> 0).
    spool : float
        Seconds on the ground before the take-off (>= 0).
    run_accel : float
        Mean acceleration of the run-in and run-out legs, m/s^2 (>= 0; 0: no run legs).
    step_accel : float, optional
        Peak vertical acceleration of a shaped height step, m/s^2 (>= 0; 0: the steps as
        they are; default :data:`gs_core.step_shaping.STEP_ACCEL`).
    """
    from .step_shaping import STEP_ACCEL, shaped

    for name, v in (("climb_rate", climb_rate), ("descent_rate", descent_rate), ("hold", hold)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"flight plan: {name} must be > 0, got {v!r}")
    if not (math.isfinite(run_accel) and run_accel >= 0):
        raise ValueError(f"flight plan: run_accel must be >= 0, got {run_accel!r}")
    if not (math.isfinite(spool) and spool >= 0):
        raise ValueError(f"flight plan: spool must be >= 0, got {spool!r}")
    start = np.array(start, dtype=float)
    given = mission
    mission = shaped(mission, STEP_ACCEL if step_accel is None else step_accel)
    is_shaped = mission is not given
    first = mission.flat(0.0)
    k = round((psi_start - first.psi) / (2.0 * math.pi))
    if k:
        mission = YawShifted(mission, 2.0 * math.pi * k)
        given = YawShifted(given, 2.0 * math.pi * k)
        first = mission.flat(0.0)
    last = mission.flat(mission.duration)
    floor = float(start[2]) + TAKEOFF_MIN_HEIGHT
    t_in, t_out = run_duration(first, run_accel), run_duration(last, run_accel)
    runin = RunTrajectory(first, t_in, "in", min(float(first.p[2]), floor), "runin") if t_in else None
    settle = (RunTrajectory(last, t_out, "out", min(float(last.p[2]), floor), "settle") if t_out else
              TransferTrajectory(last.p, last.psi, last.p, last.psi, hold, "settle"))
    if runin is not None:  # the take-off, approach and hold lead to the run-in's rest point
        first = FlatSample(p=runin.rest_p, v=_ZERO3, a=_ZERO3, psi=runin.rest_psi, psi_dot=0.0, psi_ddot=0.0)
    rest_end = settle.flat(settle.duration)
    # take off vertically (a vehicle on the ground cannot follow a horizontal reference: it would
    # be dragged along it, and its autopilot's spool-up makes it lift off late), then approach
    up = np.array([start[0], start[1], max(float(first.p[2]), float(start[2]) + TAKEOFF_MIN_HEIGHT)])
    t_up = max(2.0, 1.875 * float(up[2] - start[2]) / climb_rate)  # 1.875: peak/average speed
    dist = float(np.linalg.norm(first.p - up))
    legs = [("spool", TransferTrajectory(start, psi_start, start, psi_start, spool, "spool"))] if spool else []
    legs.append(("takeoff", TransferTrajectory(start, psi_start, up, psi_start, t_up, "takeoff")))
    if dist > 0.05 or abs(first.psi - psi_start) > 0.05:
        t_ap = max(2.0, 1.875 * dist / climb_rate, 1.875 * abs(first.psi - psi_start) / 0.5)
        legs.append(("approach", TransferTrajectory(up, psi_start, first.p, first.psi, t_ap, "approach")))
    rest, rest_psi = rest_end.p, rest_end.psi
    flare = np.array([rest[0], rest[1], start[2] + FLARE_HEIGHT])
    t_down = max(2.0, 1.875 * float(rest[2] - flare[2]) / descent_rate)
    t_touch = TOUCHDOWN_RAMP + (FLARE_HEIGHT + TOUCHDOWN_DEPTH - 0.5 * TOUCHDOWN_RATE * TOUCHDOWN_RAMP) / TOUCHDOWN_RATE
    legs.append(("hold", TransferTrajectory(first.p, first.psi, first.p, first.psi, hold, "hold")))
    if runin is not None:
        legs.append(("runin", runin))
    return FlightPlan(legs + [
        ("mission", mission),
        ("settle", settle),
        ("land", TransferTrajectory(rest, rest_psi, flare, rest_psi, t_down, "land")),
        ("touchdown", DescentTrajectory(flare, rest_psi, TOUCHDOWN_RATE, TOUCHDOWN_RAMP, t_touch, "touchdown")),
    ], scored={"mission": given} if is_shaped else None)
