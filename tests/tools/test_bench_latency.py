"""``gsq bench --only latency``'s flights, short: the MAVSDK client and ``gsq fly`` each fly a
real-time ``gsq vehicle`` and the vehicle times them (real processes, real UDP on 127.0.0.1).
No timing thresholds: only that the flights complete and the samples were answered and timed."""
from __future__ import annotations

import pytest

from tools.bench_latency import fly

pytestmark = pytest.mark.integration


def test_mavsdk_client_flies_and_is_timed(tmp_path):
    pytest.importorskip("mavsdk", reason="mavsdk (test extra) is not installed")
    r = fly(tmp_path, "mavsdk", ["mavsdk", "callback"], hover=1.0)
    assert r["outcome"] == "landed", r
    assert r["count"] >= 50 and r["median_us"] > 0, r
    assert r["unanswered"] + r["ambiguous"] < r["sent"] // 4, r


def test_gsq_fly_event_timing_is_timed(tmp_path):
    r = fly(tmp_path, "event", ["--timing", "event"], hover=1.0)
    assert r["outcome"] == "landed", r
    assert r["count"] >= 50 and r["median_us"] > 0 and r["client_latency_us"] > 0, r
