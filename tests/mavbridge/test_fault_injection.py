"""Fault injection (issue 13): the probes of :mod:`tools.fault_probes` against the built-in
vehicle, each asserting the safe outcome. The same table is what ``gsq bench --only faults``
runs; this file adds nothing to it but pytest's bookkeeping.

Each probe starts its own ``gsq vehicle`` and ``gsq fly`` (and a proxy, an observer on the
vehicle's GCS endpoint, a junk flooder) on 127.0.0.1 only, bounds every wait, and ends all of
it by handle before it returns. A probe that shows a known bridge bug is ``xfail(strict=True)``
with the bug as the reason (:attr:`tools.fault_probes.Probe.xfail`): it must keep failing until
the bridge is fixed, then the mark must go.
"""
from __future__ import annotations

import pytest

from tools.fault_probes import PROBES, run_probe

pytestmark = pytest.mark.integration


def _params() -> list:
    return [pytest.param(p, id=p.name,
                         marks=[pytest.mark.xfail(strict=True, reason=p.xfail)] if p.xfail else [])
            for p in PROBES]


@pytest.mark.parametrize("probe", _params())
def test_fault_is_survived_safely(probe, tmp_path):
    r = run_probe(probe, tmp_path)
    assert r.held, r.report()


def test_the_probe_table_is_complete_and_unique():
    names = [p.name for p in PROBES]
    assert len(names) == len(set(names))
    for needed in ("kill-vehicle-rate", "kill-vehicle-event", "downlink-lost", "vehicle-sigstop",
                   "position-lost", "position-lost-hover-0.42", "position-lost-ardupilot", "kill-bridge",
                   "position-jump", "position-1e30", "future-timestamp", "two-bridges",
                   "ref-below-ground", "ref-too-fast", "ref-lissajous-z0", "hover-0.42",
                   "hover-0.47", "junk-flood", "sigterm-before-connect", "sigint-handshake",
                   "sigint-in-flight", "sigint-twice"):
        assert needed in names
