"""CAN for HIL and ESCs: python-can buses and the DroneCAN framing of motor commands.

Framing: DroneCAN ``uavcan.equipment.esc.RawCommand`` (data type id 1030), the message every
DroneCAN ESC (and PX4's and ArduPilot's DroneCAN ESC outputs) understands: ``int14 cmd[<=20]``,
one value per ESC index in [-8192, 8191], 8191 = full throttle, 0 = stop, negative = reverse
(never sent here). The bytes are made and checked by the ``dronecan`` package's message
serialisation and ``dronecan.transport.Transfer.to_frames()`` / ``from_frames()``; the frames
travel as plain python-can messages. dronecan's ``Node`` is not used (on a python-can driver it
hangs in 1.0.27: it calls ``flush_tx_buffer()`` after each send, which python-can rejects).

On the wire (29-bit extended CAN id, classic CAN, 8 data bytes at most per frame)::

    CAN id   = priority << 24 | 1030 << 8 | source node id      (service bit 7 = 0)
    payload  = cmd[0..n-1] as int14, bit-packed (tail array optimisation: no length field)
    tail     = start of transfer 0x80 | end 0x40 | toggle 0x20 | transfer id (5 bits)

Four motors are 56 bits = 7 bytes + the tail byte: one frame per command. Five or more span
several frames, which then carry a CRC-16 of the transfer (data type signature seeded), checked
on reassembly. Motor order: ``cmd[i]`` is ESC index i; send the mixer's forces in the order
your ESC indices are configured (docs/hil.md: thesis rotor order, or
``gs_core.mixer.QUAD_X_ORDER`` for PX4/ArduPilot numbering).

Buses (:func:`open_bus`, a spec string):

``virtual[:CHANNEL]``
    python-can's in-process bus (tests in one process).
``udp_multicast[:GROUP[:PORT]]``
    Between processes on one machine without CAN hardware: :class:`LoopbackMulticastBus`, IPv4
    multicast kept on the loopback interface (default group 239.74.163.2, port 43113: python-can's
    defaults, and its msgpack datagram format, so stock python-can ``udp_multicast`` peers that
    reach the same group on lo interoperate). Stock python-can binds to every interface, joins
    the group on the interface of the default route and sends there with TTL 1, i.e. onto the
    LAN; this bus joins on lo only, sends with IP_MULTICAST_IF = 127.0.0.1 and TTL 0 (the
    kernel never transmits a TTL-0 multicast datagram on any wire, it only loops it back).
``socketcan:IFACE``
    A Linux SocketCAN interface (``can0``, ``vcan0``), e.g. a real CAN adapter to the ESCs.

Runtime dependencies: python-can, msgpack (udp_multicast), dronecan (the ``hil`` extra).
Importing ``dronecan`` imports pymavlink (its MAVLink CAN driver), so pymavlink picks its
MAVLink version then; :mod:`mavwire` (this module's package, imported first) selects MAVLink 2
and selects it again if ``dronecan`` was imported before it.
"""
from __future__ import annotations

import ipaddress
import math
import select
import socket
import time
from dataclasses import dataclass

import can
import dronecan
from dronecan.dsdl.common import crc16_from_bytes
from dronecan.transport import Frame, Transfer, TransferError

__all__ = [
    "RAW_COMMAND_DTID", "RAW_FULL", "DEFAULT_PRIORITY", "DEFAULT_GROUP", "DEFAULT_PORT",
    "open_bus", "socketcan_available", "LoopbackMulticastBus", "encode_raw_command",
    "send_motor_command", "MotorCommandSender", "MotorCommand", "MotorCommandReader",
]

_RAW = dronecan.uavcan.equipment.esc.RawCommand
#: DroneCAN data type id of uavcan.equipment.esc.RawCommand
RAW_COMMAND_DTID = int(_RAW.default_dtid)
_RAW_CRC = int(_RAW.base_crc)
#: RawCommand value of full throttle
RAW_FULL = 8191
#: CAN priority of motor commands (0 highest .. 31 lowest; libcanard's "high" = 8)
DEFAULT_PRIORITY = 8
DEFAULT_GROUP = "239.74.163.2"
DEFAULT_PORT = 43113
_MAX_MOTORS = 20


# -- buses ---------------------------------------------------------------------------------

