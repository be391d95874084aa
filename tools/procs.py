"""Processes and ports for the demo, the benchmarks and the tests: start ``gsq`` subcommands
as real processes on loopback, wait until they are ready, and end only what we started."""
from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

__all__ = ["free_udp_port", "gsq_command", "start_ready", "stop_process", "on_stop_signals",
           "OutputWatcher"]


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


class OutputWatcher:
    """Read a process' text output on a thread and wait for a line with a bounded timeout.

    Iterating over ``proc.stdout`` checks a deadline only when a line arrives: a silent process
    hangs the reader. Here the reading happens on a daemon thread and :meth:`wait_for` waits
    on a condition with a timeout, so it returns within ``timeout`` whatever the process does.

    Parameters
    ----------
    stream : text stream
        The process' stdout (``subprocess.Popen(..., stdout=PIPE, text=True)``). The watcher is
        its only reader (do not call ``communicate`` as well; wait for the process and then
        :meth:`text`).
    """

    def __init__(self, stream) -> None:
        self.lines: list[str] = []
        self._stream = stream
        self._cond = threading.Condition()
        self._eof = False
        self._thread = threading.Thread(target=self._run, name="output-watcher", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            for line in self._stream:
                with self._cond:
                    self.lines.append(line)
                    self._cond.notify_all()
        except ValueError:  # the stream was closed under us
            pass
        finally:
            with self._cond:
                self._eof = True
                self._cond.notify_all()

    def wait_for(self, needle: str, timeout: float) -> str:
        """The first line containing ``needle``; ``TimeoutError`` after ``timeout`` s, or
        ``EOFError`` when the output ends without it (the process exited)."""
        deadline = time.monotonic() + timeout
        seen = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    if needle in line:
                        return line
                seen = len(self.lines)
                if self._eof:
                    raise EOFError(f"the output ended without {needle!r}:\n{self.text()}")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no line with {needle!r} within {timeout:g} s:\n{self.text()}")
                self._cond.wait(left)

    def text(self, timeout: float = 0.0) -> str:
        """Everything read so far, after waiting up to ``timeout`` s for the end of the output."""
        if timeout > 0:
            self._thread.join(timeout)
        with self._cond:
            return "".join(self.lines)
