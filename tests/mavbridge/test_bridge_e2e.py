"""End to end over real UDP on 127.0.0.1: ``gsq fly`` and ``gsq vehicle`` as separate processes.

The vehicle runs in lockstep and the bridge in event timing, so each flight is deterministic
and faster than real time. The bounds come from the offline simulation of the same scenario
(same core, same table) plus what the vehicle adds (an attitude loop and motor lag instead of
the thesis' direct angular accelerations).
"""
from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest

from tools.procs import free_udp_port, gsq_command, start_ready, stop_process

pytestmark = pytest.mark.integration


@pytest.fixture
def vehicle(tmp_path):
    """Start ``gsq vehicle`` (lockstep by default); yields a function taking extra args."""
    procs = []

    def start(*extra, lockstep=True):
        port = free_udp_port()
        ready = tmp_path / f"vehicle-{port}.ready"
        cmd = gsq_command("vehicle", "--connect", f"udpin:127.0.0.1:{port}", "--ready-file", str(ready),
                          *(["--lockstep"] if lockstep else []), *extra)
        log = open(tmp_path / f"vehicle-{port}.out", "w")
        procs.append((start_ready(cmd, ready, log=log), log))
        return port

    yield start
    for proc, log in procs:
        stop_process(proc)
        log.close()


def fly(tmp_path, port, *args, timeout=240, profile="auto"):
    """Run ``gsq fly`` to the end; returns (exit code, metrics dict, stdout). ``profile``: the
    vehicle profile the bridge designs for ("auto": the one identified on ``gsq vehicle`` with
    the handshake's autopilot, as the vehicle's default inner loop is that autopilot's; None:
    the thesis model)."""
    out = tmp_path / f"fly-{port}.json"
    if profile == "auto":
        profile = "gsq-vehicle-ardupilot" if "ardupilot" in args else "gsq-vehicle-px4"
    cmd = gsq_command("fly", "--connect", f"udpout:127.0.0.1:{port}", "--timing", "event",
                      "--json", str(out), "--log", str(tmp_path / f"flight-{port}"), *args,
                      *(["--vehicle-profile", profile] if profile else []))
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    m = json.loads(out.read_text()) if out.exists() else {}
    return p.returncode, m, p.stdout + p.stderr


def offline(scenario: str, *, scheduler="sector", **over):
    """The offline simulation of the same mission (PI, output feedback)."""
    from gs_core.config import Config
    from gs_core.controller import Controller
    from gs_core.design import build_table
    from gs_core.reference import make_scenario
    from sim.closed_loop import simulate
    from sim.metrics import metrics

    table, _ = build_table(Config())
    ctl = Controller(table, feedback="output", scheduler=scheduler)
    res = simulate(ctl, make_scenario(scenario, **over))
    return metrics(res)


def test_helix_pi_output_sector_tracks_like_the_offline_simulation(tmp_path, vehicle):
    port = vehicle()
    rc, m, out = fly(tmp_path, port, "--scenario", "helix", "--scheduler", "sector", "--control", "pi")
    assert rc == 0, out
    assert m["outcome"] == "landed" and m["disarmed"]
    ref = offline("helix")
    assert m["rmse_pos_m"] < 1.5 * ref["rmse_pos_m"] + 0.3, (m["rmse_pos_m"], ref["rmse_pos_m"])
    assert m["rmse_yaw_rad"] < 0.2
    assert m["switches"] >= 60  # six yaw turns through twelve sectors


def test_lissajous_pi_output_sector(tmp_path, vehicle):
    port = vehicle()
    rc, m, out = fly(tmp_path, port, "--scenario", "lissajous", "--set", "z_levels=[2.0, 4.0, 8.0]",
                     "--scheduler", "sector", "--control", "pi")
    assert rc == 0, out
    ref = offline("lissajous", z_levels=(2.0, 4.0, 8.0))
    assert m["outcome"] == "landed"
    assert m["rmse_pos_m"] < 1.5 * ref["rmse_pos_m"] + 0.3, (m["rmse_pos_m"], ref["rmse_pos_m"])


def _mission_rows(path):
    import csv

    with open(path, newline="") as fh:
        return [r for r in csv.DictReader(fh) if r["phase"] == "mission"]


