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
"""
from __future__ import annotations

from collections import Counter

__all__ = ["Stats"]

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
                f"tx {self.tx}; lost in {self.lost_in}, out {self.lost_out}")

    def short(self) -> str:
        """At most 50 characters for a STATUSTEXT: ``rej 12: crc 3 nan 2 tgt 7``."""
        s = f"rej {self.rejected_total}:"
        for k, v in sorted(self.rejected.items(), key=lambda kv: -kv[1]):
            part = f" {_SHORT.get(k, k)} {v}"
            if len(s) + len(part) > 50:
                break
            s += part
        return s
