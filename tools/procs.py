"""Processes and ports for the demo, the benchmarks and the tests: start ``gsq`` subcommands
as real processes on loopback, wait until they are ready, and end only what we started."""
from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["free_udp_port", "gsq_command", "start_ready", "stop_process", "on_stop_signals"]


@contextlib.contextmanager
def on_stop_signals(callback):
    """Call ``callback(signal_name)`` on SIGINT and SIGTERM inside the block (a flight lands
    instead of dying), restoring the previous handlers afterwards."""
    def handler(signum, frame):
        callback(signal.Signals(signum).name)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def gsq_command(*args: str) -> list[str]:
    """``gsq ARGS`` as run by this interpreter (works without the console script)."""
    return [sys.executable, "-m", "tools", *args]


def start_ready(cmd: list[str], ready_file: Path, *, timeout: float = 20.0, log=None,
                env: dict | None = None) -> subprocess.Popen:
    """Start ``cmd`` and wait until it creates ``ready_file``; raises RuntimeError (after ending
    the process) if it exits or times out first."""
    ready_file = Path(ready_file)
    ready_file.unlink(missing_ok=True)
    proc = subprocess.Popen(cmd, stdout=log or subprocess.DEVNULL, stderr=subprocess.STDOUT,
                            env=dict(os.environ, PYTHONUNBUFFERED="1", **(env or {})))
    t0 = time.monotonic()
    while not ready_file.exists():
        if proc.poll() is not None:
            raise RuntimeError(f"{' '.join(cmd[2:4])} exited with code {proc.returncode} before it was ready")
        if time.monotonic() - t0 > timeout:
            stop_process(proc)
            raise RuntimeError(f"{' '.join(cmd[2:4])} was not ready within {timeout:.0f} s")
        time.sleep(0.02)
    return proc


def stop_process(proc: subprocess.Popen, timeout: float = 5.0) -> int | None:
    """End a process we started, by its handle: SIGTERM, then SIGKILL after ``timeout`` s."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout)
    return proc.returncode