def test_the_run_in_leg_and_the_shaped_height_steps_of_the_plan(tmp_path, vehicle):
    """A shortened Lissajous (15 s, 4 m height steps at 5 s and 10 s) with feed-forward, three
    flights: the default plan, one without the run legs (--run-accel 0) and one with the height
    steps as they are (--step-accel 0); docs/bridge.md.

    The Lissajous starts at 5 m/s: with the run-in the vehicle arrives on its first state,
    without it the reference's velocity jumps from rest and the vehicle lags metres behind for
    seconds. Flown as they are, the height steps drive the thrust bang-bang between its limits;
    as the plan's centred transitions it stays inside them, and the height error scored against
    the steps (the CSV's ref_z) is smaller, not larger."""
    ports = vehicle(), vehicle(), vehicle()
    args = ("--scenario", "lissajous", "--set", "z_levels=[2.0, 6.0, 10.0]", "--set", "z_times=[5.0, 10.0]",
            "--set", "duration=15", "--feedforward")
    runs = [fly(tmp_path, p, *args, *extra) for p, extra in
            zip(ports, ((), ("--run-accel", "0"), ("--step-accel", "0")))]
    for rc, m, out in runs:
        assert rc == 0 and m["outcome"] == "landed", out
    (_, plan, _), (_, jump, _), (_, steps, _) = runs
    rows, _, rows0 = (_mission_rows(tmp_path / f"flight-{p}.csv") for p in ports)
    # the run-in
    xy = lambda m: float(np.hypot(m["rmse_x_m"], m["rmse_y_m"]))
    assert xy(plan) < 0.4 * xy(jump), (xy(plan), xy(jump))
    assert xy(plan) < 0.3
    assert "runin" in (tmp_path / f"flight-{ports[0]}.csv").read_text()
    # the height steps
    u1, u1_0 = (np.array([float(r["u1"]) for r in rs]) for rs in (rows, rows0))
    g = 9.80665
    at_limit = lambda u: int(np.sum((u > 1.99 * g) | (u < 0.31 * g)))   # 2 g and the 0.3 g floor
    assert at_limit(u1_0) > 100 and at_limit(u1) == 0, (at_limit(u1_0), u1.min(), u1.max())
    assert u1.min() > 0.45 * g
    # scored against the steps in both logs; the flown reference differs only in the shaped one
    for rs in (rows, rows0):
        assert {float(r["ref_z"]) for r in rs} <= {2.0, 6.0, 10.0}
    assert any(float(r["plan_z"]) not in (2.0, 6.0, 10.0) for r in rows)
    assert plan["rmse_z_m"] < 0.6 * steps["rmse_z_m"], (plan["rmse_z_m"], steps["rmse_z_m"])
    assert xy(plan) < xy(steps), (xy(plan), xy(steps))


def test_a_wandering_height_estimate_like_px4_sihs_still_lands_gently(tmp_path, vehicle):
    """gsq vehicle --height-error 0.35,6 (PX4 SIH's EKF height error: 0.31-0.39 m std, 1/e in
    5.6-6.9 s, docs/vehicle.md): the reported height wanders from the true one, so the
    vehicle meets the ground while its estimate says it is 0.6 m below the take-off ground.
    The bridge still lands and disarms, and the check of its own tlog passes."""
    from mavbridge.outcome_check import check_flight

    port = vehicle("--height-error", "0.35,6", "--seed", "2")
    rc, m, out = fly(tmp_path, port, "--scenario", "circle-tangent", "--feedforward")
    assert rc == 0 and m["outcome"] == "landed", out
    facts = check_flight(tmp_path / f"flight-{port}.tlog", tmp_path / f"flight-{port}.csv")
    assert facts.ok, facts.problems
    assert facts.touchdown_speed_mps < 1.0
    # the error was there: without it the noise-free vehicle reports exactly the ground
    assert abs(facts.final_height_m) > 0.03, facts.final_height_m


