"""Silence a third-party log reader that prints (pymavlink's DFReader, pyulog), capturing the text
so that the readers can count what it reported (corrupted bytes)."""
from __future__ import annotations

import contextlib
import os
import sys
import tempfile

__all__ = ["quiet"]


class _TextTo:
    """A text stream writing into a binary file (for contextlib.redirect_*)."""

    def __init__(self, fh) -> None:
        self._fh = fh

    def write(self, s: str) -> int:
        self._fh.write(s.encode("utf-8", "replace"))
        return len(s)

    def flush(self) -> None:
        self._fh.flush()


@contextlib.contextmanager
def quiet():
    """Silence a third-party reader that prints (also from C code: at fd level). Yields a
    list that receives the captured text on exit."""
    out: list[str] = []
    for s in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            s.flush()
    try:
        tmp = tempfile.TemporaryFile(mode="w+b")
    except OSError:  # pragma: no cover - no temp dir: run loudly
        yield out
        return
    saved = []
    try:
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
                os.dup2(tmp.fileno(), fd)
            except OSError:  # pragma: no cover - fd not open
                pass
        with contextlib.redirect_stdout(_TextTo(tmp)), contextlib.redirect_stderr(_TextTo(tmp)):
            yield out
    finally:
        for fd, dup in saved:
            os.dup2(dup, fd)
            os.close(dup)
        tmp.seek(0)
        out.append(tmp.read().decode("utf-8", "replace"))
        tmp.close()
