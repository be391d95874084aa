"""A real Dask cluster on loopback for the tests and the benchmark: one ``dask scheduler`` and
``n`` ``dask worker`` processes (single-threaded) on 127.0.0.1, started as subprocesses and
ended by their PIDs (:func:`tools.procs.stop_process`)."""
from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import time
from pathlib import Path

from tools.procs import stop_process

__all__ = ["loopback_cluster"]


@contextlib.contextmanager
def loopback_cluster(n_workers: int, work_dir: str | Path, *, timeout: float = 60.0):
    """Start the scheduler and ``n_workers`` workers; yield the scheduler's address
    (``tcp://127.0.0.1:PORT``) once every worker has connected; stop them all on exit.
    ``RuntimeError`` if that takes longer than ``timeout`` seconds."""
    work = Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    sfile = work / "scheduler.json"
    sfile.unlink(missing_ok=True)
    log = (work / "dask.log").open("ab")
    procs: list[subprocess.Popen] = []
    py = [sys.executable, "-m"]
    try:
        procs.append(subprocess.Popen(
            py + ["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
                  "--no-dashboard", "--scheduler-file", str(sfile)],
            stdout=log, stderr=subprocess.STDOUT, cwd=work))
        t0 = time.monotonic()
        while True:
            if sfile.exists():
                try:
                    address = json.loads(sfile.read_text())["address"]
                    break
                except (ValueError, KeyError):
                    pass  # being written
            if procs[0].poll() is not None or time.monotonic() - t0 > timeout:
                raise RuntimeError(f"dask scheduler did not start (log: {work / 'dask.log'})")
            time.sleep(0.05)
        for i in range(n_workers):
            procs.append(subprocess.Popen(
                py + ["distributed.cli.dask_worker", "--nthreads", "1", "--nworkers", "1",
                      "--host", "127.0.0.1", "--no-dashboard", "--no-nanny",
                      "--local-directory", str(work / f"w{i}"), "--scheduler-file", str(sfile)],
                stdout=log, stderr=subprocess.STDOUT, cwd=work))
        from distributed import Client

        with Client(address, timeout=timeout) as c:
            c.wait_for_workers(n_workers, timeout=max(1.0, timeout - (time.monotonic() - t0)))
        yield address
    finally:
        for p in reversed(procs):
            stop_process(p)
        log.close()