def test_the_take_off_starts_from_the_position_estimate_at_the_first_step(tmp_path, vehicle):
    """The default vehicle's position estimate wanders on the ground (PX4 SIH's EKF) while the
    handshake runs: the plan checked at connect has a stale ground and start. The spool and take-off
    start from the estimate at the flight's first step (mavbridge.ground_offset); held at the
    stale ground, the thesis design lifted the vehicle off for an instant and PX4's land
    detector disarmed it 2 s later ("the vehicle disarmed itself")."""
    import csv
    import re

    port = vehicle()
    rc, m, out = fly(tmp_path, port, "--scenario", "hover", "--set", "duration=2", profile=None)
    assert rc == 0 and m["outcome"] == "landed", out
    at_connect = [float(v) for v in re.search(r"position \((\S+), (\S+), (\S+)\) m ENU", out).groups()]
    with open(tmp_path / f"flight-{port}.csv") as f:
        first = next(csv.DictReader(f))
    for k, (c, tol) in enumerate(zip("xyz", (0.006, 0.006, 0.005))):  # x, y printed to 0.01 m
        e0 = float(first[f"meas_{c}"])
        assert abs(e0 - at_connect[k]) > 0.02, (c, e0, at_connect)       # the estimate did move
        assert abs(float(first[f"plan_{c}"]) - e0) < tol, (c, first[f"plan_{c}"], e0)


def test_a_ground_estimate_that_moved_too_far_refuses_the_take_off_and_disarms(tmp_path, vehicle):
    """A height estimate wandering by metres within a second (--height-error 3,1) moves more
    than 0.5 m between the plan's check and the first step: the take-off is refused on the
    ground, the vehicle disarmed (the disarm retried until its HEARTBEAT shows it), exit 2."""
    port = vehicle("--height-error", "3,1", "--seed", "1")
    rc, m, out = fly(tmp_path, port, "--scenario", "hover", "--set", "duration=2", profile=None)
    assert rc == 2 and "take-off refused: the height estimate moved" in out, out
    assert "disarmed on the ground" in out and m["outcome"] == "aborted" and m["disarmed"], (out, m)


def test_fixed_gain_does_worse_than_scheduled_on_the_tangent_circle(tmp_path, vehicle):
    port_a, port_b = vehicle(), vehicle()
    _, sched, out_s = fly(tmp_path, port_a, "--scenario", "circle-tangent", "--scheduler", "sector")
    rc_f, fixed, out_f = fly(tmp_path, port_b, "--scenario", "circle-tangent", "--scheduler", "fixed",
                             "--control", "pi")
    assert sched["outcome"] == "landed", out_s
    # the fixed gain either loses the vehicle (failsafe) or tracks far worse
    worse = fixed.get("outcome") != "landed" or fixed["max_pos_err_m"] > 2 * sched["max_pos_err_m"]
    assert worse, (fixed, sched)


def test_noise_loss_and_latency_stay_within_bounds(tmp_path, vehicle):
    """Faults are wall-clock phenomena: a real-time vehicle and the fixed-rate loop."""
    port = vehicle("--noise", "0.02,0.01", "--loss-in", "0.1", "--loss-out", "0.1",
                   "--latency", "0.02", "--seed", "3", lockstep=False)
    rc, m, out = fly(tmp_path, port, "--timing", "rate", "--scenario", "circle-tangent",
                     "--set", "duration=10", "--climb-rate", "2", "--descent-rate", "1")
    assert rc == 0, out
    clean = offline("circle-tangent", duration=10)
    # stated bound: position RMSE within 0.5 m of the clean offline run, yaw RMSE < 0.15 rad
    assert m["rmse_pos_m"] < clean["rmse_pos_m"] + 0.5, (m["rmse_pos_m"], clean["rmse_pos_m"])
    assert m["rmse_yaw_rad"] < 0.15
    assert m["link_stats"]["rx_ok"] > 0