class LoopbackMulticastBus(can.BusABC):
    """A python-can bus between processes of one machine over IPv4 multicast on lo only.

    Wire-compatible with python-can's ``udp_multicast`` (msgpack of the message's fields), but
    every socket is pinned to the loopback interface: the receiving socket is bound to
    (group, port) and joins the group on 127.0.0.1 only; the sending socket has
    IP_MULTICAST_IF = 127.0.0.1, IP_MULTICAST_TTL = ``ttl`` (0: never on a wire) and
    IP_MULTICAST_LOOP on. A bus does not receive its own messages (filtered by the sending
    socket's address).

    Parameters
    ----------
    channel : str
        IPv4 multicast group (224.0.0.0/4). IPv6 is refused (it did not work on loopback here).
    port : int
    ttl : int
        0 (default) or 1.
    fd : bool
        Allow CAN FD frames (default: classic CAN only, as DroneCAN ESCs use).
    """

    def __init__(self, channel: str = DEFAULT_GROUP, port: int = DEFAULT_PORT, ttl: int = 0,
                 fd: bool = False, can_filters=None, **kwargs) -> None:
        from can.interfaces.udp_multicast.utils import is_msgpack_installed

        is_msgpack_installed()
        try:
            group = ipaddress.ip_address(channel)
        except ValueError:
            raise ValueError(f"udp_multicast: {channel!r} is not an IP address") from None
        if group.version != 4 or not group.is_multicast:
            raise ValueError(f"udp_multicast: {channel!r} is not an IPv4 multicast group "
                             "(224.0.0.0/4); IPv6 is not supported on loopback")
        if isinstance(port, bool) or not isinstance(port, int) or not 0 < port < 65536:
            raise ValueError(f"udp_multicast: port must be 1..65535, got {port!r}")
        if ttl not in (0, 1):
            raise ValueError(f"udp_multicast: ttl must be 0 or 1 (loopback only), got {ttl!r}")
        self.group, self.port, self.ttl = str(group), port, ttl
        self.fd = bool(fd)
        self.channel_info = f"udp_multicast {self.group}:{port} on lo (ttl {ttl})"
        lo = socket.inet_aton("127.0.0.1")
        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if hasattr(socket, "SO_REUSEPORT"):
                rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            rx.bind((self.group, port))  # only datagrams addressed to the group
            if hasattr(socket, "IP_MULTICAST_ALL"):  # Linux: only groups this socket joined
                rx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_ALL, 0)
            rx.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                          socket.inet_aton(self.group) + lo)
            tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, lo)
            tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, ttl)
            tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            tx.bind(("127.0.0.1", 0))
            if tx.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, 4) != lo:
                raise OSError("IP_MULTICAST_IF did not stick to 127.0.0.1")
        except OSError as e:
            rx.close()
            tx.close()
            raise can.CanInitializationError(
                f"udp_multicast: cannot set up {self.group}:{port} on loopback: {e}") from e
        self._rx, self._tx = rx, tx
        self._own = tx.getsockname()
        self._can_protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20
        super().__init__(channel=self.group, can_filters=can_filters, **kwargs)

    def socket_options(self) -> dict:
        """What the kernel says about our sockets (for tests and ``gsq hil --report``)."""
        tx, rx = self._tx, self._rx
        return {
            "multicast_if": socket.inet_ntoa(tx.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, 4)),
            "ttl": tx.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL),
            "loop": tx.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP),
            "tx_address": tx.getsockname(),
            "rx_address": rx.getsockname(),
        }

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        from can.interfaces.udp_multicast.utils import pack_message

        if msg.is_fd and not self.fd:
            raise can.CanOperationError("cannot send a CAN FD frame on a classic CAN bus")
        try:
            self._tx.sendto(pack_message(msg), (self.group, self.port))
        except OSError as e:
            raise can.CanOperationError(f"udp_multicast: send failed: {e}") from e

    def _recv_internal(self, timeout: float | None):
        from can.interfaces.udp_multicast.utils import unpack_message

        try:
            ready, _, _ = select.select([self._rx], [], [], timeout)
        except OSError as e:
            raise can.CanOperationError(f"udp_multicast: select failed: {e}") from e
        if not ready:
            return None, False
        data, src = self._rx.recvfrom(4096)
        if src == self._own:
            return None, False  # our own datagram, looped back
        try:
            msg = unpack_message(data, replace={"timestamp": time.time()}, check=True)
        except Exception:  # not a python-can datagram: drop it
            return None, False
        if msg.is_fd and not self.fd:
            return None, False
        return msg, False

    def fileno(self) -> int:
        return self._rx.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        for s in (self._rx, self._tx):
            try:
                s.close()
            except OSError:  # pragma: no cover
                pass


