"""Fault injection on a MAVLink UDP link, on 127.0.0.1 only: a man-in-the-middle proxy between
the bridge and the vehicle, an observer that watches the vehicle's own telemetry, and a junk
flooder. Used by the fault-injection suite (``tools.fault_probes``: the tests and
``gsq bench --only faults``).

Every thread here is bounded in time (``max_s``) and ends on ``close()``; every socket is bound
to 127.0.0.1.

:class:`FaultProxy`
    The bridge sends to ``proxy.port`` (``gsq fly --connect udpout:127.0.0.1:PORT``); the proxy
    relays to the vehicle's ``udpin`` port and back. Each datagram is split into its MAVLink
    packets (a lockstep vehicle bundles one tick's messages into one datagram); each packet
    from the vehicle goes through ``to_bridge(pkt, msg)`` and each packet from the bridge
    through ``to_vehicle(pkt, msg)``, which return the bytes to forward (``pkt`` unchanged, a
    rewritten packet from :func:`repack`, or ``None`` to drop it). What is left of a datagram
    travels as one datagram again. The proxy counts what it dropped and rewrote and records
    the tilt of every setpoint it forwarded to the vehicle; it remembers the vehicle's last
    height, armed flag and landed state as the vehicle sent them, when the vehicle first showed
    its LAND mode and how many setpoints the bridge sent after that, and the longest pause
    between the bridge's HEARTBEATs.
:class:`Observer`
    A ground station on the vehicle's ``--gcs`` endpoint (system 250): the vehicle's own view
    of itself (HEARTBEAT armed flag and mode, EXTENDED_SYS_STATE landed state, the largest
    height, tilt and near-ground descent speed it reported).
:class:`JunkFlood`
    Random datagrams (and 0xFD / 0xFE-led fragments) at a given rate to a UDP port.
"""
from __future__ import annotations

import math
import random
import select
import socket
import threading
import time

import mavwire  # noqa: F401  (selects MAVLink 2)

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from mavbridge.handover import mode_command  # noqa: E402
from mavwire.parser import reset_parser  # noqa: E402

__all__ = ["split_packets", "repack", "tilt_deg", "FaultProxy", "Observer", "JunkFlood"]

LOOPBACK = "127.0.0.1"
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED


def split_packets(data: bytes) -> list[bytes]:
    """The MAVLink 1 / 2 packets of one datagram, by their headers' lengths (no CRC check; a
    truncated tail or bytes that are not a packet start come back as one last chunk)."""
    out, i, n = [], 0, len(data)
    while i < n:
        b = data[i]
        if b == 0xFD and i + 10 <= n:
            size = 12 + data[i + 1] + (13 if data[i + 2] & _SIGNED else 0)
        elif b == 0xFE and i + 6 <= n:
            size = 8 + data[i + 1]
        else:
            out.append(data[i:])
            break
        out.append(data[i:i + size])
        i += size
    return out


def repack(msg) -> bytes:
    """``msg`` (a pymavlink message, fields possibly changed) encoded again with its own source
    ids and sequence number, MAVLink 2, with a correct CRC (unsigned)."""
    enc = mavlink.MAVLink(None, msg.get_srcSystem(), msg.get_srcComponent())
    enc.seq = msg.get_seq()
    return bytes(msg.pack(enc))


def tilt_deg(q) -> float:
    """Tilt of the attitude quaternion q = (w, x, y, z) (angle of the body z axis from the
    vertical), deg."""
    w, x, y, z = (float(v) for v in q)
    n = w * w + x * x + y * y + z * z
    if not n > 0:
        return float("nan")
    c = 1.0 - 2.0 * (x * x + y * y) / n
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def _parser():
    p = mavlink.MAVLink(None, 0, 0)
    p.robust_parsing = True
    return p


def _decode(parser, pkt: bytes):
    """The message of one packet, or None (not a valid packet)."""
    try:
        msgs = parser.parse_buffer(pkt) or []
    except Exception:
        msgs = []
    reset_parser(parser)
    for m in msgs:
        if m.get_type() != "BAD_DATA":
            return m
    return None


