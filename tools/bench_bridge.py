"""Bridge benchmarks, side by side in one run:

- the bare pymavlink round trip on loopback (encode + send + receive + parse of a
  LOCAL_POSITION_NED one way and a SET_ATTITUDE_TARGET back), the floor any bridge pays;
- the bridge's telemetry-to-setpoint latency (arrival of the position sample used by a step to
  its setpoint leaving), flying ``gsq vehicle`` in lockstep with event timing, and in real time;
- the fixed-rate loop's period jitter at 100 Hz and 250 Hz against a real-time vehicle.
"""
from __future__ import annotations

import json
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from tools.procs import free_udp_port, gsq_command, start_ready, stop_process


def pymavlink_round_trip(n: int) -> dict:
    import mavwire  # noqa: F401  (selects MAVLink 2)
    from pymavlink import mavutil

    port = free_udp_port()
    a = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
    b = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=191)
    b.mav.heartbeat_send(18, 8, 0, 0, 4)  # a learns b's address
    t_end = time.monotonic() + 5
    while a.recv_msg() is None and time.monotonic() < t_end:
        time.sleep(0.001)
    ts = []
    for k in range(n):
        t0 = time.perf_counter_ns()
        a.mav.local_position_ned_send(k, 1.0, 2.0, -3.0, 0.0, 0.0, 0.0)
        msg = None
        while msg is None:
            msg = b.recv_msg()
        b.mav.set_attitude_target_send(k, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5)
        back = None
        while back is None:
            back = a.recv_msg()
        ts.append(time.perf_counter_ns() - t0)
    a.close()
    b.close()
    us = np.array(ts[20:]) / 1000.0
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99))}


def fly_once(tmp: Path, *, lockstep: bool, timing: str, rate: float = 100.0, mission=("hover", "3")) -> dict:
    port = free_udp_port()
    ready = tmp / f"v{port}.ready"
    extra_v = ["--lockstep", "--lockstep-period", str(1.0 / rate)] if lockstep else []
    with open(tmp / f"v{port}.out", "w") as log:
        veh = start_ready(gsq_command("vehicle", "--connect", f"udpin:127.0.0.1:{port}",
                                      "--ready-file", str(ready), *extra_v), ready, log=log)
        try:
            out = tmp / f"f{port}.json"
            cmd = gsq_command("fly", "--connect", f"udpout:127.0.0.1:{port}", "--timing", timing,
                              "--scenario", mission[0], "--set", f"duration={mission[1]}",
                              "--climb-rate", "2", "--descent-rate", "1", "--json", str(out))
            if rate != 100.0:
                cfg = tmp / f"c{port}.toml"
                cfg.write_text(f"[design]\ndt = {1.0 / rate}\n[bridge]\nrate_hz = {rate}\n")
                cmd += ["--config", str(cfg)]
            subprocess.run(cmd, capture_output=True, timeout=300, check=False)
            return json.loads(out.read_text())
        finally:
            stop_process(veh)


def run(args) -> list[dict]:
    quick = getattr(args, "quick", False)
    rt = pymavlink_round_trip(300 if quick else 2000)
    rows = [{"what": "pymavlink round trip (encode+send+recv+parse, both ways)", **rt}]
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for name, kw in (("bridge latency, lockstep vehicle, event timing", dict(lockstep=True, timing="event")),
                         ("bridge latency, real-time vehicle, event timing", dict(lockstep=False, timing="event")),
                         ("bridge latency, real-time vehicle, 100 Hz loop", dict(lockstep=False, timing="rate"))):
            m = fly_once(tmp, **kw)
            rows.append({"what": name, "median_us": m["latency_us_median"], "p99_us": m["latency_us_p99"],
                         "outcome": m["outcome"]})
        for rate in ((100.0,) if quick else (100.0, 250.0)):
            m = fly_once(tmp, lockstep=False, timing="rate", rate=rate)
            rows.append({"what": f"loop period jitter at {rate:.0f} Hz (|actual - scheduled| start)",
                         "median_us": m["period_jitter_us_median"], "p99_us": m["period_jitter_us_p99"],
                         "outcome": m["outcome"], "overruns": m["overruns"]})
    base = rows[0]["median_us"]
    print("| measurement | median us | p99 us | median / pymavlink round trip |")
    print("|---|---:|---:|---:|")
    for r in rows:
        med, p99 = r["median_us"], r["p99_us"]
        ratio = "" if med is None or "jitter" in r["what"] else f"{med / base:.1f}x"
        print(f"| {r['what']} | {med if med is None else round(med)} | {p99 if p99 is None else round(p99)} | {ratio} |")
    return rows
