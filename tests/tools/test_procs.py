"""tools.procs.OutputWatcher: waiting for a process' line is bounded whatever the process does."""
from __future__ import annotations

import subprocess
import sys

import pytest

from tools.procs import OutputWatcher, stop_process

pytestmark = pytest.mark.integration


def _child(code: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-u", "-c", code], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, stdin=subprocess.DEVNULL)


def test_a_silent_process_times_out_instead_of_hanging():
    proc = _child("import time; time.sleep(60)")  # prints nothing, never exits by itself
    try:
        with pytest.raises(TimeoutError, match="'ready'"):
            OutputWatcher(proc.stdout).wait_for("ready", timeout=0.5)
        assert proc.poll() is None  # it was the wait that ended, not the process
    finally:
        stop_process(proc)
        proc.stdout.close()


def test_the_line_is_found_and_the_rest_kept():
    proc = _child("import time; print('starting'); print('ready 42'); time.sleep(60)")
    try:
        w = OutputWatcher(proc.stdout)
        assert w.wait_for("ready", timeout=20) == "ready 42\n"
        assert w.text().startswith("starting\n")
    finally:
        stop_process(proc)
        proc.stdout.close()


def test_output_ending_without_the_line_is_an_eof_error():
    proc = _child("print('something else')")
    try:
        with pytest.raises(EOFError, match="something else"):
            OutputWatcher(proc.stdout).wait_for("ready", timeout=20)
        assert proc.wait(timeout=20) == 0
    finally:
        stop_process(proc)
        proc.stdout.close()
