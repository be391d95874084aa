"""Helpers for the simulated-vehicle tests: start ``gsq vehicle`` as a subprocess on a free
loopback port and talk to it with pymavlink over real UDP.

Everything is bounded: every wait has a timeout, every process is terminated (then killed)
in a ``finally``. Traffic goes to 127.0.0.1 only.
"""
from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]
VENV_BIN = Path(sys.executable).parent


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Client:
    """A pymavlink client on a UDP socket connected to the vehicle's port."""

    def __init__(self, port: int, *, sysid: int = 255, compid: int = 190, key: bytes | None = None,
                 link_id: int = 7, sock: socket.socket | None = None) -> None:
        from pymavlink.dialects.v20 import common as mavlink

        self.M = mavlink
        self.sock = sock or socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, sysid, compid)
        self.mav.robust_parsing = True
        self.parser = mavlink.MAVLink(None, sysid, compid)
        self.parser.robust_parsing = True
        if key is not None:
            from mavwire.signing import setup_signing, share_signing
            setup_signing(self.mav, key, link_id=link_id, allow_unsigned=None)
            share_signing(self.parser, self.mav)
        self.pending: list = []

    def close(self) -> None:
        self.sock.close()

    def send(self, msg) -> bytes:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.sock.send(buf)
        return buf

    def send_raw(self, data: bytes) -> None:
        self.sock.send(data)

    def heartbeat(self) -> None:
        M = self.M
        self.send(self.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def _read(self, timeout: float) -> None:
        import select
        r, _, _ = select.select([self.sock], [], [], max(timeout, 0.0))
        if not r:
            return
        for _ in range(1000):
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, ConnectionRefusedError):
                break
            for m in self.parser.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA":
                    self.pending.append(m)

    def recv(self, types=None, timeout: float = 2.0, cond=None):
        """The next message of one of ``types`` (and satisfying ``cond``), or None."""
        if isinstance(types, str):
            types = (types,)
        end = time.monotonic() + timeout
        while True:
            while self.pending:
                m = self.pending.pop(0)
                if (types is None or m.get_type() in types) and (cond is None or cond(m)):
                    return m
            left = end - time.monotonic()
            if left <= 0:
                return None
            self._read(min(left, 0.05))

    def collect(self, duration: float, types=None, *, every=None, period: float = 0.01):
        """All messages of ``types`` during ``duration`` s; ``every()`` is called each
        ``period`` (e.g. to stream setpoints)."""
        if isinstance(types, str):
            types = (types,)
        out = []
        end = time.monotonic() + duration
        nxt = time.monotonic()
        while time.monotonic() < end:
            now = time.monotonic()
            if every is not None and now >= nxt:
                every()
                nxt += period
            self._read(min(max(nxt - time.monotonic(), 0.0), 0.01) if every else 0.01)
            while self.pending:
                m = self.pending.pop(0)
                if types is None or m.get_type() in types:
                    out.append(m)
        return out

    def drain(self) -> None:
        self._read(0.0)
        self.pending.clear()

    # -- commands ------------------------------------------------------------
    def command(self, cmd: int, *params, target=(1, 1), timeout: float = 2.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(target[0], target[1], cmd, 0, *p))
        return self.recv("COMMAND_ACK", timeout, cond=lambda m: m.command == cmd)

    def arm(self, arm: bool = True, force: bool = False, timeout: float = 2.0):
        return self.command(400, 1.0 if arm else 0.0, 21196.0 if force else 0.0, timeout=timeout)

    def set_px4_mode(self, main: int, sub: int = 0):
        return self.command(176, 1.0, float(main), float(sub))

    def setpoint(self, thrust: float = 0.5, q=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0),
                 mask: int = 7, target=(1, 1)) -> bytes:
        return self.send(self.mav.set_attitude_target_encode(
            0, target[0], target[1], mask, list(q), rates[0], rates[1], rates[2], thrust))

    def set_interval(self, msg_id: int, interval_us: float):
        return self.command(511, float(msg_id), float(interval_us))

    def tick(self, thrust: float = 0.5, q=(1.0, 0.0, 0.0, 0.0), timeout: float = 2.0, **kw):
        """Lockstep: send a setpoint, return the messages up to and including the tick."""
        self.setpoint(thrust, q, **kw)
        msgs = []
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.recv(None, end - time.monotonic())
            if m is None:
                break
            msgs.append(m)
            if m.get_type() == "ATTITUDE":
                return msgs
        raise AssertionError(f"no lockstep tick within {timeout} s")


