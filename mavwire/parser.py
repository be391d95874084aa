"""The datagram parser reset both ends use: a MAVLink packet never spans two UDP datagrams,
so the bytes of an incomplete packet a datagram leaves in a pymavlink parser are discarded
before the next datagram instead of swallowing its packets."""
from __future__ import annotations

from pymavlink.dialects.v20 import common as _mavlink

__all__ = ["reset_parser"]


def reset_parser(mav) -> int:
    """Discard the bytes a pymavlink parser holds (an incomplete packet), so that the next
    input starts afresh; returns how many there were. For datagram links, where a packet
    never spans two datagrams (the bridge's :class:`mavbridge.link.Link` and the simulated
    vehicle's :class:`sim.vehicle.link.Link`)."""
    n = mav.buf_len()
    mav.buf, mav.buf_index, mav.have_prefix_error = bytearray(), 0, False
    mav.expected_length = _mavlink.HEADER_LEN_V1 + 2
    return n
