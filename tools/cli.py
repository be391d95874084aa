"""``gsq``: one command, one subcommand per job.

Each subcommand lives in its own module ``tools.cmd_<name>`` exposing
``register(subparsers)``, which adds its parser and sets ``func`` to a callable taking the
parsed arguments and returning an exit code. Modules import their heavy dependencies inside
that callable, so ``gsq fly`` on a companion computer never imports scipy.

Errors a user can cause (bad config, bad file, bad option) end with one line on stderr and
exit code 2, never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

# Small matrices everywhere: OpenBLAS threads only add start-up cost (see gs_core.design).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

#: subcommand -> module; a module that is not there yet (a later issue) is skipped
COMMANDS = ("design", "bench", "simulate", "report", "vehicle", "fly", "demo", "replay", "hil", "export",
            "identify", "autopilot", "sweep")


class UserError(Exception):
    """An error of the user's making: printed as one line, exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gsq", description="Gain-scheduled quadcopter controller: design, simulate, fly.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"tools.cmd_{name}")
        except ModuleNotFoundError as e:
            if e.name == f"tools.cmd_{name}":
                continue
            raise
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (UserError, ValueError, FileNotFoundError) as e:
        print(f"gsq {args.command}: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. piped into head
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print(f"gsq {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
