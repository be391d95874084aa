"""Integration: signing, fault injection and bad input over real UDP."""
from __future__ import annotations

import math
import random
import socket
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as M

pytestmark = pytest.mark.integration

KEY = bytes(range(100, 132))


def forge_future(buf: bytes, seconds_ahead: float = 3600.0) -> bytes:
    b = bytearray(buf)
    tlow, thigh = struct.unpack("<IH", b[-12:-6])
    ts = tlow + (thigh << 32) + int(seconds_ahead * 100_000)
    b[-12:-6] = struct.pack("<IH", ts & 0xFFFFFFFF, ts >> 32)
    b[-6:] = bytes(6)
    return bytes(b)


def stat(out: str, reason: str) -> int:
    """A rejection count from the vehicle's statistics line."""
    line = next(l for l in out.splitlines() if "stats:" in l)
    rej = line.split("rejected", 1)[1].split(";", 1)[0]
    for part in rej.strip().split("(", 1)[1].rstrip(")").split(","):
        k, _, n = part.strip().rpartition(" ")
        if k == reason:
            return int(n)
    return 0


def test_signing(vehicle, tmp_path):
    keyfile = tmp_path / "key"
    keyfile.write_text(KEY.hex())
    v = vehicle("--signing-key", keyfile)
    good = v.client(key=KEY, link_id=5)
    hb = good.recv("HEARTBEAT", 3.0)
    assert hb is not None and hb.get_msgbuf()[2] & M.MAVLINK_IFLAG_SIGNED  # we get signed frames
    plain = v.client()                                        # no key
    wrong = v.client(key=b"\x07" * 32, sysid=254)
    assert plain.arm(timeout=0.7) is None                     # unsigned command: no ACK
    good.drain()
    hb = good.recv("HEARTBEAT", 2.0)
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED    # ... and not armed
    for _ in range(10):
        wrong.setpoint(1.0)
        plain.setpoint(1.0)
    # a forged packet with the good client's stream id and a far-future timestamp
    raw = good.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(good.mav)
    good.mav.seq += 1
    plain.send_raw(forge_future(raw))
    state = {"thrust": 0.5}
    good.collect(0.3, every=lambda: good.setpoint(state["thrust"]))
    assert good.arm().result == M.MAV_RESULT_ACCEPTED        # the real client is not blocked
    assert good.set_px4_mode(6).result == M.MAV_RESULT_ACCEPTED
    state["thrust"] = 0.6
    lpn = good.collect(1.0, "LOCAL_POSITION_NED", every=lambda: good.setpoint(state["thrust"]))
    assert -lpn[-1].z > 0.2                                   # the signed client flies
    v.stop()
    assert stat(v.stdout, "unsigned") >= 11
    assert stat(v.stdout, "bad_signature") >= 11


def test_fault_injection_loss_and_latency(vehicle):
    lossy = vehicle("--loss-out", "0.5", "--seed", "1", name="lossy")
    c = lossy.client()
    c.recv("HEARTBEAT", 3.0)
    n = len(c.collect(2.0, "ATTITUDE"))
    assert 30 <= n <= 70, n            # 50 Hz nominal, half lost
    c_in = vehicle("--loss-in", "0.5", "--seed", "2", name="lossin")
    d = c_in.client()
    for _ in range(3):
        d.heartbeat()
    d.recv("HEARTBEAT", 3.0)
    d.drain()
    for _ in range(200):
        d.send(d.mav.param_request_read_encode(1, 1, b"MPC_THR_HOVER", -1))
        time.sleep(0.002)
    got = d.collect(1.0, "PARAM_VALUE")
    assert 60 <= len(got) <= 140, len(got)
    slow = vehicle("--latency", "0.25", name="slow")
    e = slow.client()
    assert e.recv("HEARTBEAT", 3.0) is not None
    delays = []
    for _ in range(3):
        t0 = time.monotonic()
        assert e.command(512, float(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)) is not None
        delays.append(time.monotonic() - t0)
    assert min(delays) >= 0.24
    lossy.stop()
    c_in.stop()