def test_repeatable_in_lockstep(tmp_path, vehicle):
    """Lockstep makes a closed-loop flight over UDP repeatable: the same outcome and the same
    tracking. Not row for row: the handshake's length on the ground depends on wall-clock
    HEARTBEATs, and with it the phase of the vehicle's 50 Hz position stream against the first
    control tick (which ticks get a new sample), a difference that decays in flight; and the
    touchdown is found when the vehicle has stood still for 0.5 s, so the flights may end a
    step or two apart."""
    runs = []
    for _ in range(2):
        port = vehicle()
        rc, m, out = fly(tmp_path, port, "--scenario", "step", "--set", "duration=4")
        assert rc == 0, out
        runs.append((m, np.loadtxt(tmp_path / f"flight-{port}.csv", delimiter=",", skiprows=1,
                                   usecols=range(3, 41))))
    (ma, a), (mb, b) = runs
    assert ma["outcome"] == mb["outcome"] == "landed"
    assert abs(ma["rmse_pos_m"] - mb["rmse_pos_m"]) < 1e-2, (ma["rmse_pos_m"], mb["rmse_pos_m"])
    assert abs(ma["max_pos_err_m"] - mb["max_pos_err_m"]) < 2e-2
    assert abs(a.shape[0] - b.shape[0]) <= 5, (a.shape, b.shape)
    # the last 0.3 s (at rest on the ground: the bridge disarms after 0.5 s standing still
    # there): the same to float32-telemetry precision at the same vehicle times (the estimate
    # error moves by about 1 cm per 0.1 s, so the rows of flights that end a step apart differ)
    ta, tb = a[-30:, 5], b[-30:, 5]
    common = np.intersect1d(ta, tb)
    assert common.size >= 10, (ta, tb)
    ia = [int(np.nonzero(ta == t)[0][0]) for t in common]
    ib = [int(np.nonzero(tb == t)[0][0]) for t in common]
    assert np.max(np.abs(a[-30:][ia, 1:4] - b[-30:][ib, 1:4])) < 1e-3


def test_tilt_command_oscillation_verdict_on_a_clean_and_an_oscillating_flight(tmp_path, vehicle):
    """The verdict of gs_core.spectrum in the metrics JSON and the printed summary: the thesis
    table on the built-in vehicle's ideal attitude loop does not oscillate; behind a slow,
    lightly damped attitude loop (wn 6 rad/s, zeta 0.2 instead of 25 rad/s, 0.8) the same
    table oscillates at about 0.6 Hz (+-6 deg) and still lands. Lockstep: deterministic, about
    10 s each (the real-time --latency 0.2 flight of docs/bridge.md oscillates the same way).
    At zeta 0.3 it oscillated only while the plan's reference jumped to the circle's speed at
    the mission's start; with the run-in leg it stays below 3 deg there."""
    cfg = tmp_path / "slow-attitude.toml"
    cfg.write_text('[vehicle]\ninner_loop = "ideal"\natt_wn = 6.0\natt_zeta = 0.2\n')
    verdicts = {}
    for name, extra in (("clean", ("--inner-loop", "ideal")), ("slow", ("--config", str(cfg)))):
        port = vehicle(*extra)
        rc, m, out = fly(tmp_path, port, "--scenario", "circle-tangent", "--set", "duration=12",
                         *(["--plot", str(tmp_path / "slow.png")] if name == "slow" else []), profile=None)
        assert rc == 0, out
        v = m["tilt_oscillation"]
        assert f"tilt command: {v['reason']}" in out
        verdicts[name] = v
    assert verdicts["clean"]["oscillation"] is False, verdicts
    slow = verdicts["slow"]
    assert slow["oscillation"] is True and 0.3 <= slow["freq_hz"] <= 1.0 and slow["amp_deg"] > 5.0, verdicts
    assert (tmp_path / "slow.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_telemetry_lost_mid_flight_hands_over_to_the_autopilot_which_lands(tmp_path, vehicle):
    from tools.faultproxy import FaultProxy

    vport = vehicle()
    dropped = [0]
    cut = [False]

    def to_bridge(pkt, msg):  # position telemetry stops for good during the climb to 2 m
        cut[0] = cut[0] or proxy.altitude > 1.5
        if cut[0] and msg is not None and msg.get_type() in ("LOCAL_POSITION_NED", "ODOMETRY"):
            dropped[0] += 1
            return None
        return pkt

    proxy = FaultProxy(vport, to_bridge=to_bridge)
    try:
        rc, m, out = fly(tmp_path, proxy.port, "--scenario", "hover", "--set", "duration=30")
    finally:
        proxy.close()
    assert dropped[0] > 0
    assert rc == 3, out
    assert m["outcome"] == "failsafe-landed" and "stale" in m["failsafe_reason"]
    assert m["failsafe_kind"] == "stale" and m["handover_stage"] == "landing"
    assert m["disarmed"]
    assert m["touchdown_speed_mps"] is None  # no position telemetry: the touchdown is not observed
    assert "handing the vehicle to the autopilot" in out
    assert m["duration_s"] < 10  # it did not fly the 30 s hover
    from pymavlink import mavutil

    assert proxy.armed is False  # the vehicle's own HEARTBEAT
    assert proxy.landed_state == mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND


def test_signed_flight_ignores_a_third_partys_unsigned_setpoints(tmp_path):
    import threading
    import time

    import mavwire  # noqa: F401  (selects MAVLink 2)
    from pymavlink import mavutil

    key = tmp_path / "key"
    key.write_text("8f" * 32 + "\n")
    port = free_udp_port()
    ready = tmp_path / "v.ready"
    with open(tmp_path / "v.out", "w") as log:
        proc = start_ready(gsq_command("vehicle", "--connect", f"udpin:127.0.0.1:{port}", "--lockstep",
                                       "--signing-key", str(key), "--ready-file", str(ready)), ready, log=log)
        stop = threading.Event()
        sent = [0]

        def attacker():  # unsigned full-thrust setpoints: bounded in count and time
            c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=7, source_component=1)
            t_end = time.monotonic() + 20
            while not stop.is_set() and sent[0] < 400 and time.monotonic() < t_end:
                c.mav.set_attitude_target_send(0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 1.0)
                sent[0] += 1
                time.sleep(0.02)
            c.close()

        th = threading.Thread(target=attacker, daemon=True)
        try:
            th.start()
            rc, m, out = fly(tmp_path, port, "--scenario", "hover", "--set", "duration=3",
                             "--signing-key", str(key))
        finally:
            stop.set()
            th.join(5)
            stop_process(proc)
    assert rc == 0, out
    assert m["outcome"] == "landed" and m["max_pos_err_m"] < 0.5  # unaffected by the attacker
    stats = (tmp_path / "v.out").read_text()
    assert sent[0] > 20
    import re

    rejected = re.search(r"rejected (\d+) \(([^)]*)\)", stats)
    assert rejected and int(rejected.group(1)) >= sent[0] * 0.5, stats
    assert "unsigned" in rejected.group(2), stats


