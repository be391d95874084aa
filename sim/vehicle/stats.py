"""Counters of what the vehicle received, rejected and sent.

Rejection reasons (one count per offending datagram or message):

============================  ==============================================================
``garbage``                   bytes that are not MAVLink (bad start byte, bad header)
``bad_crc``                   a frame whose checksum does not match
``truncated``                 a datagram ending in an incomplete frame
``bad_signature``             signing on: a signed frame with a wrong signature or an old
                              (replayed) timestamp
``unsigned``                  signing on: an unsigned frame
``wrong_target``              addressed to another system or component
``foreign_sysid``             an untargeted message from a system id not in ``gcs_sysids``
``own_sysid``                 a message claiming to come from our own system/component
``nan``                       a setpoint with NaN / infinite used fields
``out_of_range``              a setpoint with thrust outside 0..1, a body rate above the limit,
                              or an attitude at gimbal lock
``non_unit_quaternion``       a setpoint quaternion too far from unit length
``partial_rates``             ArduPilot: only some body rates given
``thrust_ignored``            ArduPilot: thrust masked out
``unsupported_command``       a COMMAND_LONG/COMMAND_INT the vehicle does not implement
``bad_param``                 PARAM_SET/READ of an unknown or read-only parameter or bad value
``internal_error``            a message whose handling raised (a bug; reported on stderr)
============================  ==============================================================

Not rejections, counted apart: ``ignored`` (valid but not used, e.g. a setpoint outside
GUIDED on ArduPilot, a message of another dialect), and the injected faults ``lost_in`` /
``lost_out``.

:class:`WireLatency` (``Stats.latency``) times the vehicle's controller at the vehicle: from a
LOCAL_POSITION_NED leaving to the first accepted SET_ATTITUDE_TARGET after it.
"""
from __future__ import annotations

import math
from array import array
from collections import Counter

__all__ = ["Stats", "WireLatency"]

_SHORT = {"garbage": "junk", "bad_crc": "crc", "truncated": "trunc", "bad_signature": "sig",
          "unsigned": "unsig", "wrong_target": "tgt", "foreign_sysid": "sysid",
          "own_sysid": "own", "nan": "nan", "out_of_range": "range",
          "non_unit_quaternion": "quat", "partial_rates": "rates", "thrust_ignored": "thr",
          "unsupported_command": "cmd", "bad_param": "param"}


class Stats:
    """Counters (module docstring). ``version`` changes whenever a rejection is counted."""

    def __init__(self) -> None:
        self.rx: Counter = Counter()
        self.rejected: Counter = Counter()
        self.ignored: Counter = Counter()
        self.tx = 0
        self.lost_in = 0
        self.lost_out = 0
        self.version = 0
        self.latency = WireLatency()

    def received(self, msg_type: str) -> None:
        self.rx[msg_type] += 1

    def reject(self, reason: str, n: int = 1) -> None:
        self.rejected[reason] += n
        self.version += 1

    def ignore(self, what: str) -> None:
        self.ignored[what] += 1

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    @property
    def rx_total(self) -> int:
        return sum(self.rx.values())

    def line(self) -> str:
        """One line for the end of a run."""
        rx = ", ".join(f"{k} {v}" for k, v in sorted(self.rx.items(), key=lambda kv: -kv[1]))
        rej = ", ".join(f"{k} {v}" for k, v in sorted(self.rejected.items()))
        ign = ", ".join(f"{k} {v}" for k, v in sorted(self.ignored.items()))
        return (f"rx {self.rx_total} ({rx or '-'}); rejected {self.rejected_total} "
                f"({rej or '-'}); ignored {sum(self.ignored.values())} ({ign or '-'}); "
                f"tx {self.tx}; lost in {self.lost_in}, out {self.lost_out}; "
                f"{self.latency.line()}")

    def as_dict(self) -> dict:
        """Every counter and the wire latency, for the ``--stats-file`` JSON."""
        return {"rx": dict(self.rx), "rejected": dict(self.rejected),
                "ignored": dict(self.ignored), "tx": self.tx, "lost_in": self.lost_in,
                "lost_out": self.lost_out, "wire_latency": self.latency.summary()}

    def short(self) -> str:
        """At most 50 characters for a STATUSTEXT: ``rej 12: crc 3 nan 2 tgt 7``."""
        s = f"rej {self.rejected_total}:"
        for k, v in sorted(self.rejected.items(), key=lambda kv: -kv[1]):
            part = f" {_SHORT.get(k, k)} {v}"
            if len(s) + len(part) > 50:
                break
            s += part
        return s


