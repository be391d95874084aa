"""Vehicle benchmarks (``gsq bench --only vehicle``), over real UDP on loopback.

- lockstep real-time factor: ``gsq vehicle --lockstep`` flown by a scripted pymavlink client
  at 100 Hz setpoints (one 10 ms period each): arm, OFFBOARD, climb to 1 m and hover with
  the client's own altitude loop, then a 5 deg roll step and back. RTF = simulated time / wall
  time of the setpoint loop (client and vehicle share the machine). Target >= 10x. The full run
  also measures the vehicle with ``bundle_datagrams = false`` (one datagram per message).
- real-time telemetry jitter: ``gsq vehicle`` in real time; the client records the arrival
  times of the ATTITUDE stream (50 Hz, also 100 Hz via SET_MESSAGE_INTERVAL) and reports the
  deviation of each inter-arrival interval from the nominal period: median and p99 of
  |dt - T| (microseconds) and the achieved rate.
"""
from __future__ import annotations

import json
import math
import os
import select
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


class _Vehicle:
    """``python -m tools vehicle`` on a free port, a UDP client socket to it."""

    def __init__(self, *args: str) -> None:
        from pymavlink.dialects.v20 import common as mavlink

        self.M = mavlink
        self.tmp = tempfile.TemporaryDirectory(prefix="gsq-bench-vehicle-")
        ready = Path(self.tmp.name) / "ready.json"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tools", "vehicle", "--connect", "udpin:127.0.0.1:0",
             "--ready-file", str(ready), "--duration", "300", *args],
            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            stdin=subprocess.DEVNULL)
        end = time.monotonic() + 20
        while not ready.exists():
            if time.monotonic() > end or self.proc.poll() is not None:
                self.close()
                raise RuntimeError("gsq vehicle did not start")
            time.sleep(0.02)
        self.port = json.loads(ready.read_text())["port"]
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(("127.0.0.1", self.port))
        self.mav = mavlink.MAVLink(None, 255, 190)
        self.parser = mavlink.MAVLink(None, 255, 190)
        self.parser.robust_parsing = True
        self.send(self.mav.heartbeat_encode(6, 8, 0, 0, 0))

    def send(self, msg) -> None:
        self.sock.send(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256

    def recv(self, timeout: float):
        r, _, _ = select.select([self.sock], [], [], timeout)
        if not r:
            return []
        return [m for m in (self.parser.parse_buffer(self.sock.recv(65535)) or [])
                if m.get_type() != "BAD_DATA"]

    def wait(self, mtype: str, timeout: float, cond=None):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for m in self.recv(end - time.monotonic()):
                if m.get_type() == mtype and (cond is None or cond(m)):
                    return m
        raise RuntimeError(f"no {mtype} within {timeout} s")

    def command(self, cmd: int, *p: float):
        p = list(p) + [0.0] * (7 - len(p))
        self.send(self.mav.command_long_encode(1, 1, cmd, 0, *p))
        return self.wait("COMMAND_ACK", 2.0, cond=lambda m: m.command == cmd)

    def close(self) -> None:
        if getattr(self, "sock", None) is not None:
            self.sock.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.tmp.cleanup()


def _quat_roll(roll: float) -> list[float]:
    from mavwire import frames

    th, ph, ps = frames.model_euler_from_mavlink(roll, 0.0, 0.0)
    return [float(v) for v in frames.quat_ned_frd_from_model(th, ph, ps)]


def lockstep_rtf(n_setpoints: int, *, bundle: bool = True) -> dict:
    """Hover-and-step in lockstep at 100 Hz setpoints; the real-time factor. ``bundle``: the
    state messages of a tick in one datagram (the lockstep default) or one datagram per
    message (``bundle_datagrams = false``)."""
    extra = []
    cfg_dir = None
    if not bundle:
        cfg_dir = tempfile.TemporaryDirectory(prefix="gsq-bench-cfg-")
        cfg = Path(cfg_dir.name) / "vehicle.toml"
        cfg.write_text("[vehicle]\nbundle_datagrams = false\n")
        extra = ["--config", str(cfg)]
    try:
        v = _Vehicle("--lockstep", "--lockstep-period", "0.01", *extra)
    finally:
        if cfg_dir is not None:
            cfg_dir.cleanup()  # read at start-up
    try:
        M = v.M
        level, rolled = [1.0, 0.0, 0.0, 0.0], _quat_roll(math.radians(5.0))
        state = {"z": 0.0, "vz": 0.0}

        def tick(thrust: float, q) -> None:
            v.send(v.mav.set_attitude_target_encode(0, 1, 1, 7, q, 0.0, 0.0, 0.0, thrust))
            end = time.monotonic() + 2.0
            while True:
                for m in v.recv(max(end - time.monotonic(), 0.0)):
                    t = m.get_type()
                    if t == "LOCAL_POSITION_NED":
                        state["z"], state["vz"] = -m.z, -m.vz
                    elif t == "ATTITUDE":
                        return
                if time.monotonic() > end:
                    raise RuntimeError("no lockstep tick")

        tick(0.5, level)
        if v.command(400, 1.0).result != M.MAV_RESULT_ACCEPTED:
            raise RuntimeError("arming refused")
        if v.command(176, 1.0, 6.0).result != M.MAV_RESULT_ACCEPTED:
            raise RuntimeError("OFFBOARD refused")
        t0 = time.perf_counter()
        for k in range(n_setpoints):
            thrust = min(max(0.5 + 0.1 * (1.0 - state["z"]) - 0.15 * state["vz"], 0.2), 0.8)
            phase = k / n_setpoints
            tick(thrust, rolled if 0.5 <= phase < 0.75 else level)
        wall = time.perf_counter() - t0
        sim = n_setpoints * 0.01
        return {"bench": "lockstep_rtf", "bundle": bundle, "setpoints": n_setpoints, "sim_s": round(sim, 2),
                "wall_s": round(wall, 3), "rtf": round(sim / wall, 1),
                "per_setpoint_us": round(wall / n_setpoints * 1e6, 1), "target_rtf": 10.0,
                "final_alt_m": round(state["z"], 3)}
    finally:
        v.close()


def telemetry_jitter(duration: float, rates=(50.0, 100.0)) -> list[dict]:
    """Arrival jitter of the real-time ATTITUDE stream."""
    import numpy as np

    v = _Vehicle()
    rows = []
    try:
        M = v.M
        v.wait("HEARTBEAT", 3.0)
        for hz in rates:
            if v.command(511, float(M.MAVLINK_MSG_ID_ATTITUDE), 1e6 / hz).result != M.MAV_RESULT_ACCEPTED:
                raise RuntimeError("SET_MESSAGE_INTERVAL refused")
            v.recv(0.2)
            stamps = []
            end = time.monotonic() + duration
            while time.monotonic() < end:
                r, _, _ = select.select([v.sock], [], [], 0.1)
                if not r:
                    continue
                t = time.perf_counter()
                for m in v.parser.parse_buffer(v.sock.recv(65535)) or []:
                    if m.get_type() == "ATTITUDE":
                        stamps.append(t)
            d = np.diff(np.array(stamps))
            period = 1.0 / hz
            dev = np.abs(d - period) * 1e6
            rows.append({"bench": "telemetry_jitter", "stream": "ATTITUDE", "nominal_hz": hz,
                         "samples": int(len(d)), "rate_hz": round(len(d) / max(d.sum(), 1e-9), 2),
                         "median_dev_us": round(float(np.median(dev)), 1),
                         "p99_dev_us": round(float(np.percentile(dev, 99)), 1),
                         "max_dev_us": round(float(dev.max()), 1)})
    finally:
        v.close()
    return rows


def run(args) -> list[dict]:
    quick = getattr(args, "quick", False)
    n = 300 if quick else 2000
    rtf = [lockstep_rtf(n) for _ in range(1 if quick else 3)]
    best = max(rtf, key=lambda r: r["rtf"])
    med = sorted(r["rtf"] for r in rtf)[len(rtf) // 2]
    unbundled = [] if quick else [lockstep_rtf(n, bundle=False) for _ in range(3)]
    print("lockstep (hover and 5 deg roll step, 100 Hz setpoints, scripted pymavlink client, "
          "real UDP):")
    print("| run | datagrams | setpoints | sim s | wall s | us / setpoint | RTF |")
    print("|---:|---|---:|---:|---:|---:|---:|")
    for i, r in enumerate(rtf + unbundled):
        print(f"| {i + 1} | {'state bundled (default)' if r['bundle'] else 'one per message'} | "
              f"{r['setpoints']} | "
              f"{r['sim_s']} | {r['wall_s']} | {r['per_setpoint_us']} | {r['rtf']}x |")
    print(f"median RTF {med}x (target >= 10x: {'met' if med >= 10 else 'NOT met'}); "
          f"final altitude {best['final_alt_m']} m")
    jit = telemetry_jitter(2.0 if quick else 10.0)
    print("\nreal-time telemetry jitter (ATTITUDE arrival interval vs nominal period):")
    print("| nominal Hz | samples | achieved Hz | median |dt-T| us | p99 us | max us |")
    print("|---:|---:|---:|---:|---:|---:|")
    for r in jit:
        print(f"| {r['nominal_hz']:g} | {r['samples']} | {r['rate_hz']} | {r['median_dev_us']} | "
              f"{r['p99_dev_us']} | {r['max_dev_us']} |")
    if unbundled:
        umed = sorted(r["rtf"] for r in unbundled)[len(unbundled) // 2]
        print(f"median RTF with bundle_datagrams = false (one datagram per message): {umed}x")
    return [{"lockstep": rtf + unbundled, "lockstep_median_rtf": med}, {"jitter": jit}]


if __name__ == "__main__":  # pragma: no cover
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    run(type("A", (), {"quick": "--quick" in sys.argv})())