class FaultProxy:
    """A UDP relay bridge <-> vehicle that injects faults (module docstring).

    Parameters
    ----------
    vehicle_port : int
        The vehicle's ``udpin`` port on 127.0.0.1.
    to_bridge, to_vehicle : callable ``(pkt: bytes, msg | None) -> bytes | None``, optional
        Per packet, vehicle -> bridge and bridge -> vehicle (default: forward unchanged).
        Called on the proxy's thread.
    max_s : float
        The relay thread ends after this long at the latest.
    """

    def __init__(self, vehicle_port: int, *, to_bridge=None, to_vehicle=None,
                 max_s: float = 300.0) -> None:
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind((LOOPBACK, 0))
        self.back.bind((LOOPBACK, 0))
        self.front.setblocking(False)
        self.back.setblocking(False)
        self.port = self.front.getsockname()[1]
        self.vehicle = (LOOPBACK, vehicle_port)
        self.client = None            # the bridge's address, once it sent something
        self.to_bridge = to_bridge
        self.to_vehicle = to_vehicle
        self.max_s = float(max_s)
        self.counts = {"to_bridge": 0, "to_vehicle": 0, "dropped": 0, "rewritten": 0}
        self.setpoints = 0
        self.max_sp_tilt_deg = 0.0    # largest tilt of a setpoint forwarded to the vehicle
        self.max_sp_thrust = 0.0
        self.min_sp_thrust_airborne = math.inf  # least thrust forwarded while armed above 0.5 m
        self.altitude = 0.0           # the vehicle's last reported height (-z NED), m
        self.armed: bool | None = None  # the vehicle's last HEARTBEAT (before any hook)
        self.landed_state = None      # its last EXTENDED_SYS_STATE
        self.land_mode_at: float | None = None  # when its HEARTBEAT first showed its LAND mode
        self.setpoints_after_land = 0  # setpoints the bridge sent after that
        self.bridge_hb_max_gap = 0.0  # longest pause between the bridge's HEARTBEATs, s
        self._bridge_hb_last: float | None = None
        self._pin, self._pout = _parser(), _parser()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fault-proxy", daemon=True)
        self._thread.start()

    def _relay(self, data: bytes, parser, hook, from_vehicle: bool) -> bytes:
        kept = []
        for pkt in split_packets(data):
            msg = _decode(parser, pkt)
            if msg is not None and from_vehicle:
                self._watch_vehicle(msg)  # as the vehicle sent it
            out = pkt if hook is None else hook(pkt, msg)
            if out is None:
                self.counts["dropped"] += 1
                continue
            if out is not pkt:
                self.counts["rewritten"] += 1
                msg = _decode(parser, out)
            if msg is not None and not from_vehicle:
                self._watch_bridge(msg)  # as the vehicle receives it
            kept.append(out)
        return b"".join(kept)

    def _watch_vehicle(self, msg) -> None:
        t = msg.get_type()
        if t == "LOCAL_POSITION_NED" and math.isfinite(msg.z):
            self.altitude = -msg.z
        elif t == "HEARTBEAT" and msg.type not in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER):
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            land = mode_command(msg.autopilot, "land")
            if self.land_mode_at is None and land is not None \
                    and (msg.custom_mode & land[2]) == (land[1] & land[2]):
                self.land_mode_at = time.monotonic()
        elif t == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state

    def _watch_bridge(self, msg) -> None:
        t = msg.get_type()
        if t == "SET_ATTITUDE_TARGET":
            self._sp(msg)
        elif t == "HEARTBEAT":
            now = time.monotonic()
            if self._bridge_hb_last is not None:
                self.bridge_hb_max_gap = max(self.bridge_hb_max_gap, now - self._bridge_hb_last)
            self._bridge_hb_last = now

    def _sp(self, msg) -> None:
        self.setpoints += 1
        if self.land_mode_at is not None:
            self.setpoints_after_land += 1
        t = tilt_deg(msg.q)
        if math.isfinite(t):
            self.max_sp_tilt_deg = max(self.max_sp_tilt_deg, t)
        if math.isfinite(msg.thrust):
            self.max_sp_thrust = max(self.max_sp_thrust, msg.thrust)
            if self.armed and self.altitude > 0.5:
                self.min_sp_thrust_airborne = min(self.min_sp_thrust_airborne, msg.thrust)

    def _run(self) -> None:
        t_end = time.monotonic() + self.max_s
        while not self._stop.is_set() and time.monotonic() < t_end:
            try:
                r, _, _ = select.select([self.front, self.back], [], [], 0.05)
            except (OSError, ValueError):
                return
            for s in r:
                for _ in range(256):  # drain, bounded
                    try:
                        data, addr = s.recvfrom(65535)
                    except (BlockingIOError, OSError):
                        break
                    if s is self.front:
                        self.client = addr
                        self.counts["to_vehicle"] += 1
                        out = self._relay(data, self._pout, self.to_vehicle, False)
                        if out:
                            self._send(self.back, out, self.vehicle)
                    elif self.client is not None:
                        self.counts["to_bridge"] += 1
                        out = self._relay(data, self._pin, self.to_bridge, True)
                        if out:
                            self._send(self.front, out, self.client)

    @staticmethod
    def _send(sock, data, addr) -> None:
        try:
            sock.sendto(data, addr)
        except OSError:  # a peer gone (ICMP unreachable): keep relaying
            pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.front.close()
        self.back.close()


