"""Telemetry logs in the standard ``.tlog`` format (QGroundControl, MAVProxy, pymavlink).

A tlog is a sequence of records: an 8-byte big-endian timestamp in microseconds since the Unix
epoch, followed by one raw MAVLink packet. pymavlink's ``mavlink_connection(path)`` and
``mavlogdump.py`` read it. pymavlink's UDP connections do not log incoming packets themselves, so
whoever writes a tlog writes both directions explicitly (docs/design.md §Conventions).
"""
from __future__ import annotations

import struct
import time
from pathlib import Path

__all__ = ["TlogWriter", "RECORD_STAMP"]

#: the tlog record stamp: microseconds since the Unix epoch, 8 bytes big-endian
RECORD_STAMP = struct.Struct(">Q")
_TS = RECORD_STAMP


class TlogWriter:
    """Append MAVLink packets with timestamps to a ``.tlog`` file.

    Parameters
    ----------
    path : str or Path
        File to create (truncated if it exists).
    clock : callable, optional
        Returns the time in seconds since the epoch; default ``time.time``. A simulated clock
        makes logs reproducible.
    """

    def __init__(self, path: str | Path, clock=time.time) -> None:
        self.path = Path(path)
        self._fh = self.path.open("wb")
        self._clock = clock
        self.records = 0

    def write(self, packet: bytes, t: float | None = None) -> None:
        """Write one packet (its raw bytes, e.g. ``msg.get_msgbuf()``) stamped ``t`` (s, epoch)."""
        if self._fh is None:
            raise ValueError(f"tlog {self.path} is closed")
        stamp = int(round((self._clock() if t is None else t) * 1e6))
        self._fh.write(_TS.pack(stamp) + bytes(packet))
        self.records += 1

    def flush(self) -> None:
        if self._fh is not None:
            self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