def socketcan_available(channel: str = "vcan0") -> tuple[bool, str]:
    """(True, "") if a SocketCAN raw socket can be bound to ``channel``, else (False, reason)."""
    if not hasattr(socket, "AF_CAN") or not hasattr(socket, "CAN_RAW"):
        return False, "this Python/OS has no AF_CAN sockets (SocketCAN is Linux only)"
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as e:
        return False, f"the kernel refuses CAN_RAW sockets ({e.strerror}; module can-raw missing?)"
    try:
        s.bind((channel,))
    except OSError as e:
        return False, (f"no SocketCAN interface {channel!r} ({e.strerror}); create one with "
                       f"'ip link add dev {channel} type vcan && ip link set up {channel}' "
                       "where the kernel has vcan")
    finally:
        s.close()
    return True, ""


def open_bus(spec: str, *, receive_own_messages: bool = False) -> can.BusABC:
    """Open a python-can bus from a spec string (module docstring).

    Examples: ``virtual``, ``virtual:hil``, ``udp_multicast``, ``udp_multicast:239.74.163.2:43113``,
    ``socketcan:vcan0``.

    Raises
    ------
    ValueError
        An unknown or malformed spec, or an interface that is not there (with the reason).
    """
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"CAN bus spec must be a non-empty string, got {spec!r}")
    kind, _, rest = spec.partition(":")
    if kind == "virtual":
        return can.Bus(interface="virtual", channel=rest or "gsq",
                       receive_own_messages=receive_own_messages)
    if kind == "udp_multicast":
        if receive_own_messages:
            raise ValueError("udp_multicast: receive_own_messages is not supported")
        group, _, port = rest.partition(":")
        try:
            port_n = int(port) if port else DEFAULT_PORT
        except ValueError:
            raise ValueError(f"CAN bus spec {spec!r}: port {port!r} is not a number") from None
        try:
            return LoopbackMulticastBus(group or DEFAULT_GROUP, port_n)
        except can.CanInitializationError as e:
            raise ValueError(str(e)) from None
    if kind == "socketcan":
        if not rest:
            raise ValueError("CAN bus spec 'socketcan' needs an interface, e.g. socketcan:can0")
        ok, why = socketcan_available(rest)
        if not ok:
            raise ValueError(f"socketcan:{rest}: {why}")
        return can.Bus(interface="socketcan", channel=rest,
                       receive_own_messages=receive_own_messages)
    raise ValueError(f"unknown CAN bus spec {spec!r}: use virtual[:CHANNEL], "
                     "udp_multicast[:GROUP[:PORT]] or socketcan:IFACE")


# -- sending -------------------------------------------------------------------------------

def _raw_values(throttles) -> list[int]:
    try:
        vals = [float(v) for v in throttles]
    except (TypeError, ValueError):
        raise ValueError(f"throttles must be a sequence of numbers, got {throttles!r}") from None
    if not 1 <= len(vals) <= _MAX_MOTORS:
        raise ValueError(f"RawCommand carries 1..{_MAX_MOTORS} motors, got {len(vals)}")
    if not all(map(math.isfinite, vals)):
        raise ValueError(f"throttles must be finite, got {vals}")
    return [int(round(min(max(v, 0.0), 1.0) * RAW_FULL)) for v in vals]


def _check_ids(node_id: int, transfer_id: int, priority: int) -> None:
    for name, v, lo, hi in (("node_id", node_id, 1, 127), ("transfer_id", transfer_id, 0, 31),
                            ("priority", priority, 0, 31)):
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise ValueError(f"{name} must be an integer {lo}..{hi}, got {v!r}")


