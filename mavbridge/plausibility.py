"""Plausibility bounds for incoming telemetry: what no quadcopter (and no sane clock) does.

:class:`Plausibility` holds the bounds :class:`mavbridge.telemetry.Telemetry` applies to every
position and attitude sample, and :class:`StreamClock` the per-stream timestamp logic
(duplicates, out of order, far-future timestamps, resynchronisation after a vehicle reboot).
Both are pure: no sockets, no wall clock (arrival times are passed in).

Why these defaults (docs/bridge.md, "Telemetry checks"):

- ``max_position`` 1e5 m: the bridge flies in a local frame whose origin is near home; 100 km
  is already far beyond any battery, and 1e30 (a probe of issue 13) is not a position.
- ``max_speed`` 100 m/s: above the fastest production multirotors (about 40-50 m/s) and far
  above what this controller commands (35 deg tilt); only record-class racing quadcopters
  exceed it. It bounds both the reported velocity and the speed implied by two positions.
- ``max_accel`` 50 m/s^2 (about 5 g): a 35 deg tilt at full thrust gives under 2 g horizontally;
  a racing quad peaks near 5 g. Bounds the change of reported velocity between samples.
- ``jump_margin`` 2 m and ``velocity_margin`` 5 m/s: slack added to the speed and acceleration
  bounds so that noise and small estimator corrections at short sample spacing (a 20 ms
  spacing allows only 2 m + 100 m/s * 0.02 s = 4 m) never trip the check; a 1 km jump does.
- ``future_s`` 10 s: a timestamp more than this ahead of the stream's clock (its last accepted
  timestamp advanced by the arrival-time difference) is refused; 10 s is far beyond any link
  latency yet small against the 49.7-day wrap of ``time_boot_ms``.
- ``resync_samples`` 5: that many consecutive refused samples that are consistent among
  themselves (increasing timestamps no more than ``future_s`` apart; for positions also
  plausible relative to each other) replace the old reference. At 50 Hz telemetry that is
  0.1 s: a reboot or a persistent estimator jump never locks the vehicle out, while one stray
  or forged sample (or a handful mixed into the real stream) never moves the clock or the
  anchor, since every accepted sample clears the candidates.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["Plausibility", "StreamClock"]


@dataclass(frozen=True)
class Plausibility:
    """Bounds on telemetry (SI units; world frame, either ENU or NED: only norms are used).

    Attributes
    ----------
    max_position : float
        Largest accepted distance of a position from the local origin, m.
    max_speed : float
        Largest accepted reported speed and speed implied by two consecutive positions, m/s.
    max_accel : float
        Largest accepted change of reported velocity per second between samples, m/s^2.
    jump_margin : float
        Position slack added to ``max_speed * dt``, m.
    velocity_margin : float
        Velocity slack added to ``max_accel * dt``, m/s.
    future_s : float
        Largest accepted lead of a timestamp over the stream's clock, s.
    resync_samples : int
        Consecutive consistent refused samples that resynchronise the clock (time reset) or
        re-anchor the position (after an implausible jump).
    """

    max_position: float = 1e5
    max_speed: float = 100.0
    max_accel: float = 50.0
    jump_margin: float = 2.0
    velocity_margin: float = 5.0
    future_s: float = 10.0
    resync_samples: int = 5

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "resync_samples":
                if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                    raise ValueError(f"plausibility.resync_samples must be an integer >= 1, got {v!r}")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v < 0 or (v == 0 and f.name not in ("jump_margin", "velocity_margin")):
                raise ValueError(f"plausibility.{f.name} must be a finite number > 0, got {v!r}")

    def bounds_reason(self, pos: np.ndarray, vel: np.ndarray) -> str:
        """``""`` if position (m) and velocity (m/s) are within the absolute bounds, else the
        reason (``"position_out_of_range"``, ``"velocity_out_of_range"``)."""
        if float(np.linalg.norm(pos)) > self.max_position:
            return "position_out_of_range"
        if float(np.linalg.norm(vel)) > self.max_speed:
            return "velocity_out_of_range"
        return ""

    def motion_reason(self, dt: float, pos0, vel0, pos1, vel1) -> str:
        """``""`` if going from (pos0, vel0) to (pos1, vel1) in ``dt`` s is physically possible,
        else ``"implausible_jump"`` (implied speed) or ``"implausible_acceleration"``."""
        dt = max(float(dt), 0.0)
        if float(np.linalg.norm(np.subtract(pos1, pos0))) > self.max_speed * dt + self.jump_margin:
            return "implausible_jump"
        if float(np.linalg.norm(np.subtract(vel1, vel0))) > self.max_accel * dt + self.velocity_margin:
            return "implausible_acceleration"
        return ""


class StreamClock:
    """The timestamp of one telemetry stream (integer microseconds, compared exactly).

    :meth:`check` classifies a new timestamp against the last accepted one: ``"ok"``,
    ``"duplicate"``, ``"out_of_order"`` (older) or ``"future_timestamp"`` (more than
    ``future_s`` ahead of the last accepted timestamp advanced by the arrival-time difference,
    so that a genuine telemetry gap is not mistaken for a future timestamp). Refused samples
    that are consistent among themselves are collected by :meth:`candidate`; once
    ``resync_samples`` are collected the caller resynchronises with :meth:`accept`.
    """

    def __init__(self, plaus: Plausibility) -> None:
        self.plaus = plaus
        self.us = -1
        self.mono = -math.inf
        self._cand: list[int] = []

    @property
    def started(self) -> bool:
        return self.us >= 0

    def check(self, t_us: int, t_mono: float) -> str:
        if self.us < 0:
            return "ok"
        if t_us == self.us:
            return "duplicate"
        if t_us < self.us:
            return "out_of_order"
        waited = max(t_mono - self.mono, 0.0) if math.isfinite(self.mono) else 0.0
        if t_us - self.us > (self.plaus.future_s + waited) * 1e6:
            return "future_timestamp"
        return "ok"

    def candidate(self, t_us: int) -> bool:
        """Record a refused (out-of-order or future) timestamp; True when ``resync_samples``
        consecutive ones are consistent (increasing, each within ``future_s`` of the previous)."""
        if self._cand and not (0 < t_us - self._cand[-1] <= self.plaus.future_s * 1e6):
            self._cand.clear()
        self._cand.append(t_us)
        return len(self._cand) >= self.plaus.resync_samples

    def accept(self, t_us: int, t_mono: float) -> None:
        self.us = t_us
        self.mono = t_mono
        self._cand.clear()