def test_flood_of_bad_input_while_hovering(vehicle, tmp_path):
    cfg = tmp_path / "v.toml"
    cfg.write_text("[vehicle]\nstats_interval = 1.0\ngcs_sysids = [255]\n")
    v = vehicle("--config", cfg)
    c = v.client()
    assert c.recv("HEARTBEAT", 3.0) is not None
    alt = {"z": 0.0, "vz": 0.0}

    def hover():  # the client's own altitude hold around 1.5 m
        c.setpoint(min(max(0.5 + 0.08 * (1.5 - alt["z"]) - 0.1 * alt["vz"], 0.3), 0.7))

    def fly(duration):
        end = time.monotonic() + duration
        while time.monotonic() < end:
            hover()
            for m in c.collect(0.01, "LOCAL_POSITION_NED"):
                alt["z"], alt["vz"] = -m.z, -m.vz

    fly(0.3)
    assert c.arm().result == M.MAV_RESULT_ACCEPTED
    assert c.set_px4_mode(6).result == M.MAV_RESULT_ACCEPTED
    fly(3.0)
    assert 1.0 < alt["z"] < 2.0
    # the flood, from another socket: bounded in count and time
    rng = random.Random(42)
    bad = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    bad.connect(("127.0.0.1", v.port))
    enc = M.MAVLink(None, 77, 1)
    own = M.MAVLink(None, 1, 1)       # claims to be the vehicle itself

    def pk(msg):
        b = msg.pack(enc)
        enc.seq = (enc.seq + 1) % 256
        return bytes(b)

    good_sp = pk(enc.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5))
    kinds = [
        lambda: bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 300))),      # junk
        lambda: good_sp[:rng.randint(1, len(good_sp) - 1)],                           # truncated
        lambda: good_sp[:-2] + bytes([good_sp[-2] ^ 0xFF, good_sp[-1]]),              # bad CRC
        lambda: pk(enc.set_attitude_target_encode(0, 2, 1, 7, [1, 0, 0, 0], 0, 0, 0, 1.0)),  # other vehicle
        lambda: pk(enc.command_long_encode(2, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0)),   # disarm sys 2
        lambda: pk(enc.set_attitude_target_encode(0, 1, 1, 7, [math.nan, 0, 0, 0], 0, 0, 0, 1.0)),
        lambda: pk(enc.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, math.nan)),
        lambda: pk(enc.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 5.0)),
        lambda: pk(enc.set_attitude_target_encode(0, 1, 1, 7, [3, 0, 0, 0], 0, 0, 0, 0.9)),
        lambda: pk(enc.set_attitude_target_encode(0, 1, 1, 0, [1, 0, 0, 0], 1e9, 0, 0, 0.9)),
        lambda: pk(enc.heartbeat_encode(6, 8, 0, 0, 0)),                             # not a GCS id
        lambda: bytes(own.command_long_encode(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0).pack(own)),
    ]
    sent = 0
    t_end = time.monotonic() + 3.0
    while time.monotonic() < t_end and sent < 3000:
        for _ in range(15):
            bad.send(kinds[sent % len(kinds)]())
            sent += 1
        hover()
        for m in c.collect(0.01, ("LOCAL_POSITION_NED", "STATUSTEXT", "HEARTBEAT")):
            if m.get_type() == "LOCAL_POSITION_NED":
                alt["z"], alt["vz"] = -m.z, -m.vz
    bad.close()
    assert sent >= 1000
    texts = []
    end = time.monotonic() + 2.5
    while time.monotonic() < end:
        hover()
        for m in c.collect(0.01, ("LOCAL_POSITION_NED", "STATUSTEXT", "HEARTBEAT")):
            if m.get_type() == "LOCAL_POSITION_NED":
                alt["z"], alt["vz"] = -m.z, -m.vz
            elif m.get_type() == "STATUSTEXT":
                texts.append(m.text)
            else:
                hb = m
    assert 0.8 < alt["z"] < 2.2                               # still hovering
    assert hb.custom_mode == 6 << 16 and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert any(t.startswith("rej ") for t in texts), texts    # counters in a STATUSTEXT
    assert v.stop() == 0
    out = v.stdout
    for reason in ("garbage", "truncated", "bad_crc", "wrong_target", "nan", "out_of_range",
                   "non_unit_quaternion", "foreign_sysid", "own_sysid"):
        assert stat(out, reason) > 0, (reason, out)


def test_unknown_message_ids_are_junk_not_logged_and_make_no_peer(vehicle, tmp_path):
    """pymavlink cannot check the CRC of an id outside the dialect, so a junk flood yields
    such 'messages' by the dozen: the vehicle counts them (unknown_id), keeps them out of its
    tlog and does not start streaming to their sender."""
    from pymavlink import mavutil

    log = tmp_path / "vehicle.tlog"
    v = vehicle("--log", log)
    c = v.client()
    assert c.recv("HEARTBEAT", 3.0) is not None
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    junk.connect(("127.0.0.1", v.port))
    junk.setblocking(False)
    n = 200
    for k in range(n):  # MAVLink 2 framing, id 0x7FFFF0 (in no dialect), garbage CRC
        junk.send(bytes([0xFD, 4, 0, 0, k % 256, 77, 1]) + struct.pack("<I", 0x7FFFF0 - k)[:3]
                  + bytes([k % 256, 1, 2, 3, 0xAB, 0xCD]))
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    got = []
    end = time.monotonic() + 1.5  # the vehicle sends HEARTBEATs at 1 Hz to every peer
    while time.monotonic() < end:
        c.heartbeat()
        try:
            got += parser.parse_buffer(junk.recv(65535)) or []
        except BlockingIOError:
            time.sleep(0.02)
    junk.close()
    assert c.recv("HEARTBEAT", 2.0) is not None  # the real client still gets its stream
    assert v.stop() == 0
    assert got == []  # nothing was sent to the junk sender
    assert stat(v.stdout, "unknown_id") == n
    conn = mavutil.mavlink_connection(str(log), dialect="common")
    types = set()
    for _ in range(100_000):  # bounded
        m = conn.recv_match()
        if m is None:
            break
        types.add(m.get_type())
    conn.close()
    assert "HEARTBEAT" in types and not any(t.startswith("UNKNOWN") for t in types), types
