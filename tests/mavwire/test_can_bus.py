"""CAN transport and DroneCAN RawCommand framing (mavwire.can_bus)."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import mavwire  # noqa: F401  (selects MAVLink 2; also when dronecan came first)
from tools.procs import OutputWatcher, stop_process

can = pytest.importorskip("can")
pytest.importorskip("dronecan")

from mavwire.can_bus import (  # noqa: E402
    DEFAULT_PRIORITY, RAW_COMMAND_DTID, LoopbackMulticastBus, MotorCommandReader,
    MotorCommandSender, encode_raw_command, open_bus, send_motor_command, socketcan_available,
)

ROOT = Path(__file__).resolve().parents[2]


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


@pytest.fixture
def vbus():
    """Two ends of one in-process virtual bus."""
    name = f"t{os.getpid()}-{id(object())}"
    a, b = open_bus(f"virtual:{name}"), open_bus(f"virtual:{name}")
    yield a, b
    a.shutdown()
    b.shutdown()


# -- framing -------------------------------------------------------------------------------

def test_four_motors_fit_one_classic_frame_with_the_dronecan_id_layout():
    (m,) = encode_raw_command([0.0, 0.5, 1.0, 0.25], node_id=10, transfer_id=5)
    assert m.is_extended_id and not m.is_fd and len(m.data) == 8
    cid = m.arbitration_id
    assert cid >> 24 == DEFAULT_PRIORITY and (cid >> 8) & 0xFFFF == RAW_COMMAND_DTID == 1030
    assert cid & 0x80 == 0 and cid & 0x7F == 10
    tail = m.data[-1]
    assert tail & 0x80 and tail & 0x40 and not tail & 0x20 and tail & 0x1F == 5


def test_round_trip_values_and_clipping():
    r = MotorCommandReader(clock=Clock())
    (m,) = encode_raw_command([0.0, 0.5, 1.0, 0.25], 10, 0)
    cmd = r.feed(m)
    assert cmd.raw == (0, 4096, 8191, 2048) and cmd.source_node_id == 10
    assert cmd.throttles[2] == 1.0 and abs(cmd.throttles[1] - 0.5) < 1e-4
    (m,) = encode_raw_command([-3.0, 7.0, 0.5, 0.5], 10, 1)
    assert r.feed(m).raw[:2] == (0, 8191)


def test_eight_motors_span_three_frames_with_a_crc():
    frames = encode_raw_command([i / 8 for i in range(8)], 11, 31, priority=20)
    assert len(frames) == 3 and all(f.arbitration_id >> 24 == 20 for f in frames)
    toggles = [f.data[-1] & 0x20 for f in frames]
    assert toggles == [0, 0x20, 0]
    r = MotorCommandReader(clock=Clock())
    assert r.feed(frames[0]) is None and r.feed(frames[1]) is None
    cmd = r.feed(frames[2])
    assert cmd.raw == tuple(round(i / 8 * 8191) for i in range(8)) and cmd.transfer_id == 31


@pytest.mark.parametrize("thr", [[], [0.1] * 21, [0.1, float("nan"), 0, 0], "abc", [None] * 4])
def test_bad_throttles_raise(thr):
    with pytest.raises(ValueError):
        encode_raw_command(thr, 10, 0)


@pytest.mark.parametrize("kw", [dict(node_id=0), dict(node_id=128), dict(transfer_id=32),
                                dict(transfer_id=-1), dict(priority=32), dict(node_id=True)])
def test_bad_ids_raise(kw):
    args = dict(node_id=10, transfer_id=0, priority=8) | kw
    with pytest.raises(ValueError):
        encode_raw_command([0.1] * 4, **args)


# -- reader: rejections and counters -------------------------------------------------------

def _msg(cid, data, **kw):
    return can.Message(arbitration_id=cid, data=bytes(data), is_extended_id=kw.pop("ext", True), **kw)


def test_malformed_and_ignored_frames_are_counted():
    r = MotorCommandReader(clock=Clock())
    (good,) = encode_raw_command([0.5] * 4, 10, 0)
    cid = good.arbitration_id
    assert r.feed(_msg(cid & 0x7FF, good.data, ext=False)) is None            # standard id
    assert r.feed(_msg(cid, b"")) is None                                     # no data
    assert r.feed(can.Message(arbitration_id=cid, is_remote_frame=True, dlc=8)) is None
    assert r.feed(_msg(cid, good.data[:-1] + bytes([good.data[-1] | 0x20]))) is None  # toggle on SOT
    assert r.counters["malformed"] == 4
    assert r.feed(_msg((cid & ~(0xFFFF << 8)) | (1034 << 8), good.data)) is None  # another type
    assert r.feed(_msg(cid | 0x80, good.data)) is None                        # a service frame
    assert r.feed(_msg(cid & ~0x7F, good.data)) is None                       # anonymous
    assert r.counters["ignored"] == 3 and r.counters["ok"] == 0 and r.last is None
    assert r.feed(good).raw == (4096,) * 4
    assert r.counters["frames"] == 8 and r.counters["ok"] == 1


def test_partial_transfers_are_rejected():
    clock = Clock()
    r = MotorCommandReader(clock=clock, transfer_timeout=0.05)
    f = encode_raw_command([0.3] * 8, 10, 4)
    assert r.feed(f[1]) is None                       # continuation without start
    assert r.counters["partial"] == 1
    r.feed(f[0])
    r.feed(f[2])                                      # toggle mismatch (skipped the middle)
    assert r.counters["partial"] == 2
    r.feed(f[0])
    r.feed(f[1])
    g = encode_raw_command([0.6] * 8, 10, 5)
    r.feed(g[0])                                      # a new start abandons transfer 4
    assert r.counters["partial"] == 3
    r.feed(g[1])
    clock.t += 0.2                                    # too slow: timed out
    r.feed(g[2])
    assert r.counters["partial"] >= 4 and r.counters["ok"] == 0
    for m in encode_raw_command([0.6] * 8, 10, 6):
        cmd = r.feed(m)
    assert cmd is not None and r.counters["ok"] == 1


def test_crc_mismatch_is_rejected():
    r = MotorCommandReader(clock=Clock())
    f = encode_raw_command([0.3, 0.4, 0.5, 0.6, 0.7, 0.8], 10, 9)
    assert len(f) == 2
    bad = bytearray(f[1].data)
    bad[0] ^= 0x01
    r.feed(f[0])
    assert r.feed(_msg(f[1].arbitration_id, bad)) is None
    assert r.counters["crc"] == 1 and r.last is None


def test_duplicate_and_late_transfers_are_stale():
    clock = Clock()
    r = MotorCommandReader(clock=clock, tid_timeout=0.1)
    send = lambda tid: r.feed(encode_raw_command([tid / 40] * 4, 10, tid)[0])  # noqa: E731
    assert send(10) is not None
    clock.t += 0.01
    assert send(10) is None                           # duplicate
    assert send(8) is None                            # late: two behind
    assert r.counters["stale"] == 2
    assert send(12) is not None                       # a gap (lost frames) is fine
    clock.t += 0.5
    assert send(3) is not None                        # after tid_timeout anything new is taken
    assert r.last.transfer_id == 3 and r.counters["ok"] == 3


def test_source_filter_and_wrap_of_transfer_id(vbus):
    a, b = vbus
    r = MotorCommandReader(b, source_node_id=10)
    other = MotorCommandSender(a, node_id=11)
    other.send([0.9] * 4)
    s = MotorCommandSender(a, node_id=10)
    for _ in range(70):                               # wraps the 5-bit transfer id twice
        s.send([0.4] * 4)
    got = []
    while (c := r.poll(timeout=0.05)) is not None:
        got.append(c)
    assert r.counters["ok"] == 70 and r.counters["ignored"] == 1 and r.counters["stale"] == 0
    assert r.last.transfer_id == (70 - 1) % 32


def test_poll_returns_the_newest(vbus):
    a, b = vbus
    r = MotorCommandReader(b)
    for tid in range(3):
        send_motor_command(a, [tid / 4] * 4, 10, tid)
    cmd = r.poll(timeout=0.1)
    assert cmd.transfer_id == 2 and r.counters["ok"] == 3
    assert r.poll(timeout=0.0) is None
    with pytest.raises(ValueError):
        MotorCommandReader().poll()


# -- buses ---------------------------------------------------------------------------------

@pytest.mark.parametrize("spec", ["", "can0", "udp_multicast:ff15::1", "udp_multicast:10.0.0.1",
                                  "udp_multicast:239.1.2.3:x", "socketcan"])
def test_bad_bus_specs(spec):
    with pytest.raises(ValueError):
        open_bus(spec)


def _igmp_groups() -> dict[str, set[str]]:
    """/proc/net/igmp: interface -> joined groups (dotted)."""
    out: dict[str, set[str]] = {}
    dev = None
    for line in Path("/proc/net/igmp").read_text().splitlines()[1:]:
        if not line.startswith("\t"):
            dev = line.split()[1]
            out.setdefault(dev, set())
        else:
            h = line.split()[0]
            out[dev].add(".".join(str(int(h[i:i + 2], 16)) for i in (6, 4, 2, 0)))
    return out


def _default_interface() -> str | None:
    for line in Path("/proc/net/route").read_text().splitlines()[1:]:
        f = line.split()
        if f[1] == "00000000":
            return f[0]
    return None


def _tx_packets(dev: str) -> int:
    return int(Path(f"/sys/class/net/{dev}/statistics/tx_packets").read_text())


@pytest.mark.integration
@pytest.mark.skipif(not Path("/proc/net/igmp").exists(), reason="needs Linux /proc/net/igmp")
def test_udp_multicast_is_pinned_to_loopback():
    bus = open_bus("udp_multicast:239.74.163.21:43121")
    try:
        assert isinstance(bus, LoopbackMulticastBus)
        o = bus.socket_options()
        assert o["multicast_if"] == "127.0.0.1" and o["ttl"] == 0 and o["loop"] == 1
        assert o["tx_address"][0] == "127.0.0.1"
        groups = _igmp_groups()
        assert "239.74.163.21" in groups.get("lo", set())
        assert all("239.74.163.21" not in g for dev, g in groups.items() if dev != "lo")
    finally:
        bus.shutdown()


_CHILD = textwrap.dedent("""
    import json, sys, time
    sys.path.insert(0, {root!r})
    from mavwire.can_bus import open_bus, MotorCommandReader, MotorCommandSender
    bus = open_bus({spec!r})
    r = MotorCommandReader(bus)
    back = MotorCommandSender(bus, node_id=42)
    print("ready", flush=True)
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline:
        c = r.poll(timeout=0.1)
        if c is not None:
            back.send(c.throttles)          # echo every command, as node 42
            if c.raw[0] == 8191:
                break
    print(json.dumps({{"counters": r.counters, "last": list(r.last.raw) if r.last else None}}),
          flush=True)
    bus.shutdown()
