"""mavwire.signing: key files, set-up, and the guard against forged future timestamps."""
from __future__ import annotations

import hashlib
import struct

import pytest
from pymavlink.dialects.v20 import common as M

from mavwire.signing import (guard_signature_check, key_from_passphrase, load_key, setup_signing,
                               share_signing)

KEY = bytes(range(32))


def sender(key=KEY, link_id=3, sysid=255, compid=190):
    m = M.MAVLink(None, sysid, compid)
    setup_signing(m, key, link_id=link_id)
    return m


def receiver(key=KEY, *, guard=True, allow_unsigned=None):
    r = M.MAVLink(None, 1, 1)
    r.robust_parsing = True
    setup_signing(r, key, sign_outgoing=False, allow_unsigned=allow_unsigned)
    if not guard:  # undo the guard: pymavlink's own check
        del r.check_signature
    return r


def hb(m):
    buf = m.heartbeat_encode(6, 8, 0, 0, 0).pack(m)
    m.seq = (m.seq + 1) % 256
    return bytes(buf)


def parse(r, buf):
    out = r.parse_buffer(buf) or []
    return [(x.get_type(), getattr(x, "reason", "")) for x in out]


def forge_future(buf: bytes, seconds_ahead: float = 3600.0) -> bytes:
    """The same frame with its signature timestamp pushed into the future and junk signature
    bytes (the CRC does not cover the signature block, so the frame still parses)."""
    b = bytearray(buf)
    tlow, thigh = struct.unpack("<IH", b[-12:-6])
    ts = tlow + (thigh << 32) + int(seconds_ahead * 100_000)
    b[-12:-6] = struct.pack("<IH", ts & 0xFFFFFFFF, ts >> 32)
    b[-6:] = b"\x00" * 6
    return bytes(b)


def test_load_key(tmp_path):
    p = tmp_path / "k"
    p.write_text(KEY.hex() + "\n")
    assert load_key(p) == KEY
    p.write_text("  correct horse battery staple \n")
    assert load_key(p) == hashlib.sha256(b"correct horse battery staple").digest()
    assert load_key(p) == key_from_passphrase("correct horse battery staple")
    p.write_text("   \n")
    with pytest.raises(ValueError, match="empty"):
        load_key(p)
    with pytest.raises(ValueError, match="not found"):
        load_key(tmp_path / "missing")
    p.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ValueError):
        load_key(p)


def test_signed_accepted_unsigned_and_wrong_key_rejected():
    r = receiver()
    s = sender()
    assert parse(r, hb(s)) == [("HEARTBEAT", "")]
    assert parse(r, hb(M.MAVLink(None, 255, 190))) == [("BAD_DATA", "Invalid signature")]
    assert parse(r, hb(sender(key=b"\x01" * 32))) == [("BAD_DATA", "Invalid signature")]
    assert r.signing.goodsig_count == 1 and r.signing.badsig_count == 1


def test_replay_is_rejected():
    r, s = receiver(), sender()
    buf = hb(s)
    assert parse(r, buf) == [("HEARTBEAT", "")]
    assert parse(r, buf) == [("BAD_DATA", "Invalid signature")]
    assert parse(r, hb(s)) == [("HEARTBEAT", "")]


def test_allow_unsigned_by_name():
    r = receiver(allow_unsigned=["HEARTBEAT"])
    plain = M.MAVLink(None, 255, 190)
    assert parse(r, hb(plain)) == [("HEARTBEAT", "")]
    buf = plain.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(plain)
    assert parse(r, bytes(buf)) == [("BAD_DATA", "Invalid signature")]


def test_stock_pymavlink_is_blocked_by_one_forged_packet():
    """Documents the weakness the guard exists for (docs/design.md §Conventions, "Signing")."""
    r, s = receiver(guard=False), sender()
    assert parse(r, hb(s)) == [("HEARTBEAT", "")]
    assert parse(r, forge_future(hb(s))) == [("BAD_DATA", "Invalid signature")]
    assert parse(r, hb(s)) == [("BAD_DATA", "Invalid signature")]   # the real sender is locked out


def test_guard_keeps_the_real_sender_working():
    r, s = receiver(), sender()
    assert parse(r, hb(s)) == [("HEARTBEAT", "")]
    for ahead in (1.0, 3600.0, 1e6):
        assert parse(r, forge_future(hb(s), ahead)) == [("BAD_DATA", "Invalid signature")]
        assert parse(r, hb(s)) == [("HEARTBEAT", "")]
    # a forged packet that opens a new stream does not poison it either
    s2 = sender(link_id=9)
    assert parse(r, forge_future(hb(s2))) == [("BAD_DATA", "Invalid signature")]
    assert parse(r, hb(s2)) == [("HEARTBEAT", "")]


def test_shared_parsers_share_state_and_guard():
    enc = M.MAVLink(None, 1, 1)
    setup_signing(enc, KEY)
    p = M.MAVLink(None, 1, 1)
    p.robust_parsing = True
    share_signing(p, enc)
    assert p.signing is enc.signing
    s = sender()
    assert parse(p, hb(s)) == [("HEARTBEAT", "")]
    assert parse(p, forge_future(hb(s))) == [("BAD_DATA", "Invalid signature")]
    assert parse(p, hb(s)) == [("HEARTBEAT", "")]


def test_setup_signing_validates():
    m = M.MAVLink(None, 1, 1)
    with pytest.raises(ValueError):
        setup_signing(m, b"short")
    with pytest.raises(ValueError):
        setup_signing(m, KEY, link_id=300)
    with pytest.raises(ValueError):
        setup_signing(m, KEY, allow_unsigned=["NOT_A_MESSAGE"])
    guard_signature_check(m)  # idempotent, no key: rejects
    assert m.check_signature(bytearray(20), 1, 1) is False
