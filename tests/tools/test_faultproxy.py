"""tools.faultproxy: splitting datagrams into MAVLink packets, re-packing a changed message, and
the proxy relaying a bundled datagram over real UDP on 127.0.0.1 (real pymavlink bytes)."""
from __future__ import annotations

import math
import select
import socket
import time

import pytest

import mavwire  # noqa: F401  (selects MAVLink 2)

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from tools.faultproxy import FaultProxy, repack, split_packets, tilt_deg  # noqa: E402


def _enc(sysid=1, compid=1):
    return mavlink.MAVLink(None, sysid, compid)


def _parse(data: bytes):
    p = mavlink.MAVLink(None, 0, 0)
    p.robust_parsing = True
    return [m for m in (p.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]


def _tick(enc, k: int) -> list[bytes]:
    """One lockstep tick's messages, as the vehicle bundles them."""
    out = []
    for msg in (enc.local_position_ned_encode(10 * k, 1.0, 2.0, -3.0, 0.1, 0.0, 0.0),
                enc.attitude_encode(10 * k, 0.01, 0.02, 0.3, 0.0, 0.0, 0.0),
                enc.heartbeat_encode(2, 12, 1, 0, 4)):
        out.append(bytes(msg.pack(enc)))
        enc.seq = (enc.seq + 1) % 256
    return out


def test_split_packets_returns_each_packet_of_a_bundled_datagram():
    enc = _enc()
    pkts = _tick(enc, 1) + _tick(enc, 2)
    assert split_packets(b"".join(pkts)) == pkts
    # MAVLink 1 and a signed MAVLink 2 packet too
    v1 = bytes(enc.heartbeat_encode(2, 12, 1, 0, 4).pack(enc, force_mavlink1=True))
    signed = bytearray(pkts[0])
    signed[2] |= mavlink.MAVLINK_IFLAG_SIGNED
    signed = bytes(signed) + bytes(13)
    assert split_packets(v1 + signed + pkts[1]) == [v1, signed, pkts[1]]
    # junk and a truncated tail come back as one last chunk
    assert split_packets(pkts[0] + b"\x00junk") == [pkts[0], b"\x00junk"]
    assert split_packets(pkts[0] + pkts[1][:5]) == [pkts[0], pkts[1][:5]]


def test_repack_keeps_ids_and_sequence_with_a_valid_crc():
    enc = _enc(7, 3)
    enc.seq = 41
    raw = bytes(enc.local_position_ned_encode(1234, 1.0, 2.0, -3.0, 0.0, 0.0, 0.0).pack(enc))
    (msg,) = _parse(raw)
    msg.x += 1000.0
    out = repack(msg)
    (back,) = _parse(out)  # the CRC checked
    assert back.get_type() == "LOCAL_POSITION_NED"
    assert (back.get_srcSystem(), back.get_srcComponent(), back.get_seq()) == (7, 3, 41)
    assert back.x == pytest.approx(1001.0) and back.y == pytest.approx(2.0) and back.time_boot_ms == 1234


def test_tilt_of_a_quaternion():
    h = math.radians(10.0)
    assert tilt_deg([1, 0, 0, 0]) == pytest.approx(0.0)
    assert tilt_deg([math.cos(h), math.sin(h), 0, 0]) == pytest.approx(20.0)
    assert tilt_deg([math.cos(h), 0, 0, math.sin(h)]) == pytest.approx(0.0)  # yaw only
    assert math.isnan(tilt_deg([0, 0, 0, 0]))


@pytest.mark.integration
def test_proxy_drops_one_message_of_a_bundle_and_forwards_the_rest_as_one_datagram():
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    bridge = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    bridge.bind(("127.0.0.1", 0))
    seen = []

    def to_bridge(pkt, msg):
        seen.append(msg.get_type() if msg is not None else None)
        return None if msg is not None and msg.get_type() == "LOCAL_POSITION_NED" else pkt

    proxy = FaultProxy(vehicle.getsockname()[1], to_bridge=to_bridge, max_s=20)
    enc = _enc()
    try:
        bridge.sendto(bytes(_enc(1, 191).heartbeat_encode(18, 8, 0, 0, 4).pack(_enc(1, 191))),
                      ("127.0.0.1", proxy.port))
        vehicle.settimeout(5)
        _, proxy_back = vehicle.recvfrom(65535)  # the bridge's HEARTBEAT, relayed
        datagrams = []
        for k in range(1, 4):
            vehicle.sendto(b"".join(_tick(enc, k)), proxy_back)
            t_end = time.monotonic() + 5
            while len(datagrams) < k and time.monotonic() < t_end:
                r, _, _ = select.select([bridge], [], [], 0.1)
                if r:
                    datagrams.append(bridge.recv(65535))
    finally:
        proxy.close()
        vehicle.close()
        bridge.close()
    assert len(datagrams) == 3  # one datagram per tick, as sent
    for d in datagrams:
        assert [m.get_type() for m in _parse(d)] == ["ATTITUDE", "HEARTBEAT"]
    assert seen.count("LOCAL_POSITION_NED") == 3 and proxy.counts["dropped"] == 3
    assert proxy.altitude == pytest.approx(3.0) and proxy.armed is False