def test_ardupilot_profile_refuses_without_guid_options_bit_3(tmp_path, vehicle):
    port = vehicle("--autopilot", "ardupilot")
    rc, m, out = fly(tmp_path, port, "--profile", "ardupilot",
                     "--scenario", "hover", "--set", "duration=2", timeout=60)
    assert rc == 2 and "GUID_OPTIONS" in out and "bit 3" in out, out


def test_ardupilot_profile_flies_guided_nogps(tmp_path, vehicle):
    cfg = tmp_path / "ap.toml"
    cfg.write_text("[vehicle]\nguid_options = 8\n")
    port = vehicle("--autopilot", "ardupilot", "--config", str(cfg))
    # 8 s: ArduCopter's inner loop (input shaping, 0.3 s to a step) settles the yaw step of
    # t = 5 s more slowly than the ideal one did in 6 s
    rc, m, out = fly(tmp_path, port, "--profile", "ardupilot",
                     "--scenario", "step", "--set", "duration=8")
    assert rc == 0, out
    assert m["outcome"] == "landed" and m["disarmed"]
    assert m["final_pos_err_m"] < 0.3 and m["rmse_pos_m"] < 1.0


def test_replay_of_a_bridge_flight_reproduces_its_setpoints(tmp_path, vehicle):
    """Issue 6: replaying the bridge's own tlog (same table, lockstep) gives the setpoints
    the bridge sent."""
    from gs_core.config import Config
    from gs_core.controller import Controller
    from gs_core.design import build_table
    from mavbridge.logs import read_log
    from mavbridge.replay import replay

    port = vehicle("--inner-loop", "ideal")  # replay steps thesis-model tables (y = x, y, z, psi)
    rc, m, out = fly(tmp_path, port, "--scenario", "circle-tangent", "--set", "duration=6",
                     "--scheduler", "sector", profile=None)
    assert rc == 0, out
    log = np.genfromtxt(tmp_path / f"flight-{port}.csv", delimiter=",", names=True, dtype=None,
                        encoding="utf-8")
    ref = np.column_stack([log["ref_x"], log["ref_y"], log["ref_z"], log["ref_psi"]])
    dt = 0.01
    anchor_us = int(round(log["step_time"][0] * 1e6))

    def reference(t):
        return ref[min(int(round(t / dt)), len(ref) - 1)]

    data = read_log(tmp_path / f"flight-{port}.tlog", time_base="vehicle")
    ctl = Controller(build_table(Config())[0], feedback="output", scheduler="sector")
    steps, stats = replay(ctl, data.position, data.yaw, reference, anchor_us=anchor_us)
    n = len(log)
    assert len(steps) >= n
    ours = steps.u[:n]
    theirs = np.column_stack([log["u1"], log["u2"], log["u3"], log["u4"]])
    assert np.array_equal(steps.t_us[:n], anchor_us + 10_000 * np.arange(n))
    # measured: 6e-14 (the bridge converts yaw with math, the log reader with numpy)
    assert np.allclose(ours, theirs, rtol=0, atol=1e-10), np.max(np.abs(ours - theirs))
    q_b = np.column_stack([log["q_w"], log["q_x"], log["q_y"], log["q_z"]])
    assert np.allclose(steps.q[:n], q_b, rtol=0, atol=1e-9)
    assert np.allclose(steps.thrust[:n], log["thrust"], rtol=0, atol=1e-12)


