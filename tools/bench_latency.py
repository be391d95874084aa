"""Wire latency timed at the vehicle: ``gsq fly`` (both timing modes) against MAVSDK, one run.

The wire latency of a controller is the time from a position sample (LOCAL_POSITION_NED)
leaving the vehicle to the first accepted SET_ATTITUDE_TARGET after it reaching the vehicle,
measured by ``gsq vehicle`` itself on its monotonic clock (:class:`sim.vehicle.stats.WireLatency`,
written to its ``--stats-file``): the whole loop a user sees, both directions of the link and
the controller's process included, the same stopwatch for every controller.

Flights, one after the other, each on a fresh ``gsq vehicle`` with the same configuration
(PX4 personality, real time, ``--connect udpout:127.0.0.1:PORT``, position at 50 Hz):

- ``gsq fly`` (default ``--timing rate``) and ``gsq fly --timing event``: the hover scenario
  (take-off, ``--set duration=`` hover, landing);
- the floor, ``tools/wire_echo.py``: a raw socket answering each datagram that carries a
  position with a pre-encoded setpoint (armed on the ground, up to 8 s): the kernel, both
  wake-ups and the vehicle's own reading, no controller;
- ``tools/mavsdk_client.py`` (MAVSDK 4.x, the test extra), answering each position sample with
  an attitude setpoint from MAVSDK's telemetry callback (``--api callback``, the fastest path
  MAVSDK offers) and, unless ``--quick``, through ``mavsdk.asyncio`` (``--api asyncio``);
  same take-off, hover time and landing.

Samples count while the vehicle is armed. Printed: median and p99 per flight and the ratio
MAVSDK (callback) median / this flight's median; the target of issue 13 item 7 is a ratio of at
least 2 for ``gsq fly``.
"""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

from tools.procs import free_udp_port, gsq_command, start_ready, stop_process

HOVER_S = 10.0
QUICK_HOVER_S = 3.0


def _vehicle(tmp: Path, tag: str, extra=()):
    port = free_udp_port()
    ready, stats = tmp / f"{tag}.ready", tmp / f"{tag}.stats.json"
    log = open(tmp / f"{tag}.vehicle.out", "w")
    proc = start_ready(gsq_command("vehicle", "--connect", f"udpout:127.0.0.1:{port}",
                                   "--ready-file", str(ready), "--stats-file", str(stats),
                                   *extra),
                       ready, log=log)
    return proc, port, stats, log


def fly(tmp: Path, tag: str, client: list[str], *, hover: float, vehicle_args=()) -> dict:
    """One flight: a fresh vehicle, ``gsq fly`` (``client`` = its extra flags) or MAVSDK
    (``client`` = ``["mavsdk", API]``); returns the vehicle's wire latency and the client's
    outcome; ``vehicle_args``: extra ``gsq vehicle`` flags."""
    veh, port, stats, log = _vehicle(tmp, tag, vehicle_args)
    res: dict = {}
    try:
        out = tmp / f"{tag}.json"
        if client[:1] == ["echo"]:
            cmd = [sys.executable, "-m", "tools.wire_echo", "--port", str(port),
                   "--duration", str(min(hover, 8.0))]
        elif client[:1] == ["mavsdk"]:
            cmd = [sys.executable, "-m", "tools.mavsdk_client", "--port", str(port),
                   "--api", client[1], "--hover", str(hover), "--json", str(out)]
        else:
            cmd = gsq_command("fly", "--connect", f"udpin:127.0.0.1:{port}", *client,
                              "--scenario", "hover", "--set", f"duration={hover:g}",
                              "--climb-rate", "2", "--descent-rate", "1", "--json", str(out))
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=hover + 120,
                           check=False, stdin=subprocess.DEVNULL)
        try:
            m = json.loads(out.read_text() if out.exists() else r.stdout.strip().splitlines()[-1])
        except (OSError, ValueError, IndexError):
            m = {}
        if client[:1] == ["echo"]:
            res["outcome"] = "disarmed (on the ground)" if m.get("disarmed") else f"failed (rc {r.returncode})"
            res["client_latency_us"] = None
        elif client[:1] == ["mavsdk"]:
            res["outcome"] = "landed" if m.get("ok") else f"failed (rc {r.returncode})"
            res["client_latency_us"] = None
        else:
            res["outcome"] = m.get("outcome", f"no JSON (rc {r.returncode})")
            res["client_latency_us"] = m.get("latency_us_median")
        if r.returncode != 0:
            res["stderr"] = (r.stderr or "")[-2000:]
    finally:
        stop_process(veh)
        log.close()
    try:
        res.update(json.loads(stats.read_text())["wire_latency"])
    except (OSError, ValueError, KeyError):
        res.update(count=0, median_us=None, p99_us=None)
    return res


def _fmt(v, nd=0):
    return "-" if v is None else f"{v:.{nd}f}"


def run(args) -> list[dict]:
    quick = getattr(args, "quick", False)
    hover = QUICK_HOVER_S if quick else HOVER_S
    try:
        import mavsdk  # noqa: F401
        have_mavsdk = True
    except ImportError:
        have_mavsdk = False
    flights = [("floor: pymavlink echo of a pre-encoded setpoint (on the ground)", "floor", ["echo"]),
               ("gsq fly (default timing: rate)", "rate", []),
               ("gsq fly --timing event", "event", ["--timing", "event"])]
    if have_mavsdk:
        flights.append(("MAVSDK 4.1 offboard, telemetry callback", "mavsdk", ["mavsdk", "callback"]))
        if not quick:
            flights.append(("MAVSDK 4.1 offboard, mavsdk.asyncio", "mavsdk-asyncio",
                            ["mavsdk", "asyncio"]))
    else:
        print("(mavsdk is not installed: pip install -e '.[test]'; MAVSDK rows skipped)")
    rows = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for name, tag, client in flights:
            r = fly(tmp, tag, client, hover=hover)
            rows.append({"what": name, "tag": tag, **r})
    ref = next((r["median_us"] for r in rows if r["tag"] == "mavsdk"), None)
    print(f"wire latency timed at gsq vehicle (position sample leaving -> first setpoint "
          f"arriving), real-time vehicle, hover {hover:g} s, samples while armed:")
    print("| controller | median us | p99 us | timed | unanswered | ambiguous | "
          "bridge's own median us | MAVSDK / this (median) | outcome |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for r in rows:
        med = r.get("median_us")
        ratio = f"{ref / med:.2f}x" if ref and med else "-"
        r["mavsdk_over_this"] = ref / med if ref and med else None
        print(f"| {r['what']} | {_fmt(med)} | {_fmt(r.get('p99_us'))} | {r.get('count', 0)} | "
              f"{r.get('unanswered', '-')} | {r.get('ambiguous', '-')} | "
              f"{_fmt(r.get('client_latency_us'))} | {ratio} | {r['outcome']} |")
    if ref:
        for r in rows:
            if r["tag"] in ("rate", "event") and r.get("mavsdk_over_this") is not None:
                met = "met" if r["mavsdk_over_this"] >= 2.0 else "not met"
                print(f"target (issue 13.7): {r['what']} median >= 2x lower than MAVSDK's: "
                      f"{r['mavsdk_over_this']:.2f}x, {met}")
    for r in rows:
        if r.get("stderr"):
            print(f"({r['what']}: stderr tail: {r['stderr'][-300:]!r})")
    return rows
