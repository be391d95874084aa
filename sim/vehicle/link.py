"""One MAVLink endpoint of the vehicle: open, receive and classify, send, log.

The connection is opened with ``pymavlink.mavutil.mavlink_connection`` (any string it
supports: ``udpin:``, ``udpout:``, ``tcpin:``, ``tcp:``, serial devices). Encoding and parsing
use ``pymavlink.dialects.v20.common`` directly (MAVLink 2 out; MAVLink 1 and 2 in), not the
connection's own parser, so that:

- UDP server (``udpin:``): each peer address gets its own parser, a peer is added to the send
  list only after it sent a *valid* frame (CRC and, with signing, signature), and a datagram's
  leftover partial frame is discarded (``truncated``) instead of corrupting the next datagram.
  Telemetry goes to every peer heard from in the last ``PEER_TIMEOUT`` s (at most
  ``MAX_PEERS``), so a flood of junk from another port never steals the stream.
- ``udpout:``: one fixed destination (e.g. MAVSDK listening on ``udpin://127.0.0.1:14540``).
- stream links (TCP, serial): one parser, bytes polled each loop.

With ``bundle=False`` every packet is its own UDP datagram, as pymavlink sends them (simple
relays and tools assume it; the default in real time). With ``bundle=True`` (the default in
lockstep, config ``bundle_datagrams``) :meth:`Link.send` queues and :meth:`Link.flush` sends
what is queued as one datagram (at most ``MTU`` bytes; PX4 bundles too); the server flushes
so that the state messages of one instant travel together and every other message alone.
MAVLink parsers read any number of packets per datagram.

Faults (:class:`~sim.vehicle.faults.Faults`) apply here: incoming datagrams may be dropped,
outgoing packets dropped or delayed. The tlog (:class:`mavwire.tlog.TlogWriter`) records
both directions: every valid incoming frame when it is parsed and every outgoing frame when it
is put on the wire (after loss and latency), stamped with the wall clock; like MAVProxy, the
low 2 bits of the microsecond stamp are the link number (0 main, 1 gcs).
"""
from __future__ import annotations

import collections
import errno
import socket
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from mavwire import signing as msigning
from mavwire.parser import reset_parser

from .faults import Faults
from .stats import Stats

__all__ = ["Link", "PEER_TIMEOUT", "MAX_PEERS"]

PEER_TIMEOUT = 10.0
MAX_PEERS = 8
#: outgoing packets are bundled into datagrams of at most this many bytes (as PX4 does)
MTU = 1400
_MAX_DATAGRAMS = 256   # per poll: bounded work per loop iteration
_IFLAG_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED


def _new_parser(sysid: int, compid: int):
    p = mavlink.MAVLink(None, sysid, compid)
    p.robust_parsing = True
    return p


_reset = reset_parser  # discard a parser's buffered bytes; returns how many there were


def _check_udp_port_free(name: str, url: str) -> None:
    """pymavlink binds ``udpin:`` with SO_REUSEADDR, so a second vehicle on the same port would
    silently share it; refuse a port that is already bound instead."""
    if not url.startswith("udpin:"):
        return
    try:
        host, port = url[len("udpin:"):].rsplit(":", 1)
        port = int(port)
    except ValueError:
        return  # pymavlink reports the malformed string
    if port == 0:
        return
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((host, port))
    except OSError as e:
        if e.errno == errno.EADDRINUSE:
            raise ValueError(f"{name} endpoint {url}: UDP port {port} is already in use") from None
    finally:
        probe.close()


def classify_bad_data(msg) -> str:
    """Rejection reason of a pymavlink BAD_DATA."""
    reason = str(getattr(msg, "reason", ""))
    if "signature" in reason:
        data = bytes(msg.data)
        signed = len(data) > 2 and data[0] == mavlink.PROTOCOL_MARKER_V2 and data[2] & _IFLAG_SIGNED
        return "bad_signature" if signed else "unsigned"
    if "CRC" in reason:
        return "bad_crc"
    return "garbage"