""")


@pytest.mark.integration
def test_two_processes_over_loopback_multicast():
    """An ESC-like child process receives RawCommands over udp_multicast and echoes them back;
    nothing goes out through the default interface."""
    spec = "udp_multicast:239.74.163.22:43122"
    child = subprocess.Popen([sys.executable, "-c", _CHILD.format(root=str(ROOT), spec=spec)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    bus = open_bus(spec)
    out_lines = OutputWatcher(child.stdout)  # bounded waits: a silent child cannot hang the test
    try:
        out_lines.wait_for("ready", timeout=20)
        dev = _default_interface()
        tx0 = _tx_packets(dev) if dev else None
        s = MotorCommandSender(bus, node_id=10)
        echo = MotorCommandReader(bus, source_node_id=42)
        n = 300
        for k in range(n - 1):
            s.send([0.5, k / n, 0.25, 0.75])
            # read its echo before the next send (at most 50 ms): our socket also gets our own
            # frames back (multicast loop), and a test process starved by a loaded machine let
            # 600 frames overflow its receive buffer (6 of the child's echoes lost, twice)
            t_end = time.monotonic() + 0.05
            while echo.counters["ok"] < k + 1 and time.monotonic() < t_end:
                echo.poll(timeout=0.005)
        s.send([1.0, 1.0, 1.0, 1.0])
        child.wait(timeout=20)
        out, err = out_lines.text(timeout=10), child.stderr.read()
        while echo.poll(timeout=0.2) is not None:
            pass
        res = json.loads(out.strip().splitlines()[-1])
        assert child.returncode == 0, err
        assert res["last"] == [8191] * 4
        assert res["counters"]["ok"] >= n - 5, res          # loopback: next to no loss
        assert res["counters"]["malformed"] == res["counters"]["crc"] == 0
        assert echo.counters["ok"] >= n - 5, echo.counters
        assert echo.last.raw == (8191,) * 4
        if tx0 is not None:  # 2 n frames crossed the bus; a leak would show >= that many
            assert _tx_packets(dev) - tx0 < n, f"{dev} sent packets while the test ran"
    finally:
        stop_process(child)
        bus.shutdown()


_NETNS = textwrap.dedent("""
    import subprocess, sys
    subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
    subprocess.run(["ip", "route", "add", "224.0.0.0/4", "dev", "lo"], check=True)
    sys.path.insert(0, {root!r})
    import can
    from mavwire.can_bus import open_bus, MotorCommandReader, encode_raw_command, send_motor_command
    stock = can.Bus(interface="udp_multicast", channel="239.74.163.23", port=43123, fd=False)
    ours = open_bus("udp_multicast:239.74.163.23:43123")
    send_motor_command(ours, [0.1, 0.2, 0.3, 0.4], 10, 1)
    c = MotorCommandReader(stock).poll(timeout=2.0)
    for m in encode_raw_command([0.0, 1.0, 0.5, 0.25], 11, 2):
        stock.send(m)
    back = MotorCommandReader(ours).poll(timeout=2.0)
    print(c.raw if c else None, back.raw if back else None)
    stock.shutdown(); ours.shutdown()