def encode_raw_command(throttles, node_id: int, transfer_id: int,
                       priority: int = DEFAULT_PRIORITY) -> list[can.Message]:
    """The CAN frames of one RawCommand: throttles in [0, 1] (clipped) -> cmd = round(t 8191).

    Raises
    ------
    ValueError
        Non-finite throttles, more than 20 motors, or ids out of range.
    """
    cmd = _raw_values(throttles)
    _check_ids(node_id, transfer_id, priority)
    tr = Transfer(transfer_id=transfer_id, source_node_id=node_id, payload=_RAW(cmd=cmd),
                  transfer_priority=priority)
    return [can.Message(arbitration_id=f.message_id, data=bytes(f.bytes), is_extended_id=True,
                        is_fd=False) for f in tr.to_frames()]


def send_motor_command(bus: can.BusABC, throttles, node_id: int, transfer_id: int, *,
                       priority: int = DEFAULT_PRIORITY,
                       timeout: float | None = 0.01) -> list[can.Message]:
    """Encode and send one RawCommand on ``bus``; returns the frames sent."""
    frames = encode_raw_command(throttles, node_id, transfer_id, priority)
    for m in frames:
        bus.send(m, timeout=timeout)
    return frames


class MotorCommandSender:
    """Sends RawCommands from one node with a transfer id that counts modulo 32."""

    def __init__(self, bus: can.BusABC, node_id: int = 10, priority: int = DEFAULT_PRIORITY) -> None:
        _check_ids(node_id, 0, priority)
        self.bus, self.node_id, self.priority = bus, node_id, priority
        self.transfer_id = 0
        self.sent = 0

    def send(self, throttles) -> list[can.Message]:
        frames = send_motor_command(self.bus, throttles, self.node_id, self.transfer_id,
                                    priority=self.priority)
        self.transfer_id = (self.transfer_id + 1) & 31
        self.sent += 1
        return frames

    def stop(self, n_motors: int = 4) -> list[can.Message]:
        """Command every motor to zero (disarmed)."""
        return self.send([0.0] * n_motors)


# -- receiving -----------------------------------------------------------------------------

@dataclass(frozen=True)
class MotorCommand:
    """One complete RawCommand as received.

    Attributes
    ----------
    raw : tuple of int
        cmd values, -8192..8191.
    source_node_id, transfer_id, priority : int
    t_rx : float
        The reader's clock (``time.monotonic`` by default) when the last frame was taken in.
    t_bus : float
        The bus' timestamp of the last frame (python-can: ``time.time()`` based).
    """

    raw: tuple[int, ...]
    source_node_id: int
    transfer_id: int
    priority: int
    t_rx: float
    t_bus: float

    @property
    def throttles(self) -> tuple[float, ...]:
        """raw / 8191, negative (reverse) values as 0."""
        return tuple(max(v, 0) / RAW_FULL for v in self.raw)


class _Partial:
    __slots__ = ("frames", "toggle", "tid", "t0")

    def __init__(self, frame: Frame, tid: int, t0: float) -> None:
        self.frames = [frame]
        self.toggle = 0x20
        self.tid = tid
        self.t0 = t0


