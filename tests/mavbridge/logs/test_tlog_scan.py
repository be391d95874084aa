"""The hand-written tlog scanner (mavbridge.logs.tlog_scan) against pymavlink's own tlog reader
(``mavutil.mavlink_connection``), the oracle, on every shared .tlog: the same messages of the
types the readers use, in the same order, with the same record stamps, source systems and bytes.
"""
from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from mavbridge.logs.samples import Rejects
from mavbridge.logs.tlog_scan import WANTED, scan_tlog

#: ../shared/logs from the repository root (the shared_logs fixture skips when it is absent)
SHARED_LOGS = Path(__file__).resolve().parents[3].parent / "shared" / "logs"
TLOGS = sorted(p.name for p in SHARED_LOGS.glob("*.tlog")) if SHARED_LOGS.is_dir() else []


def _pymavlink(path) -> list:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    try:
        out = []
        types = list(WANTED.values())
        for _ in range(10_000_000):  # bounded: the shared logs hold < 20 000 such messages each
            m = conn.recv_match(type=types)
            if m is None:
                return out
            out.append(m)
        raise AssertionError("pymavlink never reached the end of the log")
    finally:
        conn.close()


def test_every_shared_tlog_is_checked(shared_logs):
    assert len(TLOGS) >= 6, TLOGS  # the glob found the shared logs (not an empty parametrisation)


@pytest.mark.parametrize("name", TLOGS)
def test_scanner_matches_pymavlink(shared_logs, name):
    path = shared_logs / name
    rej = Rejects()
    ours = list(scan_tlog(bytearray(path.read_bytes()), rej, None))
    theirs = _pymavlink(path)
    assert Counter(WANTED[m.msgid] for m in ours) == Counter(m.get_type() for m in theirs)
    assert len(ours) == len(theirs) > 0
    for a, b in zip(ours, theirs):
        assert a.msg.get_type() == b.get_type()
        # pymavlink's stamp is the record's us stamp as float seconds
        assert abs(a.t_us - b._timestamp * 1e6) <= 1.0, (name, a.msg.get_type())
        assert a.src == b.get_srcSystem()
        assert bytes(a.msg.get_msgbuf()) == bytes(b.get_msgbuf())
    assert rej.as_dict() == {}  # the shared logs are undamaged: nothing skipped
