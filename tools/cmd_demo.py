"""``gsq demo``: the main job. Starts ``gsq vehicle`` (the built-in simulated quadcopter) and
``gsq fly`` as two processes on loopback, takes off, flies the thesis' Lissajous (5.2: yaw
tangent to the path, z steps of 2 -> 4 -> 8 m at 10 s and 20 s, raised: the thesis starts at
0 m, which is the ground here), lands, prints the metrics (with the touchdown speed and the
tilt command's verdict on sustained oscillation) and writes a plot; then ends both processes.

``--fast`` runs the vehicle in lockstep (simulated time advances one control period per
setpoint) and the bridge in event timing: deterministic and faster than real time.
"""
from __future__ import annotations

import json
import subprocess
import tempfile
from pathlib import Path

from tools.procs import free_udp_port, gsq_command, start_ready, stop_process

DEMO_SCENARIO = ["--scenario", "lissajous", "--set", "z_levels=[2.0, 4.0, 8.0]",
                 # the built-in vehicle flies like PX4 (its default inner loop): design for it
                 "--vehicle-profile", "gsq-vehicle-px4", "--feedforward"]


def register(sub) -> None:
    p = sub.add_parser("demo", help="fly the Lissajous against the built-in vehicle (two processes)",
                       description=__doc__)
    p.add_argument("--out", default="out", help="folder for metrics, plot and logs (default out)")
    p.add_argument("--fast", action="store_true", help="lockstep: faster than real time")
    p.add_argument("--port", type=int, default=0, help="UDP port (default: a free one)")
    p.add_argument("--scheduler", default="sector", choices=("fixed", "switch", "sector", "interp", "exact"))
    p.add_argument("--timeout", type=float, default=300.0, help="give up after this many seconds")
    p.add_argument("extra", nargs="*", help="further options for gsq fly (after --)")
    p.set_defaults(func=run)


def run(args) -> int:
    from tools.cli import UserError

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    port = args.port or free_udp_port()
    with tempfile.TemporaryDirectory() as tmp:
        ready = Path(tmp) / "vehicle.ready"
        vcmd = gsq_command("vehicle", "--connect", f"udpin:127.0.0.1:{port}", "--ready-file", str(ready),
                           "--log", str(out / "vehicle.tlog"), *(["--lockstep"] if args.fast else []))
        fcmd = gsq_command("fly", "--connect", f"udpout:127.0.0.1:{port}", *DEMO_SCENARIO,
                           "--scheduler", args.scheduler, "--control", "pi",
                           "--json", str(out / "demo.json"), "--plot", str(out / "demo.png"),
                           "--log", str(out / "flight"), *(["--timing", "event"] if args.fast else []),
                           *args.extra)
        print(f"gsq demo: vehicle on udp 127.0.0.1:{port}{' (lockstep)' if args.fast else ''}", flush=True)
        with open(out / "vehicle.out", "w") as vlog:
            try:
                vehicle = start_ready(vcmd, ready, log=vlog)
            except RuntimeError as e:
                raise UserError(f"{e}; see {out / 'vehicle.out'}") from None
            fly = None
            try:
                fly = subprocess.Popen(fcmd)
                try:
                    rc = fly.wait(args.timeout)
                except subprocess.TimeoutExpired:
                    raise UserError(f"the flight did not finish within {args.timeout:.0f} s") from None
            finally:
                if fly is not None:
                    stop_process(fly)
                stop_process(vehicle)
    metrics_file = out / "demo.json"
    if not metrics_file.exists():
        raise UserError(f"gsq fly exited with code {rc} without metrics")
    m = json.loads(metrics_file.read_text())
    rows = [("outcome", m["outcome"]), ("rmse_pos_m", m["rmse_pos_m"]), ("max_pos_err_m", m["max_pos_err_m"]),
            ("rmse_z_m", m["rmse_z_m"]), ("rmse_yaw_rad", m["rmse_yaw_rad"]), ("switches", m["switches"]),
            ("u_peak", m["u_peak"]), ("latency_us_median", m["latency_us_median"]),
            ("latency_us_p99", m["latency_us_p99"]), ("realtime_factor", m["realtime_factor"]),
            ("touchdown_speed_mps", m["touchdown_speed_mps"]),
            ("tilt command", (m.get("tilt_oscillation") or {}).get("reason", "-"))]
    print("\n| metric | value |\n|---|---|")
    for k, v in rows:
        if isinstance(v, float):
            v = f"{v:.4g}"
        elif isinstance(v, list):
            v = ", ".join(f"{x:.3g}" for x in v if x is not None)
        print(f"| {k} | {v} |")
    print(f"\nwrote {out / 'demo.json'}, {out / 'demo.png'}, {out / 'flight.tlog'}, {out / 'flight.csv'}")
    return rc