class WireLatency:
    """Wire latency of the vehicle's controller, timed at the vehicle (monotonic clock).

    For each position sample (LOCAL_POSITION_NED) the vehicle sends while armed,
    :meth:`sent` records when it left; :meth:`answered` (an accepted SET_ATTITUDE_TARGET)
    closes the sample that is still open with ``arrival - sent``. Rules:

    - only the *first* accepted setpoint after a sample answers it; later ones answer nothing;
    - a sample superseded by the next one before any setpoint came is ``unanswered``;
    - a sample sent while input was already waiting on the vehicle's sockets is ``ambiguous``
      and not timed (that input predates the sample but is read after it: a setpoint in it
      would look like an instant answer), and so is the sample still open at that moment
      (its answer may be in that input, read too late);
    - :meth:`cancel` drops the open sample uncounted (the vehicle disarmed).

    The latencies (s) go into a preallocated ring of ``capacity`` values (the newest win):
    nothing is allocated per message. The arrival is when the vehicle's loop reads the
    setpoint, so the figure includes the vehicle's own wake-up (the same for every controller).
    """

    def __init__(self, capacity: int = 16384) -> None:
        if capacity < 1:
            raise ValueError("capacity must be >= 1")
        self.capacity = int(capacity)
        self._ring = array("d", bytes(8 * self.capacity))
        self.count = 0          # samples timed (answered), all time
        self.sent_count = 0     # samples sent while measuring
        self.unanswered = 0
        self.ambiguous = 0
        self._open = math.nan   # send time of the open sample, nan = none

    def sent(self, t: float, *, ambiguous: bool = False) -> None:
        """A position sample left at monotonic time ``t`` (s); ``ambiguous``: input was
        already waiting when it left."""
        if self._open == self._open:  # still open: superseded
            if ambiguous:
                self.ambiguous += 1
            else:
                self.unanswered += 1
        self.sent_count += 1
        if ambiguous:
            self.ambiguous += 1
            self._open = math.nan
        else:
            self._open = t

    def answered(self, t: float) -> None:
        """An accepted setpoint arrived at monotonic time ``t`` (s)."""
        t0 = self._open
        if t0 == t0:
            self._ring[self.count % self.capacity] = t - t0
            self.count += 1
            self._open = math.nan

    def cancel(self) -> None:
        """Forget the open sample (not counted)."""
        self._open = math.nan

    def values(self) -> list[float]:
        """The latencies kept (at most ``capacity``, the newest), s, oldest first."""
        n = min(self.count, self.capacity)
        if self.count <= self.capacity:
            return list(self._ring[:n])
        k = self.count % self.capacity
        return list(self._ring[k:]) + list(self._ring[:k])

    def summary(self) -> dict:
        """``count`` (timed samples kept), ``median_us``, ``p99_us``, ``min_us``, ``max_us``
        (None without any), ``sent``, ``unanswered``, ``ambiguous``, ``timed_total``."""
        v = sorted(self.values())
        n = len(v)
        def q(p):
            if not n:
                return None
            x = p * (n - 1)
            i = int(x)
            j = min(i + 1, n - 1)
            return (v[i] + (v[j] - v[i]) * (x - i)) * 1e6
        return {"count": n, "median_us": q(0.5), "p99_us": q(0.99),
                "min_us": v[0] * 1e6 if n else None, "max_us": v[-1] * 1e6 if n else None,
                "sent": self.sent_count,
                "unanswered": self.unanswered, "ambiguous": self.ambiguous,
                "timed_total": self.count}

    def line(self) -> str:
        s = self.summary()
        if not s["count"]:
            return f"wire latency - (positions sent armed {s['sent']}, none answered)"
        return (f"wire latency median {s['median_us']:.0f} us, p99 {s['p99_us']:.0f} us, "
                f"n {s['count']} (of {s['sent']} positions sent armed; unanswered "
                f"{s['unanswered']}, ambiguous {s['ambiguous']})")
