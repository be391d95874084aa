"""``--step-backend``: which implementation of the core's step a command flies (docs/backend.md):
``gsq fly`` and ``gsq hil`` (default ``auto``), ``gsq simulate`` and ``gsq replay`` (default
``numpy``).

``auto`` (default): the compiled C step (:mod:`gs_cstep`) where it was built and implements the
configuration, else the numpy core, with a one-line note saying why; ``c``: the C step or a
start-up error (exit 2); ``numpy``: the numpy core. ``GSQ_CSTEP_DISABLE=1`` makes the C step
unavailable.
"""
from __future__ import annotations

import argparse
import sys

BACKENDS = ("auto", "c", "numpy")


def add_step_backend_option(p: argparse.ArgumentParser, default: str = "auto") -> None:
    p.add_argument("--step-backend", choices=BACKENDS, default=default,
                   help="the core's step: the compiled C step (gs_cstep), the numpy core, or auto "
                        f"(C where available and supported, else numpy; default {default})")


def make_controller(args, table, prog: str, *, default: str = "auto", say_numpy: bool = True,
                    say: bool = True, **kw):
    """The controller of ``args.step_backend`` (``default`` when ``args`` has none; keyword
    arguments: Controller's); prints the backend note on stderr (not for the numpy core when
    ``say_numpy`` is false: the offline commands' default needs no word; never when ``say``
    is false: ``gsq sweep``'s cases). A ``ValueError``
    (``c`` unavailable or unsupported, a bad configuration) becomes a
    :class:`tools.cli.UserError`."""
    from gs_cstep import make_controller as make

    from tools.cli import UserError

    backend = getattr(args, "step_backend", default)
    try:
        ctl, note = make(table, backend=backend, **kw)
    except ValueError as e:
        raise UserError(str(e)) from None
    if say and (say_numpy or backend != "numpy"):
        print(f"{prog}: {note}", file=sys.stderr, flush=True)
    return ctl
