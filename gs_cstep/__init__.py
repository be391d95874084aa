"""gs_cstep: the C step (``c/gs_step.c``) as a runtime backend of the gain-scheduled core.

One C source serves two uses: ``gsq export`` copies it beside a generated table header for
firmware, and this package compiles it once at install time (cffi API mode, ``setup.py``) into
``gs_cstep._cstep`` and passes a :class:`gs_core.table.GainTable` to it as data.
:class:`CController` is a :class:`gs_core.controller.Controller` whose step runs in C.

Pure like gs_core: it computes only (no I/O, clock or network) and imports gs_core alone.

Selecting a backend (``gsq fly|hil --step-backend``)::

    ctl, note = make_controller(table, backend="auto", feedback="output", scheduler="sector")

``"c"`` refuses (``ValueError``) when the module was not built or the configuration is not one
the C step implements; ``"auto"`` then falls back to the numpy core and ``note`` says why;
``"numpy"`` is the core itself. ``GSQ_CSTEP_DISABLE=1`` in the environment makes the C step
unavailable (as on a machine without a C compiler), for tests and comparisons.
"""
from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

from .controller import CController, SUPPORTED_SCHEDULERS, unsupported

__all__ = ["CController", "BACKENDS", "DISABLE_ENV", "available", "make_controller",
           "unsupported", "SUPPORTED_SCHEDULERS"]

#: the values of ``--step-backend``
BACKENDS = ("auto", "c", "numpy")
#: environment variable that makes the C step unavailable when set to a non-empty value but "0"
DISABLE_ENV = "GSQ_CSTEP_DISABLE"


def available() -> str:
    """"" when the compiled C step can be used, else a one-line reason."""
    if os.environ.get(DISABLE_ENV, "") not in ("", "0"):
        return f"disabled by {DISABLE_ENV}={os.environ[DISABLE_ENV]}"
    return _module_problem()


@functools.lru_cache(maxsize=1)
def _module_problem() -> str:
    try:
        from . import _cstep
    except ImportError as e:
        if getattr(e, "name", "") == "_cffi_backend":
            return "cffi is not installed (pip install '.[cstep]')"
        return ("the extension gs_cstep._cstep was not built at install time (no C compiler? "
                "reinstall with one: pip install -e .)")
    built = _cstep.ffi.string(_cstep.lib.gs_source_hash()).decode()
    here = _source_hash()
    if here and built != here:
        return ("the compiled C step is stale (c/gs_step.c or .h changed since it was built; "
                "rebuild: make install or pip install -e .)")
    return ""


def _source_hash() -> str:
    """sha256 of the C sources beside this file ("" if they are not installed)."""
    h = hashlib.sha256()
    base = Path(__file__).resolve().parent / "c"
    try:
        for name in ("gs_step.c", "gs_step.h"):  # = _build.SOURCES
            h.update((base / name).read_bytes())
    except OSError:
        return ""
    return h.hexdigest()


def make_controller(table, *, backend: str = "auto", **kw):
    """A controller on the chosen backend, and a one-line note of which and why.

    Parameters
    ----------
    table : GainTable
    backend : {"auto", "c", "numpy"}
    **kw
        :class:`gs_core.controller.Controller` options (feedback, scheduler, limits, psi_tol,
        force, hysteresis, preview).

    Returns
    -------
    controller : Controller or CController
    note : str
        e.g. ``"step backend: c (compiled gs_step.c)"`` or
        ``"step backend: numpy (C step: <reason>)"``.

    Raises
    ------
    ValueError
        Unknown backend; ``"c"`` with the C step unavailable or the configuration unsupported;
        anything the controller's constructor raises.
    """
    from gs_core.controller import Controller

    if backend not in BACKENDS:
        raise ValueError(f"step backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "numpy":
        return Controller(table, **kw), "step backend: numpy"
    why = available() or unsupported(table, kw.get("feedback", "output"),
                                     kw.get("scheduler", "sector"))
    if why:
        if backend == "c":
            raise ValueError(f"--step-backend c: {why}")
        return Controller(table, **kw), f"step backend: numpy (C step not used: {why})"
    return CController(table, **kw), "step backend: c (compiled gs_step.c)"
