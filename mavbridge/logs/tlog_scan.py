"""The tlog scanner: records (8-byte big-endian us stamp + one MAVLink 1 or 2 packet) -> the
decoded messages the readers use, with corrupted stretches skipped and counted.

Framing is ours (to resynchronise after damage and to skip unused records cheaply); decoding and
CRC are pymavlink's. The oracle test checks it against pymavlink's own tlog reader on the shared
logs (``tests/mavbridge/logs/test_tlog_scan.py``).
"""
from __future__ import annotations

import re

from typing import TYPE_CHECKING, NamedTuple

from mavwire.tlog import RECORD_STAMP

if TYPE_CHECKING:  # pragma: no cover
    from .samples import Rejects

__all__ = ["scan_tlog", "ScannedMessage", "WANTED", "DAY_US", "MSG_HEARTBEAT", "MSG_ATTITUDE",
           "MSG_LOCAL", "MSG_GLOBAL", "MSG_SET_TARGET", "MSG_TARGET", "MSG_ODOMETRY",
           "MSG_SET_POS_TARGET", "MSG_POS_TARGET", "MSG_EXT_STATE"]

DAY_US = 86_400 * 1_000_000

MSG_HEARTBEAT = 0
MSG_ATTITUDE = 30
MSG_LOCAL = 32
MSG_GLOBAL = 33
MSG_SET_TARGET = 82
MSG_TARGET = 83
MSG_ODOMETRY = 331
MSG_SET_POS_TARGET = 84
MSG_POS_TARGET = 85
MSG_EXT_STATE = 245
WANTED = {MSG_HEARTBEAT: "HEARTBEAT", MSG_ATTITUDE: "ATTITUDE", MSG_LOCAL: "LOCAL_POSITION_NED",
           MSG_GLOBAL: "GLOBAL_POSITION_INT", MSG_TARGET: "ATTITUDE_TARGET",
           MSG_SET_TARGET: "SET_ATTITUDE_TARGET", MSG_ODOMETRY: "ODOMETRY",
           MSG_SET_POS_TARGET: "SET_POSITION_TARGET_LOCAL_NED",
           MSG_POS_TARGET: "POSITION_TARGET_LOCAL_NED", MSG_EXT_STATE: "EXTENDED_SYS_STATE"}
_MARKER = re.compile(b"[\xfd\xfe]")


class ScannedMessage(NamedTuple):
    """One decoded record: its stamp (us since the epoch), source system, message id, message."""

    t_us: int
    src: int
    msgid: int
    msg: object


def scan_tlog(data: bytearray, rej: Rejects, progress):
    """Yield a :class:`ScannedMessage` for each record of the :data:`WANTED` types.

    Framing is ours (record = 8-byte big-endian stamp + one MAVLink 1 or 2 packet), decoding
    and CRC are pymavlink's. Records of other types are skipped by their length when the next
    record starts where it should; anything else is corruption: count it once and skip to the
    next record whose CRC checks.
    """
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    mav = mavlink.MAVLink(None)
    decode = mav.decode
    known = mavlink.mavlink_map
    crc = mavlink.x25crc
    L = len(data)
    ts_at = RECORD_STAMP.unpack_from
    state = {"last": None, "skipped": 0}

    def valid_at(q: int) -> bool:
        if q < 0 or q + 8 + 8 > L:
            return False
        if data[q + 8] == 0xFD:
            if q + 18 > L:
                return False
            flen = data[q + 9] + 12 + (13 if data[q + 10] & 1 else 0)
            mid = data[q + 15] | data[q + 16] << 8 | data[q + 17] << 16
        else:
            flen = data[q + 9] + 8
            mid = data[q + 13]
        end = q + 8 + flen
        if end > L or mid not in known:
            return False
        try:
            decode(data[q + 8:end])
        except Exception:
            return False
        last = state["last"]
        return last is None or abs(ts_at(data, q)[0] - last) <= DAY_US

    def resync(p: int) -> int:
        while True:
            m = _MARKER.search(data, p + 9)
            if m is None:
                return L
            q = m.start() - 8
            if valid_at(q):
                return q
            p = max(q, p) + 1

    def corrupted(at: int) -> int:
        nxt = resync(at)
        rej.add("file", "corrupted record")
        state["skipped"] += nxt - at
        return nxt

    ofs = 0
    implausible = 0
    next_report = 1 << 20
    while True:
        if progress is not None and ofs >= next_report:
            progress(ofs / L)
            next_report = ofs + (1 << 20)
        if ofs + 8 + 8 > L:
            if ofs < L:
                rej.add("file", "truncated record")
            break
        mk = data[ofs + 8]
        if mk == 0xFD:
            if ofs + 18 > L:
                rej.add("file", "truncated record")
                break
            flen = data[ofs + 9] + 12 + (13 if data[ofs + 10] & 1 else 0)
            mid = data[ofs + 15] | data[ofs + 16] << 8 | data[ofs + 17] << 16
            src = data[ofs + 13]
        elif mk == 0xFE:
            flen = data[ofs + 9] + 8
            mid = data[ofs + 13]
            src = data[ofs + 11]
        else:
            ofs = corrupted(ofs)
            continue
        end = ofs + 8 + flen
        if end > L:
            rej.add("file", "truncated record")
            break
        if mid not in WANTED:
            # not needed: check its CRC (cheap) or, for an unknown id, that the next record
            # starts where this one ends; else it is corruption
            mt = known.get(mid)
            if mt is not None:
                c_end = end - 2 - (13 if mk == 0xFD and data[ofs + 10] & 1 else 0)
                buf = data[ofs + 9:c_end]
                buf.append(mt.crc_extra)
                ok = c_end >= ofs + 9 and crc(buf).crc == (data[c_end] | data[c_end + 1] << 8)
            else:
                ok = end + 9 > L or data[end + 8] in (0xFD, 0xFE)
            ofs = end if ok else corrupted(ofs)
            continue
        try:
            msg = decode(data[ofs + 8:end])
        except Exception:
            ofs = corrupted(ofs)
            continue
        t = ts_at(data, ofs)[0]
        ofs = end
        last = state["last"]
        if last is not None and abs(t - last) > DAY_US:
            implausible += 1
            if implausible < 100:  # after 100 in a row the new clock is believed
                rej.add("file", "record stamp jumps by more than a day")
                continue
        implausible = 0
        state["last"] = t
        yield ScannedMessage(t, src, mid, msg)
    if state["skipped"]:
        rej.add("file", "bytes skipped (resynchronising)", state["skipped"])
    if progress is not None:
        progress(1.0)