""")


@pytest.mark.integration
def test_wire_compatible_with_stock_python_can_in_a_private_network_namespace():
    """Stock python-can udp_multicast is only safe where lo is the only interface: a user
    network namespace (``unshare -rn``). There it and our bus exchange RawCommands."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        pytest.skip("needs unshare and ip (util-linux, iproute2)")
    probe = subprocess.run(["unshare", "-rn", "true"], capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f"unprivileged network namespaces unavailable: {probe.stderr.strip()}")
    p = subprocess.run(["unshare", "-rn", sys.executable, "-c", _NETNS.format(root=str(ROOT))],
                       capture_output=True, text=True, timeout=30)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split("\n")[0] == "(819, 1638, 2457, 3276) (0, 8191, 4096, 2048)", p.stdout


def test_socketcan_vcan0_when_the_kernel_has_it():
    ok, why = socketcan_available("vcan0")
    if not ok:
        pytest.skip(f"socketcan:vcan0 unavailable here: {why}")
    a, b = open_bus("socketcan:vcan0"), open_bus("socketcan:vcan0")
    try:
        send_motor_command(a, [0.5] * 4, 10, 0)
        assert MotorCommandReader(b).poll(timeout=1.0).raw == (4096,) * 4
    finally:
        a.shutdown()
        b.shutdown()
