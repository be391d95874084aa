"""MAVLink 2 message signing for the bridge and the simulated vehicle (pymavlink).

Keys
----
A key file holds either 64 hexadecimal characters (the 32-byte secret key itself) or anything
else, which is treated as a passphrase and hashed with SHA-256 exactly like MAVProxy's
``signing setup PASSPHRASE`` (so a vehicle and a MAVProxy session configured with the same
passphrase interoperate). Surrounding whitespace is ignored. An empty or unreadable file is a
``ValueError``.

Set-up
------
:func:`setup_signing` configures a pymavlink ``MAVLink`` object (or a ``mavutil`` connection,
whose ``.mav`` is used): secret key, outgoing link id, whether outgoing frames are signed, the
initial timestamp (10 us units since 2015-01-01, pymavlink's convention), and which unsigned
messages are still accepted (``allow_unsigned``: None = none, True = all, an iterable of
message ids or names, or a callable ``(mav, msg_id) -> bool`` as pymavlink's
``allow_unsigned_callback``). Note that pymavlink also calls that callback for frames whose
signature *failed*, so whatever it allows unsigned it also allows wrongly signed.

Rejected frames come out of the parser as ``BAD_DATA`` with reason ``"Invalid signature"``;
``mav.signing`` counts signed frames that failed (``badsig_count``) and, only when an
``allow_unsigned`` rule is set, the frames it let through or refused (``unsigned_count``,
``reject_count``).

The timestamp guard
-------------------
pymavlink's ``MAVLink.check_signature`` (``pymavlink/dialects/v20/*.py``, 2.4.50) looks up the
stream ``(link_id, srcSystem, srcComponent)`` and **stores the packet's timestamp for it before
comparing the signature**. One forged frame with the right header and a timestamp far in the
future, whatever its signature bytes, therefore raises the stream's last timestamp, and every
genuine frame after it fails the "timestamp must increase" test: a single unauthenticated
packet blocks a legitimate sender (docs/design.md §Conventions, "Signing").

:func:`guard_signature_check` replaces the method on one ``MAVLink`` instance with
:func:`checked_signature`, which verifies the HMAC (SHA-256 of key + frame, first 6 bytes)
first and touches ``stream_timestamps`` and ``signing.timestamp`` only for authentic frames,
with pymavlink's own acceptance rules otherwise unchanged (replays and streams more than one
minute behind are still refused). This is the order the MAVLink C library uses.
:func:`setup_signing` installs it; parsers that share a signing state (:func:`share_signing`)
get it too.
"""
from __future__ import annotations

import hashlib
import re
import struct
import time
import types
from collections.abc import Callable, Iterable
from pathlib import Path

__all__ = ["load_key", "key_from_passphrase", "setup_signing", "guard_signature_check",
           "checked_signature", "share_signing", "signing_timestamp", "EPOCH_2015"]