class _PtyLink:
    """Two pseudo-terminal pairs joined back to back: a null-modem cable between two serial
    ports (``self.a`` and ``self.b`` are the device paths the processes open)."""

    def __init__(self) -> None:
        import os
        import threading
        import tty

        self.m1, s1 = os.openpty()
        self.m2, s2 = os.openpty()
        for fd in (s1, s2):
            tty.setraw(fd)
        self.a, self.b = os.ttyname(s1), os.ttyname(s2)
        self._slaves = (s1, s2)  # kept open so the masters see no hang-up before the peers open
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import os
        import select
        import time

        t_end = time.monotonic() + 300  # bounded
        while not self._stop.is_set() and time.monotonic() < t_end:
            r, _, _ = select.select([self.m1, self.m2], [], [], 0.05)
            for fd in r:
                try:
                    data = os.read(fd, 65536)
                except OSError:
                    continue
                os.write(self.m2 if fd == self.m1 else self.m1, data)

    def close(self) -> None:
        import os

        self._stop.set()
        self._thread.join(2)
        for fd in (self.m1, self.m2, *self._slaves):
            os.close(fd)


def test_flies_over_a_serial_link(tmp_path):
    """MAVLink over a UART: the vehicle and the bridge on the two ends of a pty null modem."""
    link = _PtyLink()
    ready = tmp_path / "v.ready"
    try:
        with open(tmp_path / "v.out", "w") as log:
            proc = start_ready(gsq_command("vehicle", "--connect", f"{link.a},921600", "--lockstep",
                                           "--ready-file", str(ready)), ready, log=log)
            try:
                out = tmp_path / "fly.json"
                p = subprocess.run(gsq_command("fly", "--connect", f"{link.b},921600", "--timing", "event",
                                               "--scenario", "hover", "--set", "duration=2",
                                               "--json", str(out)),
                                   capture_output=True, text=True, timeout=120)
            finally:
                stop_process(proc)
    finally:
        link.close()
    assert p.returncode == 0, p.stdout + p.stderr
    m = json.loads(out.read_text())
    assert m["outcome"] == "landed" and m["max_pos_err_m"] < 0.5


def _observer(port: int):
    """A second MAVLink peer on the vehicle (a ground station): it sees the vehicle's streams."""
    import os

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    return mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                      source_component=190)


def _wait_for_message(conn, type_: str, cond, timeout: float):
    """The first ``type_`` message satisfying ``cond`` within ``timeout`` s (None if none
    came); the peer says HEARTBEAT every second so the vehicle keeps it in its peer list."""
    import time

    end = time.monotonic() + timeout
    next_hb = 0.0
    while (now := time.monotonic()) < end:
        if now >= next_hb:
            conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # GCS, autopilot INVALID
            next_hb = now + 1.0
        m = conn.recv_match(type=type_, blocking=True, timeout=min(0.2, max(end - now, 0.01)))
        if m is not None and cond(m):
            return m
    return None


