"""The MAVLink connection of the bridge: pymavlink for every byte.

One :class:`Link` owns the pymavlink connection and does the I/O the rest of the bridge needs:
our own HEARTBEAT (an onboard controller), locking onto the vehicle (the user's ids or the
first autopilot heard) and dropping everything from other systems, non-blocking receive with
counters for malformed input, commands with COMMAND_ACK tracking, SET_MESSAGE_INTERVAL,
SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED and STATUSTEXT, optional MAVLink 2 signing
and a tlog of both directions.
"""
from __future__ import annotations

import math
import select
import time
from collections import Counter
from dataclasses import dataclass

from pymavlink import mavutil

from mavwire.modes import NOT_VEHICLE_TYPES
from mavwire.parser import reset_parser
from mavwire.tlog import TlogWriter

from .setpoint import AttitudeSetpoint

__all__ = ["Link", "Received", "mavlink", "POLL_BUDGET_S"]

mavlink = mavutil.mavlink

#: longest a poll parses what is waiting, s: under a flood the control loop (10 ms period)
#: still ticks; normally a poll takes microseconds
POLL_BUDGET_S = 0.003
#: setpoint messages: another source sending them to our vehicle is a second controller
_SETPOINTS = {"SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"}


@dataclass
class Received:
    """One accepted message and its arrival time on the monotonic clock (s)."""

    msg: object
    t_mono: float


