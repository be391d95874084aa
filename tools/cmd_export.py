"""``gsq export``: a gain table for firmware, as a C header and JSON (plus the C step).

Writes DIR/gs_table.h (static const arrays of the sector tables K, L, psi*, K_fixed, L_fixed,
dimensions, dt, params, limits, hysteresis, the model's delay and preview and the table hash,
and GS_TABLE: the gs_table_t the runtime C step builds for the same table) and
DIR/gs_table.json (the same numbers and the table's metadata; for a vehicle-profile table also
the profile's name and parameters), and copies the hand-written C step (gs_step.c, gs_step.h:
output feedback, sector scheduler, P/PI, the thesis model or a vehicle profile's model) beside
them. Tables of `gsq design` and of `gsq design --vehicle-profile NAME` export alike. Build it
with ``cc -std=c99 -O2 -ffp-contract=off -c gs_step.c`` and see docs/hil.md.

--preview (vehicle-profile tables): the firmware passes the reference GS_N_DELAY steps ahead
(as gsq fly does), instead of the step predicting it over the delay; a choice of the caller,
written into GS_TABLE.

Exit codes: 0 written, 2 a user error (no table, a table the C step cannot run, e.g. a vehicle
profile whose delay exceeds the C step's GS_MAX_DELAY of 64 steps).
"""
from __future__ import annotations

import argparse


def register(sub) -> None:
    p = sub.add_parser("export", help="export a gain table as a C header and JSON for firmware",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--table", required=True, metavar="NPZ", help="gain table (gsq design --out)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--no-sources", action="store_true",
                   help="write only gs_table.h and gs_table.json, not gs_step.c/.h")
    p.add_argument("--force", action="store_true",
                   help="export a table whose sector schedule exceeds delta_crit")
    p.add_argument("--preview", action="store_true",
                   help="vehicle-profile table: the caller passes the reference for t + the delay "
                        "(GS_PREVIEW_S ahead, as gsq fly does); default: the step predicts it")
    p.set_defaults(func=run)


def run(args) -> int:
    from gs_core.table import GainTable

    from tools.cli import UserError
    from tools.export_c import export_table

    table = GainTable.load(args.table)
    try:
        written = export_table(table, args.out, force=args.force, sources=not args.no_sources,
                               source=str(args.table), preview=args.preview)
    except OSError as e:
        raise UserError(f"cannot write {args.out}: {e.strerror or e}") from None
    what = ""
    if table.model_kind == "profile":
        n = table.model.n_delay
        what = (f", vehicle profile {table.profile.name!r}, delay {n} steps, "
                f"preview {'on' if args.preview else 'off'}")
    print(f"table {table.content_hash[:16]}: {table.control.upper()}, {table.n_sectors} sectors, "
          f"dt {table.dt:g} s{what}")
    for path in written:
        print(f"  wrote {path}")
    return 0