class VehicleProc:
    """``python -m tools vehicle ...`` on a free port, with its ready file."""

    def __init__(self, tmp: Path, args: list[str], *, connect: str | None = None,
                 name: str = "vehicle") -> None:
        self.tmp = tmp
        self.ready = tmp / f"{name}.ready.json"
        self.out_path = tmp / f"{name}.out"
        self.err_path = tmp / f"{name}.err"
        cmd = [sys.executable, "-m", "tools", "vehicle",
               "--connect", connect or "udpin:127.0.0.1:0", "--ready-file", str(self.ready)]
        cmd += list(args)
        if "--inner-loop" not in args:  # these tests check the wire and the modes, with the
            cmd += ["--inner-loop", "ideal"]  # ideal loop's timings (the realistic ones: test_inner_loop*)
        if "--duration" not in args:
            cmd += ["--duration", "120"]  # a safety net: never outlive a test by much
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self._out = self.out_path.open("w")
        self._err = self.err_path.open("w")
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=self._out, stderr=self._err, env=env,
                                     stdin=subprocess.DEVNULL)
        self.info = self._wait_ready(20.0)
        self.port = self.info["port"]
        self.clients: list[Client] = []

    def _wait_ready(self, timeout: float) -> dict:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.ready.exists():
                return json.loads(self.ready.read_text())
            if self.proc.poll() is not None:
                break
            time.sleep(0.02)
        self.stop()
        raise AssertionError(f"vehicle not ready: rc={self.proc.returncode} "
                             f"stderr={self.err_path.read_text()[-2000:]}")

    def client(self, **kw) -> Client:
        c = Client(self.port, **kw)
        self.clients.append(c)
        c.heartbeat()
        return c

    def stop(self, timeout: float = 10.0) -> int:
        """SIGTERM, wait, SIGKILL after ``timeout``; returns the exit code."""
        for c in getattr(self, "clients", []):
            c.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._out.close()
        self._err.close()
        return self.proc.returncode

    @property
    def stdout(self) -> str:
        return self.out_path.read_text()

    @property
    def stderr(self) -> str:
        return self.err_path.read_text()


@pytest.fixture
def vehicle(tmp_path):
    """Factory: ``vehicle(*args, connect=None)`` starts a vehicle; all are stopped at the end."""
    procs: list[VehicleProc] = []

    def start(*args, connect=None, name=None):
        p = VehicleProc(tmp_path, [str(a) for a in args], connect=connect,
                        name=name or f"vehicle{len(procs)}")
        procs.append(p)
        return p

    try:
        yield start
    finally:
        for p in procs:
            p.stop()


@pytest.fixture
def udp_port() -> int:
    """A free loopback UDP port (for a peer that listens, e.g. MAVSDK's udpin)."""
    return free_udp_port()


@pytest.fixture
def venv_bin() -> Path:
    return VENV_BIN


def quat_from_mavlink_euler(roll: float, pitch: float, yaw: float):
    """NED/FRD quaternion [w, x, y, z] of MAVLink Euler angles (via mavwire.frames)."""
    from mavwire import frames

    th, ph, ps = frames.model_euler_from_mavlink(roll, pitch, yaw)
    return tuple(float(v) for v in frames.quat_ned_frd_from_model(th, ph, ps))


@pytest.fixture
def quat():
    return quat_from_mavlink_euler


@pytest.fixture
def approx_deg():
    return lambda a, b: abs(math.degrees(a - b))