class Link:
    """A MAVLink connection to one vehicle.

    Parameters
    ----------
    connect : str
        pymavlink connection string.
    source_system, source_component : int
        Our ids.
    target_system, target_component : int
        The vehicle's ids; 0 locks onto the first autopilot heard.
    signing_key : bytes, optional
        32-byte MAVLink 2 signing key: our messages are signed and unsigned or badly signed
        incoming messages are rejected (counted as ``bad_signature``).
    tlog : str, optional
        Write every packet sent and every complete, parsed packet received to this ``.tlog``
        (junk, packets with a bad CRC or signature and message ids outside the common dialect,
        whose CRC cannot be checked, are counted, not logged).
    """

    def __init__(self, connect: str, *, source_system: int = 1, source_component: int = 191,
                 target_system: int = 0, target_component: int = 0, signing_key: bytes | None = None,
                 tlog: str | None = None) -> None:
        try:
            self.conn = mavutil.mavlink_connection(connect, source_system=source_system,
                                                   source_component=source_component,
                                                   dialect="common", autoreconnect=False)
        except Exception as e:  # bad device, port in use, unresolvable host
            raise ValueError(f"cannot open MAVLink connection {connect!r}: {e}") from None
        self.connect = connect
        self.mav = self.conn.mav
        self.mav.robust_parsing = True
        self.target_system = target_system
        self.target_component = target_component
        self.locked = False
        self.stats: Counter = Counter()
        self.acks: dict[int, int] = {}
        self._last_hb = -math.inf
        self.tlog = TlogWriter(tlog) if tlog else None
        if self.tlog is not None:
            self.mav.set_send_callback(self._log_out)
        self.signing = signing_key is not None
        if signing_key is not None:
            from mavwire.signing import setup_signing

            setup_signing(self.mav, signing_key, link_id=0, sign_outgoing=True, allow_unsigned=False)

    # -- output ------------------------------------------------------------------
    def _log_out(self, msg) -> None:
        self.tlog.write(msg.get_msgbuf())

    def heartbeat(self, now: float, period: float = 1.0, *, force: bool = False) -> None:
        """Send our HEARTBEAT (an onboard controller) when ``period`` has passed."""
        if force or now - self._last_hb >= period:
            self._last_hb = now
            self.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                                    0, 0, mavlink.MAV_STATE_ACTIVE)
            self.stats["tx_heartbeat"] += 1

    def command_long(self, command: int, *params: float) -> None:
        """Send COMMAND_LONG to the vehicle (missing params are 0); the ACK lands in ``acks``."""
        p = list(params) + [0.0] * (7 - len(params))
        self.acks.pop(command, None)
        self.mav.command_long_send(self.target_system, self.target_component, command, 0, *p)
        self.stats["tx_command"] += 1

    def set_message_interval(self, msg_id: int, hz: float) -> None:
        self.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def send_setpoint(self, sp: AttitudeSetpoint, time_boot_ms: int) -> None:
        self.mav.set_attitude_target_send(int(time_boot_ms) & 0xFFFFFFFF, self.target_system,
                                          self.target_component, sp.type_mask, list(sp.q),
                                          *sp.body_rates, sp.thrust)
        self.stats["tx_setpoint"] += 1

    def send_position_target(self, pt, time_boot_ms: int) -> None:
        """SET_POSITION_TARGET_LOCAL_NED from a :class:`mavbridge.position_target.PositionTarget`."""
        self.mav.set_position_target_local_ned_send(
            int(time_boot_ms) & 0xFFFFFFFF, self.target_system, self.target_component,
            mavlink.MAV_FRAME_LOCAL_NED, pt.type_mask, *pt.pos, *pt.vel, *pt.acc, pt.yaw, pt.yaw_rate)
        self.stats["tx_position_target"] += 1

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> None:
        self.mav.statustext_send(severity, text.encode()[:50])
        self.stats["tx_statustext"] += 1

    # -- input -------------------------------------------------------------------
    def wait_readable(self, timeout: float) -> None:
        """Block until the connection has data or ``timeout`` s passed (sockets only)."""
        fd = getattr(self.conn, "port", None)
        fileno = getattr(fd, "fileno", None)
        if fileno is None or timeout <= 0:
            if timeout > 0:
                time.sleep(min(timeout, 0.001))
            return
        try:
            select.select([fd], [], [], timeout)
        except (OSError, ValueError):
            time.sleep(min(timeout, 0.001))

    def _messages(self, limit: int, budget: float = math.inf):
        """Yield (message, arrival time) for what is waiting now, for at most ``budget`` s (the
        datagram or message under way is finished).

        On UDP every datagram is parsed on its own: a MAVLink packet never spans datagrams,
        so the bytes of an incomplete packet left by one datagram (junk, a truncated packet)
        are dropped (``rx_truncated``) instead of swallowing the packets of the next datagram,
        and a datagram without a complete packet does not end the poll while real ones are
        still queued (at most ``limit`` datagrams). Other transports: pymavlink's
        ``recv_msg`` (at most ``limit`` messages).
        """
        conn = self.conn
        datagrams = isinstance(conn, mavutil.mavudp)
        t_end = time.monotonic() + budget
        for _ in range(limit):
            try:
                if not datagrams:
                    msg = conn.recv_msg()
                    if msg is None:
                        return
                    t = time.monotonic()
                    yield msg, t
                    if t >= t_end:
                        return
                    continue
                data = conn.recv()
            except (ConnectionError, OSError) as e:  # e.g. ICMP port unreachable on udpout
                self.stats["rx_socket_error"] += 1
                self.last_socket_error = str(e)
                return
            if not data:
                return
            t = time.monotonic()
            if conn.first_byte:
                conn.auto_mavlink_version(data)
            mav = conn.mav
            msgs = mav.parse_buffer(data) or []
            if reset_parser(mav):
                self.stats["rx_truncated"] += 1
            for msg in msgs:
                conn.post_message(msg)
                yield msg, t
            if t >= t_end:
                return

    def poll(self, limit: int = 1000, budget: float = POLL_BUDGET_S) -> list[Received]:
        """Every message waiting now (at most ``limit`` datagrams or messages, and for at most
        ``budget`` s: a flood of datagrams that the process cannot parse as fast as they come
        must not stop the control loop; what is left waits in the socket for the next poll, or
        the kernel drops it), filtered to the vehicle."""
        out = []
        for msg, t in self._messages(limit, budget):
            typ = msg.get_type()
            if typ == "BAD_DATA":  # junk, bad CRC or signature: never into the tlog, whose
                # reader would lose its framing on it and drop the good records after it
                reason = str(getattr(msg, "reason", ""))
                self.stats["rx_bad_signature" if "signature" in reason.lower() else "rx_bad_data"] += 1
                continue
            if typ.startswith("UNKNOWN_"):  # an id outside the dialect: pymavlink cannot
                # check its CRC (no CRC_EXTRA), so it is as likely junk as a packet
                self.stats["rx_unknown_id"] += 1
                continue
            if self.tlog is not None:  # a complete packet whose CRC checked (any system id)
                buf = msg.get_msgbuf()
                if buf:
                    self.tlog.write(bytes(buf))
            if not self._accept(msg):
                continue
            self.stats["rx_ok"] += 1
            if typ == "COMMAND_ACK":
                self.acks[int(msg.command)] = int(msg.result)
            out.append(Received(msg, t))
        return out

    def _accept(self, msg) -> bool:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if not self.locked:
            if msg.get_type() != "HEARTBEAT" or msg.type in NOT_VEHICLE_TYPES \
                    or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                self.stats["rx_before_lock"] += 1
                return False
            if self.target_system and sysid != self.target_system:
                self.stats["rx_other_system"] += 1
                return False
            if self.target_component and compid != self.target_component:
                self.stats["rx_other_component"] += 1
                return False
            self.target_system, self.target_component = sysid, compid
            self.locked = True
            return True
        if sysid != self.target_system or compid != self.target_component:
            self.stats["rx_other_system"] += 1
            if msg.get_type() in _SETPOINTS and getattr(msg, "target_system", None) == self.target_system:
                self.stats["rx_foreign_setpoint"] += 1  # another controller commands our vehicle
            return False
        tgt = getattr(msg, "target_system", None)
        if tgt not in (None, 0, self.mav.srcSystem):
            self.stats["rx_not_for_us"] += 1
            return False
        return True

    def close(self) -> None:
        try:
            self.conn.close()
        finally:
            if self.tlog is not None:
                self.tlog.close()
