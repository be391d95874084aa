"""Fixtures for the tests against the real autopilots of ``../shared/autopilots`` (ArduCopter
SITL, PX4 SIH), started through :mod:`tools.autopilots`: a fresh stack per test, skipped with the
reason when the folder is absent. Every flight here steps on the vehicle's clock, so ArduCopter
runs at ``--speedup 5`` and PX4 at speed factor 2; each flight's outcome is checked from its tlog
(:mod:`mavbridge.outcome_check`)."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from tools import autopilots

#: vehicle time per wall second in these tests (the gsq fly tests run in real time: see there)
SPEEDUP = {"arducopter": 5.0, "px4": 2.0}


def _stack(kind: str, speedup: float | None = None, **kw):
    reason = autopilots.missing(kind)
    if reason:
        pytest.skip(reason)
    return autopilots.start(kind, speedup=SPEEDUP[kind] if speedup is None else speedup, **kw)


@pytest.fixture
def start_stack():
    """``start_stack(kind, speedup=None, **start_kwargs)``: a ready stack, stopped after the test."""
    started = []

    def start(kind, speedup=None, **kw):
        ap = _stack(kind, speedup, **kw)
        started.append(ap)
        return ap

    yield start
    for ap in started:
        ap.stop()


@pytest.fixture
def arducopter(start_stack):
    return start_stack("arducopter")


@pytest.fixture
def px4(start_stack):
    return start_stack("px4")


class AttitudeFlight:
    """The bridge's own attitude path without the core: connect, the bridge's handshake
    (``mavbridge.profiles.make_handshake``), a level climb on SET_ATTITUDE_TARGET with a small
    altitude loop, then silence (no setpoints at all) while recording what the autopilot does,
    then DO_SET_MODE to its landing mode until the HEARTBEAT shows disarmed. Steps at 50 Hz of
    vehicle time. ``run`` returns a dict of what happened; the tlog is ``tlog``."""

    def __init__(self, ap, tlog, *, hover_thrust: float, climb_to: float = 3.0, climb_s: float = 10.0,
                 silent_s: float = 8.0) -> None:
        self.ap, self.tlog = ap, str(tlog)
        self.hover_thrust, self.climb_to, self.climb_s, self.silent_s = hover_thrust, climb_to, climb_s, silent_s

    def run(self) -> dict:
        from mavbridge.link import Link, mavlink
        from mavbridge.position_target import land_mode, mode_name
        from mavbridge.profiles import make_handshake
        from mavbridge.setpoint import SetpointMapping, attitude_setpoint
        from mavbridge.telemetry import Telemetry, acquire

        ap = self.ap
        g = 9.81
        out = {"modes": [], "silent": [], "handshake_log": None}
        link = Link(ap.connect, target_system=ap.sysid, tlog=self.tlog)
        tm = Telemetry()
        try:
            streams = {mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0, mavlink.MAVLINK_MSG_ID_ATTITUDE: 50.0,
                       mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0}
            acquire(link, tm, streams, timeout=20.0)
            for msg_id, hz in streams.items():
                link.set_message_interval(msg_id, hz)
            hs = make_handshake(ap.profile, link, tm, rate_hz=50.0, timeout=20.0, clock=lambda: tm.vehicle_time)
            mapping = SetpointMapping(hover_thrust=self.hover_thrust, g=g)
            z0, psi = float(tm.pos[2]), float(tm.euler[2])
            land_custom, land_params = land_mode(ap.profile)

            def setpoint(a):
                x = np.zeros(12)
                x[5] = psi
                return attitude_setpoint(np.array([g + a, 0.0, 0.0, 0.0]), x, mapping)

            phase, t_phase, nxt, integ, last_cmd, mode = "handshake", 0.0, tm.vehicle_us, 0.0, -math.inf, None
            wall_end = time.monotonic() + 120.0
            while time.monotonic() < wall_end:
                if tm.vehicle_us < nxt:
                    link.wait_readable(0.01)
                for rx in link.poll():
                    tm.update(rx)
                link.heartbeat(time.monotonic())
                if tm.custom_mode != mode:
                    mode = tm.custom_mode
                    out["modes"].append((phase, round(tm.vehicle_time - t_phase, 2), mode_name(ap.profile, mode)))
                if tm.vehicle_us < nxt:
                    continue
                nxt += 20_000
                vt, h, vz = tm.vehicle_time, float(tm.pos[2]) - z0, float(tm.vel[2])
                if phase == "handshake":
                    link.send_setpoint(setpoint(-g), int(vt * 1000))
                    if hs.update() == "done":
                        out["handshake_log"] = list(hs.log)
                        out["armed_mode"] = mode_name(ap.profile, tm.custom_mode)
                        phase, t_phase = "climb", vt
                elif phase == "climb":
                    e = self.climb_to - h
                    integ += e * 0.02
                    link.send_setpoint(setpoint(max(min(1.5 * e - 2.0 * vz + 0.3 * integ, 3.0), -3.0)), int(vt * 1000))
                    if vt - t_phase >= self.climb_s:
                        out["height_at_silence"] = h
                        phase, t_phase = "silent", vt
                elif phase == "silent":
                    th, ph, _ = tm.euler
                    out["silent"].append((vt - t_phase, h, math.degrees(abs(th)), math.degrees(abs(ph)),
                                          mode_name(ap.profile, tm.custom_mode), tm.armed))
                    if vt - t_phase >= self.silent_s:
                        phase, t_phase = "land", vt
                elif phase == "land":
                    if tm.custom_mode != land_custom and tm.armed and time.monotonic() - last_cmd > 1.0:
                        last_cmd = time.monotonic()
                        link.command_long(mavlink.MAV_CMD_DO_SET_MODE, *land_params)
                    if not tm.armed:
                        out["disarmed_after_land_s"] = vt - t_phase
                        break
                    if vt - t_phase > 40.0:
                        break
        finally:
            link.close()
        return out


@pytest.fixture
def attitude_flight():
    return AttitudeFlight


def fly_bridge(ap, base, *args: str, timeout: float = 240.0, rmse_bound: float = 0.8):
    """Run the current bridge, ``gsq fly --profile P --connect C --timing event --log BASE ARGS``,
    as a user would; returns (exit code, its metrics JSON, its stdout, the facts checked from
    BASE.tlog / BASE.csv with an ``rmse_bound`` m RMSE bound)."""
    import json
    import subprocess

    from mavbridge.outcome_check import check_flight
    from tools.procs import gsq_command

    cmd = gsq_command("fly", "--profile", ap.profile, "--connect", ap.connect, "--timing", "event",
                      "--log", str(base), "--json", f"{base}.json", *args)
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    with open(f"{base}.json") as fh:
        m = json.load(fh)
    facts = check_flight(f"{base}.tlog", f"{base}.csv", rmse_bound=rmse_bound)
    out = p.stdout + "\n" + flight_trace(f"{base}.csv")  # a failed assertion shows the flight
    print(out[-4000:], facts.summary(), sep="\n")
    return p.returncode, m, out, facts


def flight_trace(csv_path, every: float = 0.5) -> str:
    """The flight's log, one row per ``every`` s of plan time: phase, reference and measured
    position (m, ENU), thrust per mass u1 (m/s^2) and the z integrator, so that a failing
    real-stack flight in CI says where it went wrong."""
    import csv

    try:
        with open(csv_path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as e:
        return f"(no flight log: {e})"
    lines, next_t = ["t phase ref(x y z) meas(x y z) u1 sigma_z"], -1.0
    for r in rows:
        t = float(r["t"])
        if t < next_t:
            continue
        next_t = t + every
        v = [float(r[k]) for k in ("ref_x", "ref_y", "ref_z", "meas_x", "meas_y", "meas_z", "u1", "sigma_z")]
        lines.append(f"{t:5.1f} {r['phase']:<9} " + " ".join(f"{x:6.2f}" for x in v))
    return "\n".join(lines)


@pytest.fixture
def gsq_fly():
    return fly_bridge