class MotorCommandReader:
    """Reassembles RawCommand transfers from CAN frames; keeps the last complete one.

    Counters (``counters``): ``frames`` taken in; ``ignored`` (other data types, services,
    anonymous frames, other source nodes); ``malformed`` (standard id, remote/error frame, no
    data, CAN FD, bad tail bits, an undecodable payload); ``partial`` (a transfer abandoned:
    a continuation frame without a start, a wrong toggle or transfer id, a new start before
    the end, or frames spread over more than ``transfer_timeout``); ``crc`` (multi-frame CRC
    mismatch); ``stale`` (a transfer id equal to the last accepted one, or more than 16
    behind it, within ``tid_timeout`` of it: a duplicate or a late frame); ``ok``.

    Parameters
    ----------
    bus : can.BusABC, optional
        For :meth:`poll`.
    source_node_id : int, optional
        Accept only this sender (default: any).
    transfer_timeout : float
        Longest time a multi-frame transfer may take, s.
    tid_timeout : float
        Window of the duplicate / late check, s. Must be shorter than 16 command periods
        (default 0.1 s: fine up to 160 Hz) so that a genuine new command is never taken as old.
    clock : callable
        Monotonic clock for ``t_rx`` (injectable for tests).
    """

    COUNTERS = ("frames", "ignored", "malformed", "partial", "crc", "stale", "ok")

    def __init__(self, bus: can.BusABC | None = None, *, source_node_id: int | None = None,
                 transfer_timeout: float = 0.1, tid_timeout: float = 0.1,
                 clock=time.monotonic) -> None:
        self.bus = bus
        self.source_node_id = source_node_id
        self.transfer_timeout = float(transfer_timeout)
        self.tid_timeout = float(tid_timeout)
        self.clock = clock
        self.counters = dict.fromkeys(self.COUNTERS, 0)
        self.last: MotorCommand | None = None
        self._partial: dict[int, _Partial] = {}
        self._accepted: dict[int, tuple[int, float]] = {}  # source -> (tid, t)

    def _bad(self, what: str) -> None:
        self.counters[what] += 1

    def feed(self, msg: can.Message, t: float | None = None) -> MotorCommand | None:
        """Take in one frame; returns the command it completes, or None."""
        c = self.counters
        c["frames"] += 1
        t = self.clock() if t is None else t
        data = bytes(msg.data)
        if not msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or not data \
                or msg.is_fd or len(data) > 8:
            return self._bad("malformed")
        cid = msg.arbitration_id
        src = cid & 0x7F
        if cid & 0x80 or src == 0 or (cid >> 8) & 0xFFFF != RAW_COMMAND_DTID:
            return self._bad("ignored")  # a service, an anonymous message or another type
        if self.source_node_id is not None and src != self.source_node_id:
            return self._bad("ignored")
        tail = data[-1]
        sot, eot, toggle, tid = tail & 0x80, tail & 0x40, tail & 0x20, tail & 0x1F
        frame = Frame(message_id=cid, data=data, ts_monotonic=t)
        part = self._partial.get(cid)
        if part is not None and t - part.t0 > self.transfer_timeout:
            del self._partial[cid]
            part = None
            self._bad("partial")
        if sot:
            if toggle:
                return self._bad("malformed")
            if part is not None:
                self._bad("partial")  # a new start abandons the transfer in progress
                del self._partial[cid]
            if not eot:
                self._partial[cid] = _Partial(frame, tid, t)
                return None
            frames = [frame]
        else:
            if part is None:
                return self._bad("partial")  # a continuation without its start
            if tid != part.tid or toggle != part.toggle:
                del self._partial[cid]
                return self._bad("partial")
            part.frames.append(frame)
            part.toggle ^= 0x20
            if not eot:
                return None
            del self._partial[cid]
            frames = part.frames
        return self._complete(frames, src, tid, (cid >> 24) & 0x1F, t, msg.timestamp)

    def _complete(self, frames: list, src: int, tid: int, prio: int, t: float,
                  t_bus: float) -> MotorCommand | None:
        if len(frames) > 1:
            payload = b"".join(bytes(f.bytes[:-1]) for f in frames)
            if len(payload) < 3:
                return self._bad("malformed")
            if crc16_from_bytes(payload[2:], initial=_RAW_CRC) != payload[0] | payload[1] << 8:
                return self._bad("crc")
        try:
            tr = Transfer()
            tr.from_frames(frames)
            raw = tuple(int(v) for v in tr.payload.cmd)
        except (TransferError, ValueError, IndexError, KeyError, TypeError, AttributeError):
            return self._bad("malformed")
        if not raw:
            return self._bad("malformed")
        prev = self._accepted.get(src)
        if prev is not None and t - prev[1] < self.tid_timeout:
            d = (tid - prev[0]) & 31
            if d == 0 or d > 16:
                return self._bad("stale")
        self._accepted[src] = (tid, t)
        self.counters["ok"] += 1
        cmd = MotorCommand(raw=raw, source_node_id=src, transfer_id=tid, priority=prio, t_rx=t,
                           t_bus=float(t_bus))
        self.last = cmd
        return cmd

    def poll(self, timeout: float = 0.0, max_frames: int = 1000) -> MotorCommand | None:
        """Read the frames waiting on the bus (waiting up to ``timeout`` s for the first);
        returns the newest command completed during this call, or None."""
        if self.bus is None:
            raise ValueError("MotorCommandReader.poll needs a bus")
        newest = None
        wait = timeout
        for _ in range(max_frames):
            msg = self.bus.recv(timeout=wait)
            if msg is None:
                break
            wait = 0.0
            cmd = self.feed(msg)
            if cmd is not None:
                newest = cmd
        return newest
