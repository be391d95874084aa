"""The smallest controller: answer each position sample with a fixed setpoint, after ``--delay``.

A pymavlink client for ``gsq vehicle`` (which sends to it: ``--connect udpout:127.0.0.1:PORT``)
that arms the vehicle on the ground (PX4 personality, Hold mode: no take-off) and, for
``--duration`` s, answers every datagram carrying a LOCAL_POSITION_NED with one pre-encoded
SET_ATTITUDE_TARGET (level, idle thrust), ``--delay`` s after reading it; then disarms.

- With ``--delay 0`` it is the floor of the vehicle's wire-latency figure: the kernel, both
  wake-ups and the vehicle's own reading, with no controller in between (the message id is
  read from the MAVLink 2 header; nothing is parsed on the answer path).
- With ``--delay 0.02`` the vehicle must report at least 20 ms (tests/sim/vehicle/test_wire_latency.py).

Prints one JSON line (answered, armed, disarmed). Every wait is bounded. The vehicle stays on
the ground: its plant is not integrated there, so this floor is a little lower than in flight.
"""
from __future__ import annotations

import argparse
import json
import select
import socket
import sys
import time

import mavwire  # noqa: F401  (selects MAVLink 2)

__all__ = ["main"]

_LOCAL_POSITION_NED = 32


def _msg_ids(data: bytes):
    """Message ids of the MAVLink 2 packets in one datagram (header only; v1 packets too)."""
    i, n = 0, len(data)
    while i + 8 <= n:
        if data[i] == 0xFD:
            plen, flags = data[i + 1], data[i + 2]
            if i + 10 > n:
                return
            yield data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            i += 12 + plen + (13 if flags & 1 else 0)
        elif data[i] == 0xFE:
            plen = data[i + 1]
            yield data[i + 5]
            i += 8 + plen
        else:
            return


def main(argv=None) -> int:
    from pymavlink.dialects.v20 import common as mavlink

    p = argparse.ArgumentParser(prog="python -m tools.wire_echo", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--port", type=int, required=True, help="listen on udp 127.0.0.1:PORT")
    p.add_argument("--delay", type=float, default=0.0, help="answer this long after reading, s")
    p.add_argument("--duration", type=float, default=5.0,
                   help="answer for this long while armed, s (default 5; under PX4's 10 s "
                        "pre-flight disarm)")
    p.add_argument("--timeout", type=float, default=15.0, help="connect and arm within, s")
    args = p.parse_args(argv)
    out = {"answered": 0, "armed": False, "disarmed": False}

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", args.port))
    sock.setblocking(False)
    mav = mavlink.MAVLink(None, 255, 190)
    mav.robust_parsing = True
    peer = None

    def send(msg):
        sock.sendto(msg.pack(mav), peer)
        mav.seq = (mav.seq + 1) % 256

    def recv(timeout):
        """(datagram, messages) or (None, [])."""
        nonlocal peer
        r, _, _ = select.select([sock], [], [], max(timeout, 0.0))
        if not r:
            return None, []
        try:
            data, addr = sock.recvfrom(65535)
        except BlockingIOError:
            return None, []
        peer = addr
        return data, mav.parse_buffer(data) or []

    setpoint = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0],
                                                           0.0, 0.0, 0.0, 0.0)
    t_end = time.monotonic() + args.timeout
    armed = False
    next_cmd = 0.0
    while time.monotonic() < t_end and not armed:
        _, msgs = recv(0.05)
        for m in msgs:
            if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if peer is not None and time.monotonic() >= next_cmd and not armed:
            next_cmd = time.monotonic() + 0.5
            send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
            send(setpoint)
            send(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    out["armed"] = armed
    if armed:
        buf = setpoint.pack(mav)   # one pre-encoded answer (same sequence number: harmless)
        t_stop = time.monotonic() + args.duration
        next_hb = 0.0
        while time.monotonic() < t_stop:
            r, _, _ = select.select([sock], [], [], 0.05)
            if not r:
                continue
            try:
                data, peer = sock.recvfrom(65535)
            except BlockingIOError:
                continue
            if _LOCAL_POSITION_NED in _msg_ids(data):
                if args.delay > 0:
                    time.sleep(args.delay)
                sock.sendto(buf, peer)
                out["answered"] += 1
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 1.0
                send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        t_end = time.monotonic() + 5.0
        next_cmd = 0.0
        while time.monotonic() < t_end and not out["disarmed"]:
            if time.monotonic() >= next_cmd:
                next_cmd = time.monotonic() + 0.5
                send(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0))
            _, msgs = recv(0.05)
            for m in msgs:
                if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                    out["disarmed"] = not (m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    sock.close()
    print(json.dumps(out), flush=True)
    return 0 if armed and out["disarmed"] else 1


if __name__ == "__main__":
    sys.exit(main())
