"""The vehicle's wire-latency figure (sim.vehicle.stats.WireLatency): the rules on their own,
then end to end: a pymavlink client that answers each position sample after a known sleep
must be measured at no less than that sleep (and not absurdly more), over real UDP."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sim.vehicle.stats import WireLatency
from tools.procs import free_udp_port, gsq_command, start_ready, stop_process


def test_first_setpoint_after_a_sample_answers_it():
    w = WireLatency()
    w.sent(1.0)
    w.answered(1.004)
    w.answered(1.006)          # a second setpoint answers nothing
    w.sent(2.0)
    w.sent(3.0)                # 2.0 superseded before any setpoint: unanswered
    w.answered(3.001)
    s = w.summary()
    assert s["count"] == 2 and s["sent"] == 3 and s["unanswered"] == 1
    assert s["median_us"] == pytest.approx(2500.0)
    assert s["max_us"] == pytest.approx(4000.0)


def test_ambiguous_and_cancelled_samples_are_not_timed():
    w = WireLatency()
    w.sent(1.0)
    w.sent(2.0, ambiguous=True)   # input was waiting: this sample and the open one
    w.answered(2.0001)
    assert w.summary()["count"] == 0 and w.ambiguous == 2 and w.unanswered == 0
    w.sent(3.0)
    w.cancel()                    # disarmed
    w.answered(3.5)
    assert w.summary()["count"] == 0 and w.summary()["median_us"] is None
    assert "none answered" in w.line()


def test_ring_keeps_the_newest():
    w = WireLatency(capacity=4)
    for k in range(10):
        w.sent(float(k))
        w.answered(k + 0.001 * k)
    assert w.count == 10
    assert w.values() == pytest.approx([0.006, 0.007, 0.008, 0.009])
    assert w.summary()["count"] == 4


@pytest.mark.integration
def test_a_client_that_sleeps_20_ms_is_measured_at_20_ms_or_more(tmp_path):
    delay = 0.020
    port = free_udp_port()
    cfg = tmp_path / "v.toml"
    # 10 Hz positions: each answer (20 ms later) comes before the next sample leaves
    cfg.write_text("[vehicle.rates]\nLOCAL_POSITION_NED = 10.0\n")
    ready, stats = tmp_path / "v.ready", tmp_path / "stats.json"
    with open(tmp_path / "v.out", "w") as log:
        veh = start_ready(gsq_command("vehicle", "--config", str(cfg), "--connect",
                                      f"udpout:127.0.0.1:{port}", "--ready-file", str(ready),
                                      "--stats-file", str(stats)), ready, log=log)
        try:
            r = subprocess.run([sys.executable, "-m", "tools.wire_echo", "--port", str(port),
                                "--delay", str(delay), "--duration", "3"],
                               capture_output=True, text=True, timeout=60, check=False,
                               stdin=subprocess.DEVNULL)
        finally:
            assert stop_process(veh) == 0
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["armed"] and out["answered"] >= 10
    w = json.loads(stats.read_text())["wire_latency"]
    assert w["count"] >= 10, w
    # not biased low: the sample left before the client read it, so the typical answer is no
    # earlier than the sleep (on a loaded machine a stalled client once answered a sample after
    # the next had left: a single 17.6 ms reading, so the median, not the minimum); the upper
    # bound is generous (a loaded machine), not a timing threshold
    assert w["median_us"] >= delay * 1e6, w
    assert w["median_us"] < (delay + 0.2) * 1e6, w
    exit_line = (tmp_path / "v.out").read_text()
    assert "wire latency median" in exit_line
