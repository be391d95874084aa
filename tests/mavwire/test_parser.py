"""mavwire.parser.reset_parser on real pymavlink bytes: the leftover of a truncated packet is
dropped, so the next datagram's packet parses."""
from __future__ import annotations

from pymavlink.dialects.v20 import common as M

from mavwire.parser import reset_parser


def _heartbeat() -> bytes:
    return M.MAVLink(None, 1, 1).heartbeat_encode(2, 12, 0, 0, 4).pack(M.MAVLink(None, 1, 1))


def test_a_truncated_packet_no_longer_swallows_the_next_one():
    whole = _heartbeat()
    p = M.MAVLink(None, 255, 190)
    p.robust_parsing = True
    assert p.parse_buffer(whole[:7]) in (None, [])     # a datagram with a cut packet
    assert reset_parser(p) == 7
    assert reset_parser(p) == 0                        # nothing left
    got = p.parse_buffer(whole) or []                  # the next datagram
    assert [m.get_type() for m in got] == ["HEARTBEAT"]


def test_without_the_reset_the_leftover_eats_the_next_packet():
    """The control: pymavlink's own parser, not reset, loses the next datagram's packet."""
    whole = _heartbeat()
    p = M.MAVLink(None, 255, 190)
    p.robust_parsing = True
    p.parse_buffer(whole[:7])
    got = p.parse_buffer(whole) or []
    assert [m.get_type() for m in got] != ["HEARTBEAT"]