#: start of MAVLink signing time, Unix seconds (2015-01-01T00:00:00Z)
EPOCH_2015 = 1420070400
_HEX64 = re.compile(r"^[0-9a-fA-F]{64}$")
_TS = struct.Struct("<IH")


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key MAVProxy derives from a passphrase: SHA-256 of its UTF-8 bytes."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_key(path: str | Path) -> bytes:
    """Read a signing key file (64 hex characters, else a passphrase); 32 bytes.

    Raises
    ------
    ValueError
        The file is missing, unreadable, not text, or empty.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(f"signing key file not found: {p}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"cannot read signing key file {p}: {e}") from None
    text = text.strip()
    if not text:
        raise ValueError(f"signing key file {p} is empty")
    if _HEX64.match(text):
        return bytes.fromhex(text)
    return key_from_passphrase(text)


def signing_timestamp(t: float | None = None) -> int:
    """A MAVLink signing timestamp (10 us units since 2015-01-01) for Unix time ``t``."""
    now = time.time() if t is None else t
    return int(max(now - EPOCH_2015, 0.0) * 100_000)


def _mav(obj):
    """The pymavlink ``MAVLink`` object of a connection or the object itself."""
    m = getattr(obj, "mav", None)
    return m if m is not None and hasattr(m, "signing") else obj


def checked_signature(self, msgbuf, srcSystem: int, srcComponent: int) -> bool:
    """Drop-in for ``MAVLink.check_signature`` that authenticates before it updates any
    timestamp state (module docstring)."""
    signing = self.signing
    key = signing.secret_key
    if key is None:
        return False
    h = hashlib.sha256()
    h.update(key)
    h.update(msgbuf[:-6])
    if h.digest()[:6] != bytes(msgbuf[-6:]):
        return False  # forged or corrupted: no state changes
    tlow, thigh = _TS.unpack(bytes(msgbuf[-12:-6]))
    timestamp = tlow + (thigh << 32)
    link_id = msgbuf[-13]
    stream_key = (link_id, srcSystem, srcComponent)
    last = signing.stream_timestamps.get(stream_key)
    if last is not None:
        if timestamp <= last:
            return False  # replay
    elif timestamp + 6000 * 1000 < signing.timestamp:
        return False      # a new stream more than a minute behind us
    signing.stream_timestamps[stream_key] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return True


def guard_signature_check(mav) -> None:
    """Install :func:`checked_signature` on one pymavlink ``MAVLink`` (or connection)."""
    m = _mav(mav)
    m.check_signature = types.MethodType(checked_signature, m)


def _allow_callback(allow_unsigned) -> Callable | None:
    if allow_unsigned is None or allow_unsigned is False:
        return None
    if allow_unsigned is True:
        return lambda mav, msg_id: True
    if callable(allow_unsigned):
        return allow_unsigned
    if isinstance(allow_unsigned, (str, bytes)) or not isinstance(allow_unsigned, Iterable):
        raise ValueError("allow_unsigned must be None, True, a callable or an iterable of "
                         f"message ids or names, got {allow_unsigned!r}")
    ids = set()
    for a in allow_unsigned:
        if isinstance(a, int):
            ids.add(a)
        elif isinstance(a, str):
            from pymavlink.dialects.v20 import common
            mid = getattr(common, f"MAVLINK_MSG_ID_{a.upper()}", None)
            if mid is None:
                raise ValueError(f"allow_unsigned: unknown message {a!r}")
            ids.add(mid)
        else:
            raise ValueError(f"allow_unsigned: {a!r} is neither a message id nor a name")
    frozen = frozenset(ids)
    return lambda mav, msg_id: msg_id in frozen


def setup_signing(mav, key: bytes, *, link_id: int = 0, sign_outgoing: bool = True,
                  allow_unsigned=None, initial_timestamp: int | None = None):
    """Enable MAVLink 2 signing on ``mav`` with the timestamp guard (module docstring).

    Parameters
    ----------
    mav
        A pymavlink ``MAVLink`` object or a ``mavutil`` connection.
    key : bytes
        32-byte secret key (:func:`load_key`).
    link_id : int
        Link id (0..255) stamped into outgoing signatures.
    sign_outgoing : bool
        Sign what this side sends.
    allow_unsigned
        Which unsigned messages are accepted (None: none).
    initial_timestamp : int, optional
        Starting timestamp (default: now).

    Returns
    -------
    The ``MAVLinkSigning`` state (``mav.signing``).
    """
    if not isinstance(key, (bytes, bytearray)) or len(key) != 32:
        raise ValueError("signing key must be 32 bytes")
    if not 0 <= int(link_id) <= 255:
        raise ValueError(f"link_id must be 0..255, got {link_id!r}")
    m = _mav(mav)
    s = m.signing
    s.secret_key = bytes(key)
    s.sign_outgoing = bool(sign_outgoing)
    s.allow_unsigned_callback = _allow_callback(allow_unsigned)
    s.link_id = int(link_id)
    s.timestamp = signing_timestamp() if initial_timestamp is None else int(initial_timestamp)
    guard_signature_check(m)
    return s


def share_signing(parser, mav) -> None:
    """Make ``parser`` (another ``MAVLink`` object, e.g. one per UDP peer) use the signing
    state of ``mav``, guard included."""
    p = _mav(parser)
    p.signing = _mav(mav).signing
    guard_signature_check(p)
