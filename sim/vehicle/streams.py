"""Telemetry stream rates of one link, in integer plant steps (deterministic).

Every stream has an interval (``None``: off). SET_MESSAGE_INTERVAL semantics (MAVLink
MAV_CMD_SET_MESSAGE_INTERVAL): interval_us > 0 sets it, 0 restores the personality's default,
-1 turns the stream off. GET_MESSAGE_INTERVAL reports -1 for off, else the interval in us.
A positive interval is clamped to [``min_interval_us``, :data:`MAX_INTERVAL_US`] the way the
real autopilots do (:data:`MIN_INTERVAL_US`; docs/vehicle.md): a request for 1 us does not
make a 1 kHz stream.

Simulated-time streams are due when ``step >= next_due``; the next one is then due one interval
later (or one interval after now when the stream fell behind, so a stall never causes a
burst). :meth:`due` returns them in :data:`ORDER`: the status messages (SYS_STATUS,
EXTENDED_SYS_STATE, HOME_POSITION, GLOBAL_POSITION_INT, ATTITUDE_TARGET) first, then the state
messages (:data:`STATE_GROUP`: LOCAL_POSITION_NED, ODOMETRY, ATTITUDE_QUATERNION, ATTITUDE),
LOCAL_POSITION_NED before ATTITUDE and ATTITUDE last (the lockstep tick). HEARTBEAT is a wall-clock stream (so that peers discover
the vehicle while simulated time stands still in lockstep); its interval is kept here too.
"""
from __future__ import annotations

import math

from .config import STREAM_NAMES

__all__ = ["StreamScheduler", "ORDER", "SIM_STREAMS", "STATE_GROUP", "MIN_INTERVAL_US",
           "MAX_INTERVAL_US"]

#: shortest stream interval per personality, us: PX4's MAVLink thread sleeps at least
#: MAVLINK_MIN_INTERVAL = 1500 us between sends (mavlink_main.h), so no stream runs faster;
#: ArduPilot turns sub-ms requests into 1 ms and caps intervals at the scheduler loop period
#: / 0.8 (GCS_MAVLINK::cap_message_interval): 3125 us at the default SCHED_LOOP_RATE 400.
MIN_INTERVAL_US = {"px4": 1500.0, "ardupilot": 3125.0}
#: longest interval: ArduPilot caps requests above 60 s at 60 s (GCS_MAVLINK::set_message_interval);
#: used for both personalities (it also keeps GET_MESSAGE_INTERVAL within its int32 field)
MAX_INTERVAL_US = 60e6

#: emission order of simulated-time streams within one step (ATTITUDE last)
ORDER = tuple(n for n in STREAM_NAMES if n != "HEARTBEAT")
SIM_STREAMS = frozenset(ORDER)
#: the state of one instant: bundled into one datagram when bundling is on
STATE_GROUP = frozenset(("LOCAL_POSITION_NED", "ODOMETRY", "ATTITUDE_QUATERNION", "ATTITUDE"))


class StreamScheduler:
    """Intervals and due times of the streams of one link.

    Parameters
    ----------
    defaults : dict name -> Hz
        The personality's default rates (missing or 0: off by default).
    rate : float
        Plant rate, Hz (one step = 1 / rate s).
    overrides : dict name -> Hz, optional
        Configured rates replacing the defaults (0: off).
    min_interval_us : float
        Shortest interval a SET_MESSAGE_INTERVAL may set, us (longer requests are clamped to it).
    """

    def __init__(self, defaults: dict, rate: float, overrides: dict | None = None, *,
                 min_interval_us: float = 0.0) -> None:
        self.rate = float(rate)
        self.min_interval_us = float(min_interval_us)
        d = {n: float(defaults.get(n, 0.0)) for n in STREAM_NAMES}
        d.update({n: float(v) for n, v in (overrides or {}).items()})
        self._default = {n: self._steps(hz) for n, hz in d.items()}
        self.interval: dict[str, int | None] = dict(self._default)
        self.next_due: dict[str, int] = {n: 0 for n in ORDER}

    def _steps(self, hz: float) -> int | None:
        if hz <= 0:
            return None
        return max(1, int(round(self.rate / hz)))

    # -- SET/GET_MESSAGE_INTERVAL ----------------------------------------------
    def applied_us(self, interval_us: float) -> float | None:
        """The interval a positive request sets after clamping to [``min_interval_us``,
        :data:`MAX_INTERVAL_US`], us; -1 and 0 are returned as they are; None: invalid
        (NaN, inf, other negative values)."""
        if not isinstance(interval_us, (int, float)) or not math.isfinite(interval_us):
            return None
        if interval_us in (-1, 0):
            return float(interval_us)
        if interval_us < 0:
            return None
        return min(max(float(interval_us), self.min_interval_us), MAX_INTERVAL_US)

    def set_interval_us(self, name: str, interval_us: float, now_step: int) -> bool:
        """Apply MAV_CMD_SET_MESSAGE_INTERVAL (clamped, :meth:`applied_us`); False if the
        stream or the value is invalid."""
        applied = self.applied_us(interval_us)
        if name not in self.interval or applied is None:
            return False
        if applied == -1:
            self.interval[name] = None
        elif applied == 0:
            self.interval[name] = self._default[name]
        else:
            self.interval[name] = max(1, int(round(applied * 1e-6 * self.rate)))
        if name in self.next_due:
            self.next_due[name] = now_step
        return True

    def interval_us(self, name: str) -> int:
        """GET_MESSAGE_INTERVAL: -1 off, else the interval in microseconds."""
        iv = self.interval.get(name)
        return -1 if iv is None else int(round(iv / self.rate * 1e6))

    def period_s(self, name: str) -> float | None:
        iv = self.interval.get(name)
        return None if iv is None else iv / self.rate

    def enabled(self, name: str) -> bool:
        return self.interval.get(name) is not None

    # -- scheduling ------------------------------------------------------------
    def next_due_step(self) -> int | None:
        """The earliest step at which a simulated-time stream is due (None: all off)."""
        best = None
        for n in ORDER:
            if self.interval[n] is not None:
                d = self.next_due[n]
                if best is None or d < best:
                    best = d
        return best

    def due(self, step: int) -> list[str]:
        """Streams due at ``step`` (in :data:`ORDER`), rescheduled."""
        out = []
        for n in ORDER:
            iv = self.interval[n]
            if iv is None:
                continue
            nd = self.next_due[n]
            if step >= nd:
                out.append(n)
                nd += iv
                if nd <= step:
                    nd = step + iv
                self.next_due[n] = nd
        return out
