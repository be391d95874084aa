"""The bridge's Link over real UDP on 127.0.0.1 with real MAVLink bytes (pymavlink)."""
from __future__ import annotations

import random
import socket
import time

from pymavlink import mavutil

import mavwire  # noqa: F401  (MAVLink 2)
from mavbridge.link import Link, mavlink
from mavbridge.logs import read_log
from mavbridge.setpoint import AttitudeSetpoint


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _junk(rng: random.Random, vehicle_packet: bytes) -> bytes:
    """One junk datagram: random bytes, MAVLink start markers with plausible headers, a real
    packet with a flipped byte, or a real packet cut short."""
    kind = rng.randrange(4)
    if kind == 0:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
    if kind == 1:
        marker = rng.choice((b"\xfd", b"\xfe"))
        tail = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 40)))
        return marker + bytes([rng.randrange(256)]) + tail
    pkt = bytearray(vehicle_packet)
    if kind == 2:
        pkt[rng.randrange(1, len(pkt))] ^= 0xFF
        return bytes(pkt)
    return bytes(pkt[:rng.randrange(1, len(pkt))])


def _lock(link: Link, veh_sock: socket.socket, veh, port: int) -> None:
    """The vehicle's HEARTBEATs until the link locks onto it (bounded: 10 s)."""
    hb = veh.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                              mavlink.MAV_STATE_STANDBY).pack(veh)
    deadline = time.monotonic() + 10.0
    while not link.locked and time.monotonic() < deadline:
        veh_sock.sendto(hb, ("127.0.0.1", port))
        link.wait_readable(0.05)
        link.poll()
    assert link.locked


def test_junk_flood_leaves_every_sent_setpoint_readable_in_the_tlog(tmp_path):
    """Issue 13: about 10k junk datagrams/s made 94 of 1640 setpoints unreadable because junk
    bytes were written to the tlog before they were recognised as bad."""
    port = _free_port()
    path = tmp_path / "bridge.tlog"
    link = Link(f"udpin:127.0.0.1:{port}", tlog=str(path))
    veh_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    junk_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    veh = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    veh.robust_parsing = True
    rng = random.Random(13)
    n_setpoints, junk_per_setpoint = 400, 10
    sp = AttitudeSetpoint((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5, 0)  # level, 0.5 thrust
    try:
        _lock(link, veh_sock, veh, port)
        sent, got = 0, []
        deadline = time.monotonic() + 60.0
        for k in range(n_setpoints):
            if time.monotonic() > deadline:
                break
            pos = veh.local_position_ned_encode(1000 + 20 * k, 0.01 * k, 0, -1, 0, 0, 0).pack(veh)
            att = veh.attitude_encode(1000 + 20 * k, 0, 0, 0.1, 0, 0, 0).pack(veh)
            for _ in range(junk_per_setpoint):
                junk_sock.sendto(_junk(rng, pos), ("127.0.0.1", port))
            veh_sock.sendto(pos, ("127.0.0.1", port))
            veh_sock.sendto(att, ("127.0.0.1", port))
            link.wait_readable(0.01)
            got += [rx.msg.get_type() for rx in link.poll()]
            link.send_setpoint(sp, 1000 + 20 * k)
            sent += 1
        for _ in range(20):  # drain what is still queued (bounded)
            link.wait_readable(0.01)
            more = link.poll()
            got += [rx.msg.get_type() for rx in more]
            if not more:
                break
        assert sent == n_setpoints
        assert link.stats["rx_bad_data"] > n_setpoints  # the flood did arrive and was parsed
        assert link.stats["tx_setpoint"] == sent
        # and the flood did not starve the telemetry: each datagram is parsed on its own, so
        # junk never swallows the real packet after it (before: 44 of 400 positions arrived)
        assert got.count("LOCAL_POSITION_NED") == n_setpoints
        assert got.count("ATTITUDE") == n_setpoints
        assert link.stats["rx_truncated"] > 0
    finally:
        link.close()
        veh_sock.close()
        junk_sock.close()

    # pymavlink's own tlog reader
    conn = mavutil.mavlink_connection(str(path), dialect="common")
    counts: dict[str, int] = {}
    try:
        for _ in range(10 * (n_setpoints * (junk_per_setpoint + 4))):  # bounded
            m = conn.recv_match()
            if m is None:
                break
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    finally:
        conn.close()
    assert counts.get("SET_ATTITUDE_TARGET") == sent
    assert counts.get("BAD_DATA", 0) == 0
    # the project's reader
    log = read_log(path, targets="SET_ATTITUDE_TARGET")
    assert log.messages.get("SET_ATTITUDE_TARGET") == sent
    assert log.targets is not None and len(log.targets) == sent
    assert not log.rejected.get("file"), log.rejected



def test_a_poll_stops_at_its_time_budget_and_the_rest_waits_for_the_next():
    """Under a flood the process cannot parse as fast as datagrams come (junk-flood probe on a
    loaded machine: the loop stalled 2.7 s and the vehicle climbed on the last setpoint); a
    poll parses for at most its budget, the datagram under way finished, and the rest stays
    queued for the next poll."""
    port = _free_port()
    link = Link(f"udpin:127.0.0.1:{port}")
    veh_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    veh = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    try:
        _lock(link, veh_sock, veh, port)
        for _ in range(20):  # drain the HEARTBEATs still queued (bounded)
            link.wait_readable(0.05)
            if not link.poll(budget=float("inf")):
                break
        for k in range(50):
            veh_sock.sendto(veh.local_position_ned_encode(k, 0.01 * k, 0, -1, 0, 0, 0).pack(veh),
                            ("127.0.0.1", port))
        time.sleep(0.2)  # all 50 queued on loopback
        first = link.poll(budget=0.0)
        assert [rx.msg.time_boot_ms for rx in first] == [0]   # one datagram, then the budget
        rest = link.poll(budget=float("inf"))
        assert [rx.msg.time_boot_ms for rx in rest] == list(range(1, 50))
    finally:
        link.close()
        veh_sock.close()
