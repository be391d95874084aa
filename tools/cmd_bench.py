"""``gsq bench``: benchmarks, measured side by side in one run and reported with ratios.

Groups (``--only``): each is a module ``tools.bench_<group>`` with
``run(args) -> list[dict]`` printing its own table. Numbers depend on the machine and its
load; compare ratios within one run, not absolute numbers across runs.
"""
from __future__ import annotations

import importlib
import json
import platform
import sys

GROUPS = ("core", "backend", "sim", "vehicle", "bridge", "latency", "replay", "faults",
          "autopilots", "sweep")
#: the flights of the autopilots group (``--flight``): tools.bench_autopilots.FLIGHTS' keys,
#: written out so that building the parser imports no benchmark (a test checks they agree)
FLIGHT_KEYS = ("own_pos_yaw", "own_feedforward", "bridge_rate", "bridge_event", "bridge_profile")


def register(sub) -> None:
    p = sub.add_parser("bench", help="run the benchmarks (core step, schedulers, ...)",
                       description=__doc__)
    p.add_argument("--only", action="append", choices=GROUPS,
                   help="run only this group (repeatable); default: every group present")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    p.add_argument("--json", help="also write all rows to this JSON file")
    p.add_argument("--scenario", action="append", metavar="NAME",
                   choices=("circle-tangent", "helix", "lissajous"),
                   help="autopilots group: fly only this trajectory (repeatable; default all three)")
    p.add_argument("--flight", action="append", metavar="KEY",
                   choices=FLIGHT_KEYS,
                   help="autopilots group: fly only these flights (repeatable; default all): the "
                        "autopilot's own controller (own_pos_yaw, own_feedforward), the bridge "
                        "with the thesis design (bridge_rate, bridge_event) or with the stack's "
                        "profile (bridge_profile)")
    p.set_defaults(func=run)


def run(args) -> int:
    groups = args.only or list(GROUPS)
    print(f"gsq bench on {platform.python_implementation()} {platform.python_version()}, "
          f"{platform.machine()}; groups: {', '.join(groups)}")
    rows: dict[str, list] = {}
    for g in groups:
        try:
            mod = importlib.import_module(f"tools.bench_{g}")
        except ModuleNotFoundError as e:
            if e.name != f"tools.bench_{g}":
                raise
            if args.only:
                print(f"(group {g}: not available yet)", file=sys.stderr)
            continue
        print(f"\n## {g}")
        rows[g] = mod.run(args)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)
    return 0