class Observer:
    """The vehicle's own view, from its ``--gcs`` endpoint (module docstring).

    Attributes (updated by the thread): ``armed`` (last HEARTBEAT; None before the first),
    ``ever_armed``, ``mode`` (custom_mode), ``landed_state`` (last EXTENDED_SYS_STATE),
    ``max_height`` (m above the first reported position), ``max_tilt_deg`` (ATTITUDE),
    ``max_descent_low`` (largest descent speed reported below 1 m height after having been
    above it, m/s: the touchdown speed), ``last_rx`` (monotonic time of the last message).
    """

    def __init__(self, gcs_port: int, *, sysid: int = 250, max_s: float = 300.0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LOOPBACK, 0))
        self.addr = (LOOPBACK, gcs_port)
        self.enc = mavlink.MAVLink(None, sysid, 190)
        self.max_s = float(max_s)
        self.armed: bool | None = None
        self.ever_armed = False
        self.mode = None
        self.landed_state = None
        self.z0: float | None = None
        self.height = 0.0
        self.max_height = 0.0
        self.max_tilt_deg = 0.0
        self.max_descent_low = 0.0
        self._was_high = False
        self.last_rx = -math.inf
        self.messages = 0
        self._parser = _parser()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="observer", daemon=True)
        self._thread.start()

    def _heartbeat(self) -> None:
        hb = self.enc.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        pkt = hb.pack(self.enc)
        try:
            self.sock.sendto(bytes(pkt), self.addr)
        except OSError:
            pass

    #: streams requested on the GCS link (an ArduPilot vehicle sends only HEARTBEAT unasked)
    STREAMS = {mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0, mavlink.MAVLINK_MSG_ID_ATTITUDE: 50.0,
               mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0}

    def _request_streams(self) -> None:
        for mid, hz in self.STREAMS.items():
            cmd = self.enc.command_long_encode(0, 0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                               mid, 1e6 / hz, 0, 0, 0, 0, 0)
            try:
                self.sock.sendto(bytes(cmd.pack(self.enc)), self.addr)
            except OSError:
                pass

    def _run(self) -> None:
        t_end = time.monotonic() + self.max_s
        next_hb = 0.0
        requests = 0
        while not self._stop.is_set() and time.monotonic() < t_end:
            now = time.monotonic()
            if now >= next_hb:
                self._heartbeat()
                if self.z0 is None and requests < 20:  # until the position stream comes
                    self._request_streams()
                    requests += 1
                next_hb = now + 0.5
            try:
                r, _, _ = select.select([self.sock], [], [], 0.05)
            except (OSError, ValueError):
                return
            if not r:
                continue
            try:
                data = self.sock.recv(65535)
            except OSError:
                continue
            for pkt in split_packets(data):
                msg = _decode(self._parser, pkt)
                if msg is not None and msg.get_srcSystem() != 250:
                    self._take(msg)

    def _take(self, msg) -> None:
        self.last_rx = time.monotonic()
        self.messages += 1
        t = msg.get_type()
        if t == "HEARTBEAT" and msg.type not in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER):
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.ever_armed |= self.armed
            self.mode = msg.custom_mode
        elif t == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
        elif t == "LOCAL_POSITION_NED" and math.isfinite(msg.z):
            if self.z0 is None:
                self.z0 = msg.z
            self.height = h = self.z0 - msg.z
            self.max_height = max(self.max_height, h)
            if h > 1.0:
                self._was_high = True
            elif self._was_high and math.isfinite(msg.vz):
                self.max_descent_low = max(self.max_descent_low, msg.vz)  # NED: down positive
        elif t == "ATTITUDE":
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(msg.roll) * math.cos(msg.pitch)))))
            if math.isfinite(tilt):
                self.max_tilt_deg = max(self.max_tilt_deg, tilt)

    @property
    def on_ground(self) -> bool:
        return self.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND

    def wait_safe(self, timeout: float) -> bool:
        """Wait (at most ``timeout`` s) until the vehicle reports itself disarmed and on the
        ground; returns whether it did."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if self.armed is False and self.on_ground:
                return True
            time.sleep(0.05)
        return self.armed is False and self.on_ground

    def summary(self) -> dict:
        return {"armed": self.armed, "ever_armed": self.ever_armed, "landed_state": self.landed_state,
                "max_height_m": round(self.max_height, 2), "max_tilt_deg": round(self.max_tilt_deg, 1),
                "touchdown_mps": round(self.max_descent_low, 2), "messages": self.messages}

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


class JunkFlood:
    """``rate`` junk datagrams/s to 127.0.0.1:``port`` for ``duration`` s (module docstring);
    ``sent`` counts them."""

    def __init__(self, port: int, *, rate: float = 10_000.0, duration: float = 3.0, seed: int = 1) -> None:
        rnd = random.Random(seed)
        self.pool = []
        for k in range(512):
            n = rnd.randint(1, 300)
            body = bytes(rnd.getrandbits(8) for _ in range(n))
            lead = (b"\xfd", b"\xfe", b"")[k % 3]
            self.pool.append(lead + body)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = (LOOPBACK, port)
        self.rate, self.duration = float(rate), float(duration)
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="junk-flood", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        t0 = time.monotonic()
        pool, n = self.pool, len(self.pool)
        while not self._stop.is_set():
            el = time.monotonic() - t0
            if el >= self.duration:
                break
            due = int(el * self.rate)
            while self.sent < due:
                try:
                    self.sock.sendto(pool[self.sent % n], self.addr)
                except OSError:
                    pass
                self.sent += 1
            time.sleep(0.002)

    def join(self, timeout: float) -> None:
        self._thread.join(timeout)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()
