"""Fault injection (issue 13): every probe of :mod:`tools.fault_probes` (the table the tests in
``tests/mavbridge/test_fault_injection.py`` run), against the built-in vehicle on 127.0.0.1,
in one table: probe, fault, expected, observed outcome, held / unsafe; then "probes tried N,
held H, unsafe U" and, for each unsafe probe, the checks that failed. ``--quick`` runs the
same probes (each is already short)."""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

from tools.fault_probes import PROBES, run_probe


def run(args) -> list[dict]:
    rows = []
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="gsq-faults-") as d:
        for p in PROBES:
            r = run_probe(p, Path(d))
            rows.append({"probe": p.name, "fault": p.fault, "expected": p.expected,
                         "observed": r.outcome if r.rc is None else f"{r.outcome} ({r.rc})",
                         "held": r.held, "known_bug": p.xfail, "wall_s": round(r.wall_s, 1),
                         "failed": r.failed, "notes": r.notes})
    wall = time.monotonic() - t0
    print("| probe | fault | expected | observed (exit) | result | s |")
    print("|---|---|---|---|---|---:|")
    for w in rows:
        res = "held" if w["held"] else ("UNSAFE (known bridge bug)" if w["known_bug"] else "UNSAFE")
        print(f"| {w['probe']} | {w['fault']} | {w['expected']} | {w['observed']} | {res} "
              f"| {w['wall_s']:.1f} |")
    held = sum(w["held"] for w in rows)
    print(f"\nprobes tried {len(rows)}, held {held}, unsafe {len(rows) - held} ({wall:.0f} s)")
    for w in rows:
        if not w["held"]:
            print(f"- {w['probe']}: " + "; ".join(f"{n}: {d}" if d else n for n, d in w["failed"]))
    return rows