def test_sigterm_mid_flight_hands_over_to_the_autopilot_before_exit(tmp_path, vehicle):
    import signal

    from tools.procs import OutputWatcher

    port = vehicle()
    out = tmp_path / "fly.json"
    proc = subprocess.Popen(gsq_command("fly", "--connect", f"udpout:127.0.0.1:{port}", "--timing", "event",
                                        "--scenario", "hover", "--set", "duration=600", "--json", str(out)),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    watch = OutputWatcher(proc.stdout)
    gcs = _observer(port)
    try:
        watch.wait_for("flying a", timeout=60)  # the handshake is done
        # mid-flight: the vehicle itself reports it 1 m up (NED z < -1), not a sleep
        airborne = _wait_for_message(gcs, "LOCAL_POSITION_NED", lambda m: m.z < -1.0, timeout=60)
        assert airborne is not None, watch.text()
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=120)
    finally:
        gcs.close()
        stop_process(proc)
    text = watch.text(timeout=10)
    assert proc.returncode == 4, text  # aborted by the user, landed by the autopilot
    assert "SIGTERM received: handing the vehicle to the autopilot" in text
    m = json.loads(out.read_text())
    assert m["outcome"] == "aborted" and m["disarmed"] and m["failsafe_kind"] == "stop"
    assert m["touchdown_speed_mps"] < 1.0
    assert m["duration_s"] < 300  # it did not fly the 600 s hover


def test_profile_none_waits_for_the_user_to_arm(tmp_path, vehicle):
    from tools.procs import OutputWatcher

    # the wait for the user is wall-clock, and the lockstep vehicle's time runs about 9x faster
    # meanwhile (about 28 s of it): the default height error (0.35 m std, 6 s, harsher than SIH's
    # on the ground) then moved the estimate 0.63 m and the bridge rightly refused the take-off
    # (1 of 4 clean-clone runs). On the ground SIH's EKF wanders by 0.08 m std (docs/vehicle.md)
    port = vehicle("--height-error", "0.08,6")
    out = tmp_path / "fly.json"
    proc = subprocess.Popen(gsq_command("fly", "--connect", f"udpout:127.0.0.1:{port}", "--timing", "event",
                                        "--profile", "none", "--scenario", "hover", "--set", "duration=2",
                                        "--json", str(out)),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    watch = OutputWatcher(proc.stdout)
    user = _observer(port)
    try:
        watch.wait_for("connected to system", timeout=60)  # the bridge streams idle setpoints
        # ... and waits: two vehicle HEARTBEATs (1 Hz) later it is still disarmed and running
        for _ in range(2):
            hb = _wait_for_message(user, "HEARTBEAT", lambda m: m.get_srcComponent() == 1, timeout=10)
            assert hb is not None and not hb.base_mode & 128  # MAV_MODE_FLAG_SAFETY_ARMED
        assert proc.poll() is None, watch.text()
        for command, p1, p2 in ((176, 1, 6), (400, 1, 0)):  # the user: OFFBOARD, then arm
            for _ in range(3):  # bounded retries, each until the vehicle's COMMAND_ACK
                user.mav.command_long_send(1, 1, command, 0, p1, p2, 0, 0, 0, 0, 0)
                ack = _wait_for_message(user, "COMMAND_ACK", lambda m: m.command == command, timeout=5)
                if ack is not None and ack.result == 0:  # MAV_RESULT_ACCEPTED
                    break
            else:
                pytest.fail(f"command {command} not accepted: {ack}\n{watch.text()}")
        proc.wait(timeout=120)
    finally:
        user.close()
        stop_process(proc)
    text = watch.text(timeout=10)
    assert proc.returncode == 0, text
    m = json.loads(out.read_text())
    assert m["outcome"] == "landed" and m["profile"] == "none"


def test_flies_over_tcp(tmp_path):
    """pymavlink's TCP connection strings: the vehicle listens (tcpin), the bridge connects."""
    import socket

    with socket.socket() as s:  # a free TCP port on loopback
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ready = tmp_path / "v.ready"
    with open(tmp_path / "v.out", "w") as log:
        proc = start_ready(gsq_command("vehicle", "--connect", f"tcpin:127.0.0.1:{port}", "--lockstep",
                                       "--ready-file", str(ready)), ready, log=log)
        try:
            out_json = tmp_path / "fly.json"
            p = subprocess.run(gsq_command("fly", "--connect", f"tcp:127.0.0.1:{port}", "--timing", "event",
                                           "--scenario", "hover", "--set", "duration=2", "--json", str(out_json)),
                               capture_output=True, text=True, timeout=120)
        finally:
            stop_process(proc)
    assert p.returncode == 0, p.stdout + p.stderr
    m = json.loads(out_json.read_text())
    assert m["outcome"] == "landed" and m["max_pos_err_m"] < 0.5