class Link:
    """A vehicle endpoint (module docstring).

    Parameters
    ----------
    name : str
        ``"main"`` or ``"gcs"`` (for messages).
    url : str
        pymavlink connection string.
    sysid, compid : int
        Our identity.
    faults : Faults
    stats : Stats
    tlog : TlogWriter or None
    key : bytes or None
        Signing key: sign outgoing frames, accept only correctly signed ones.
    link_id : int
        Signing link id of our outgoing frames.
    """

    def __init__(self, name: str, url: str, sysid: int, compid: int, *, faults: Faults,
                 stats: Stats, tlog=None, key: bytes | None = None, link_id: int = 0,
                 index: int = 0, bundle: bool = False) -> None:
        self.name = name
        self.index = index & 3
        self.url = url
        self.stats = stats
        self.faults = faults
        self.tlog = tlog
        self.sysid, self.compid = sysid, compid
        _check_udp_port_free(name, url)
        try:
            self.conn = mavutil.mavlink_connection(url, source_system=sysid,
                                                   source_component=compid, autoreconnect=True)
        except OSError as e:
            raise ValueError(f"cannot open {name} endpoint {url!r}: {e}") from None
        except Exception as e:  # pymavlink raises assorted errors for bad strings
            raise ValueError(f"cannot open {name} endpoint {url!r}: {e}") from None
        self.mav = _new_parser(sysid, compid)   # encoder (seq, outgoing signing)
        self.key = key
        if key is not None:
            msigning.setup_signing(self.mav, key, link_id=link_id, sign_outgoing=True,
                                   allow_unsigned=None)
        c = self.conn
        self.udp = isinstance(c, mavutil.mavudp)
        self.udp_server = self.udp and c.udp_server
        self.peers: collections.OrderedDict = collections.OrderedDict()  # addr -> last valid
        self._parsers: collections.OrderedDict = collections.OrderedDict()
        self._stream_parser = self._parser_for(None)
        self._queue: collections.deque = collections.deque()
        self._out = bytearray()
        self.bundle = bool(bundle)
        self.bound = self._bound_address()

    # -- identity ----------------------------------------------------------------
    def _bound_address(self) -> str:
        c = self.conn
        try:
            if self.udp:
                if self.udp_server:
                    h, p = c.port.getsockname()[:2]
                    return f"udpin:{h}:{p}"
                h, p = c.destination_addr[:2]
                return f"udpout:{h}:{p}"
            listen = getattr(c, "listen", None)
            if listen is not None:
                h, p = listen.getsockname()[:2]
                return f"tcpin:{h}:{p}"
        except OSError:
            pass
        return self.url

    @property
    def port(self) -> int | None:
        """The bound UDP/TCP port (useful with port 0)."""
        try:
            return int(self.bound.rsplit(":", 1)[1])
        except (ValueError, IndexError):
            return None

    def fileno(self) -> int | None:
        c = self.conn
        if self.udp:
            return c.port.fileno()
        fd = getattr(c, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def _parser_for(self, addr):
        p = self._parsers.get(addr)
        if p is None:
            p = _new_parser(self.sysid, self.compid)
            if self.key is not None:
                msigning.share_signing(p, self.mav)
            self._parsers[addr] = p
            while len(self._parsers) > MAX_PEERS * 4:
                self._parsers.popitem(last=False)
        else:
            self._parsers.move_to_end(addr)
        return p

    # -- receive -----------------------------------------------------------------
    def poll(self, now: float) -> list:
        """Read what is waiting (bounded) and return the valid messages. Rejections are
        counted in ``stats``."""
        out: list = []
        if self.udp:
            sock = self.conn.port
            for _ in range(_MAX_DATAGRAMS):
                try:
                    data, addr = sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError as e:
                    if e.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED, errno.EINVAL):
                        break
                    raise
                if self.faults.drop_in():
                    self.stats.lost_in += 1
                    continue
                self._parse(self._parser_for(addr), data, addr, now, out, datagram=True)
        else:
            for _ in range(_MAX_DATAGRAMS):
                try:
                    data = self.conn.recv(4096)
                except OSError:
                    data = b""
                if not data:
                    break
                if self.faults.drop_in():
                    self.stats.lost_in += 1
                    continue
                self._parse(self._stream_parser, data, None, now, out, datagram=False)
        return out

    def _parse(self, parser, data: bytes, addr, now: float, out: list, *, datagram: bool) -> None:
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # pymavlink must never take the vehicle down
            msgs = []
            _reset(parser)
            self.stats.reject("garbage")
        reasons = set()
        valid = False
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                reasons.add(classify_bad_data(m))
                continue
            if m.get_type().startswith("UNKNOWN_"):  # an id outside the dialect: its CRC cannot
                # be checked, so junk as likely as not; never logged, never makes a peer
                reasons.add("unknown_id")
                continue
            valid = True
            out.append(m)
            if self.tlog is not None:
                self.tlog.write(m.get_msgbuf(), self._stamp())
        if datagram and _reset(parser):
            reasons.add("truncated")
        for r in reasons:
            self.stats.reject(r)
        if valid and self.udp_server and addr is not None:
            self.peers[addr] = now
            self.peers.move_to_end(addr)
            while len(self.peers) > MAX_PEERS:
                self.peers.popitem(last=False)

    # -- send --------------------------------------------------------------------
    def send(self, msg, now: float, *, group: bool = False) -> None:
        """Pack ``msg`` with our identity (signed if a key is set) and send it, subject to
        loss and latency. ``group``: part of the bundle of one instant (sent by the next
        :meth:`flush` when bundling is on); everything else goes out in its own datagram."""
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        if self.faults.drop_out():
            self.stats.lost_out += 1
            return
        if self.faults.latency > 0.0:
            self._queue.append((now + self.faults.latency, buf, group))
            return
        self._add(buf, group)

    def _add(self, buf: bytes, group: bool) -> None:
        self.stats.tx += 1
        if self.tlog is not None:
            self.tlog.write(buf, self._stamp())
        if not (self.bundle and group):
            self.flush()          # keep the order
            self._write(buf)
            return
        if len(self._out) + len(buf) > MTU:
            self.flush()
        self._out += buf

    def flush(self) -> None:
        """Put the bundled packets on the wire (one datagram on UDP)."""
        if self._out:
            data = bytes(self._out)
            self._out.clear()
            self._write(data)

    def flush_due(self, now: float) -> None:
        """Send the delayed packets whose time has come."""
        q = self._queue
        while q and q[0][0] <= now:
            _, buf, group = q.popleft()
            self._add(buf, group)
        self.flush()

    def next_release(self) -> float | None:
        return self._queue[0][0] if self._queue else None

    def _write(self, buf: bytes) -> None:
        c = self.conn
        if self.udp_server:
            now = time.monotonic()
            for addr, seen in list(self.peers.items()):
                if now - seen > PEER_TIMEOUT:
                    del self.peers[addr]
                    continue
                try:
                    c.port.sendto(buf, addr)
                except OSError:
                    pass
        elif self.udp:
            try:
                c.port.sendto(buf, c.destination_addr)
            except OSError:
                pass
        else:
            try:
                c.write(buf)
            except OSError:
                pass

    def _stamp(self) -> float:
        """Wall-clock tlog time whose microsecond count carries the link number in its low
        2 bits, as MAVProxy writes it."""
        us = (int(time.time() * 1e6) & ~3) | self.index
        return us / 1e6

    def close(self) -> None:
        try:
            self.flush()
        except Exception:
            pass
        try:
            self.conn.close()
        except Exception:
            pass
