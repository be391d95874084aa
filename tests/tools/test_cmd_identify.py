"""``gsq identify``: refusals, the log path, and the manoeuvre against a running gsq vehicle."""
from __future__ import annotations

import contextlib
import json
import subprocess
from pathlib import Path

import pytest

from gs_core.identify import step_time
from gs_core.vehicle_profile import VehicleProfile
from tools.cli import main
from tools.procs import gsq_command, start_ready, stop_process
from tools.synthlog import write_synthetic_tlog

REPO = Path(__file__).resolve().parents[2]
SHARED_LOGS = REPO.parent / "shared" / "logs"


def test_needs_a_log_or_a_vehicle(capsys):
    assert main(["identify"]) == 2
    assert "give a LOG or --connect" in capsys.readouterr().err


def test_refuses_a_tlog_without_setpoints(tmp_path, capsys):
    log = tmp_path / "no-targets.tlog"
    write_synthetic_tlog(log, duration=5.0, targets=False)
    assert main(["identify", str(log), "-o", str(tmp_path / "p.toml")]) == 2
    err = capsys.readouterr().err
    assert "cannot identify" in err and "SET_ATTITUDE_TARGET" in err and "ATTITUDE_TARGET" in err
    assert "found: ATTITUDE" in err
    assert not (tmp_path / "p.toml").exists()


def test_refuses_a_tlog_without_attitude(tmp_path, capsys):
    log = tmp_path / "no-attitude.tlog"
    write_synthetic_tlog(log, duration=5.0, targets=True, attitude=False,
                         position="odometry")
    assert main(["identify", str(log)]) == 2
    err = capsys.readouterr().err
    assert "cannot identify" in err and "the measured attitude (ATTITUDE)" in err


def test_refuses_setpoints_that_do_not_move(tmp_path, capsys):
    log = tmp_path / "circle.tlog"
    write_synthetic_tlog(log, duration=20.0, targets=True)   # constant bank on a circle
    assert main(["identify", str(log)]) == 2
    err = capsys.readouterr().err
    assert "pitch: the setpoint hardly moves" in err and "nothing to identify" in err


def test_bad_window_is_a_user_error(tmp_path, capsys):
    log = tmp_path / "circle.tlog"
    write_synthetic_tlog(log, duration=5.0, targets=True)
    assert main(["identify", str(log), "--window", "5,2"]) == 2
    assert "--window needs T1 > T0" in capsys.readouterr().err


@pytest.mark.integration
def test_refuses_the_shared_guided_log(capsys):
    log = SHARED_LOGS / "arducopter-sitl-guided-circle.tlog"
    if not log.exists():
        pytest.skip(f"shared logs not found at {SHARED_LOGS} (../shared/logs)")
    assert main(["identify", str(log)]) == 2
    err = capsys.readouterr().err
    assert "no attitude setpoints" in err


@pytest.mark.integration
@pytest.mark.parametrize("name", ["arducopter-stabilize.bin", "px4-quad-sample.ulg"])
def test_reads_bin_and_ulg_and_refuses_their_still_setpoints(name, capsys):
    """The shared .bin (15 s on the ground) and .ulg have attitude targets that do not move:
    read through mavbridge.logs (attitude, targets, CTUN.ThH), then refused per axis."""
    from tools.cmd_identify import data_from_log

    log = SHARED_LOGS / name
    if not log.exists():
        pytest.skip(f"shared logs not found at {SHARED_LOGS} (../shared/logs)")
    data, d = data_from_log(log)
    assert data.att.shape[0] == len(d.attitude) > 100 and data.sp.shape[1] == 3
    if name.endswith(".bin"):
        assert data.hover_estimate == pytest.approx(0.39, abs=0.01)   # CTUN.ThH
    assert main(["identify", str(log)]) == 2
    err = capsys.readouterr().err
    assert "setpoint hardly moves" in err and "nothing to identify" in err


@contextlib.contextmanager
def running_vehicle(tmp_path, *args):
    """``gsq vehicle ARGS`` on a free loopback port (its ready file says which); yields the
    port and ends the process (by its handle) afterwards."""
    ready = tmp_path / "vehicle.ready.json"
    proc = start_ready(gsq_command("vehicle", "--connect", "udpin:127.0.0.1:0", "--ready-file",
                                   str(ready), "--duration", "240", *args), ready)
    try:
        yield json.loads(ready.read_text())["port"]
    finally:
        stop_process(proc)


@pytest.mark.integration
def test_identify_the_ardupilot_personality_over_udp(tmp_path):
    """The manoeuvre against ``gsq vehicle --inner-loop ardupilot`` (real time) recovers its
    lag: the fitted model's half-step time within 40 ms of the personality's 0.30 s
    (tests/sim/vehicle/test_inner_loop.py), and the vehicle ends disarmed after LAND."""
    with running_vehicle(tmp_path, "--autopilot", "ardupilot", "--inner-loop", "ardupilot",
                         "--guid-options", "8") as port:
        out = tmp_path / "p.toml"
        r = subprocess.run(
            gsq_command("identify", "--connect", f"udpout:127.0.0.1:{port}", "-o", str(out),
                        "--plot", str(tmp_path / "p.png"), "--json", str(tmp_path / "p.json"),
                        "--settle", "2", "--tlog", str(tmp_path / "m.tlog")),
            cwd=REPO, capture_output=True, text=True, timeout=200)
        assert r.returncode == 0, r.stderr[-2000:]
        prof = VehicleProfile.from_toml(out)
        for ax in (prof.roll, prof.pitch):
            half = step_time(ax.wn, ax.zeta, ax.delay, 0.5)
            assert half == pytest.approx(0.30, abs=0.04), (ax, half)
        assert prof.hover_thrust == pytest.approx(0.39, abs=0.02)
        # ArduPilot SITL's frame drag (sim.vehicle.aero): about 0.27 1/s over the manoeuvre's
        # speeds, as the manoeuvre measured on ArduCopter SITL (arducopter-sitl: 0.265 + 0.005)
        assert prof.drag + 0.005 == pytest.approx(0.275, abs=0.04)
        assert prof.angle_boost is True
        assert prof.source.startswith("gsq identify --connect")
        summary = json.loads((tmp_path / "p.json").read_text())["manoeuvre"]
        assert summary["aborted"] is None and summary["landing"].startswith("disarmed")
        assert (tmp_path / "p.png").stat().st_size > 10_000
        # the recorded tlog identifies the same vehicle through the log path
        out2 = tmp_path / "log.toml"
        assert main(["identify", str(tmp_path / "m.tlog"), "-o", str(out2)]) == 0
        prof2 = VehicleProfile.from_toml(out2)
        assert prof2.angle_boost is True                    # the tlog's HEARTBEAT: ArduPilot
        assert prof2.roll.wn == pytest.approx(prof.roll.wn, rel=0.1)
        assert prof2.roll.delay == pytest.approx(prof.roll.delay, abs=0.02)


@pytest.mark.integration
def test_manoeuvre_aborts_on_a_limit_and_lands(tmp_path):
    """--max-time shorter than the manoeuvre: it aborts, commands AUTO.LAND and waits for the
    disarm (PX4 personality), and says so; nothing is fitted from so little."""
    with running_vehicle(tmp_path, "--inner-loop", "px4") as port:
        r = subprocess.run(
            gsq_command("identify", "--connect", f"udpout:127.0.0.1:{port}", "--max-time", "8",
                        "--json", str(tmp_path / "p.json"), "-o", str(tmp_path / "p.toml")),
            cwd=REPO, capture_output=True, text=True, timeout=120)
        assert "ABORT: 8 s of vehicle time" in r.stderr, r.stderr[-2000:]
        assert "disarmed" in r.stderr and "after LAND" in r.stderr
        assert r.returncode in (0, 2) and "Traceback" not in r.stderr


@pytest.mark.integration
def test_manoeuvre_refuses_ardupilot_without_raw_thrust(tmp_path):
    """GUID_OPTIONS without bit 3: thrust would be a climb rate; refused before arming."""
    with running_vehicle(tmp_path, "--autopilot", "ardupilot") as port:
        r = subprocess.run(
            gsq_command("identify", "--connect", f"udpout:127.0.0.1:{port}"),
            cwd=REPO, capture_output=True, text=True, timeout=60)
        assert r.returncode == 2
        assert "GUID_OPTIONS = 0: bit 3 (value 8) is not set" in r.stderr, r.stderr[-1000:]
        assert "armed" not in r.stderr


def test_a_tlog_with_both_fits_what_was_sent(tmp_path):
    """A tlog with the vehicle's ATTITUDE_TARGET and the SET_ATTITUDE_TARGET sent to it: the
    setpoints sent are used (ArduCopter's ATTITUDE_TARGET is its shaped target)."""
    import struct

    from pymavlink.dialects.v20 import common as mavlink

    from tools.cmd_identify import data_from_log

    log = tmp_path / "both.tlog"
    write_synthetic_tlog(log, duration=5.0, targets=True)
    enc = mavlink.MAVLink(None, 255, 190)
    with log.open("ab") as fh:   # tlog records: 8-byte big-endian us stamp + the packet
        for k in range(10):
            m = enc.set_attitude_target_encode(k * 100, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)
            fh.write(struct.pack(">Q", 1_700_000_001_000_000 + k * 100_000) + m.pack(enc))
    data, d = data_from_log(log)
    assert d.messages["ATTITUDE_TARGET"] > 0 and d.messages["SET_ATTITUDE_TARGET"] == 10
    assert d.targets.source.startswith("SET_ATTITUDE_TARGET")
    assert data.t_sp.shape[0] == 10


def test_recorded_times_keep_only_rows_later_than_all_before():
    """The manoeuvre's setpoint times step back by several samples on a loaded SITL (the
    wall-clock extrapolation of the vehicle clock ran ahead): such runs are dropped whole."""
    import numpy as np

    from tools.identify_flight import _increasing

    t = np.array([1.0, 2.0, 3.0, 1.5, 1.7, 2.9, 4.0, 4.0, 5.0])
    rows = np.column_stack([t, np.arange(t.size)])
    kept = _increasing(rows)
    assert kept[:, 0].tolist() == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert kept[:, 1].tolist() == [0, 1, 2, 6, 8]


@pytest.mark.parametrize("speedup", [1.0, 5.0])
def test_drag_and_hover_of_a_sped_up_sitl_tlog(tmp_path, speedup):
    """The drag and hover thrust come from velocities and accelerations, so a tlog of a SITL
    run with --speedup must be read on the vehicle's clock (on the recorder's, drag came out
    0.06 1/s for ArduCopter SITL's 0.29: a fifth). The synthetic vehicle pitches forward
    against a drag of 0.3 1/s, and the thrust sent holds the height at a hover thrust of 0.5."""
    import numpy as np

    from gs_core.identify import fit_drag, fit_hover, kinematics
    from tools.cmd_identify import data_from_log

    log = tmp_path / "s.tlog"
    write_synthetic_tlog(log, duration=20.0, period=10.0, setpoints=True, speedup=speedup, drag=0.3)
    data, _ = data_from_log(log)
    tk, v, a = kinematics(data.t_pos, data.pos)
    inner = slice(25, -25)  # the filter's edges
    tk, v, a = tk[inner], v[inner], a[inner]
    th, ph = (np.interp(tk, data.t_att, data.att[:, i]) for i in (0, 1))
    ps = np.interp(tk, data.t_att, np.unwrap(data.att[:, 2]))
    drag, _ = fit_drag(v, a, th, ph, ps, 9.80665)
    assert drag == pytest.approx(0.3, abs=0.01)
    thr = np.interp(tk, data.t_sp, data.thrust)
    hover, _ = fit_hover(thr, th, ph, a[:, 2], 9.80665, angle_boost=False)
    assert hover == pytest.approx(0.5, abs=0.01)


def test_drag_only_fits_both_coefficients_from_a_speed_sweep(tmp_path, capsys):
    """A synthetic tlog (no setpoints: a ground station's) of a circle whose period ramps from
    60 s to 8 s (0.5-3.9 m/s) against 0.25 v + 0.04 v|v|: --drag-only recovers both within 3 %
    and keeps everything else of the base profile."""
    from gs_core.vehicle_profile import resolve_profile

    log = tmp_path / "sweep.tlog"
    write_synthetic_tlog(log, duration=120.0, period=60.0, period_end=8.0, drag=0.25,
                         drag_quadratic=0.04)
    out = tmp_path / "q.toml"
    assert main(["identify", "--drag-only", "arducopter-sitl", str(log), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "v|v|" in err and "wrote" in err
    prof, base = VehicleProfile.from_toml(out), resolve_profile("arducopter-sitl")
    assert prof.drag_quadratic == pytest.approx(0.04, rel=0.03)
    assert prof.drag + 0.005 == pytest.approx(0.25, rel=0.03)
    assert (prof.hover_thrust, prof.roll, prof.pitch, prof.yaw, prof.angle_boost) == \
        (base.hover_thrust, base.roll, base.pitch, base.yaw, base.angle_boost)
    assert prof.fit["drag"]["logs"] == ["sweep.tlog"] and prof.fit["roll"] == base.fit["roll"]
    assert prof.fit["drag"]["replaced"]["drag"] == base.drag  # the base's drag, for the record
    assert prof.source.startswith("gsq identify --drag-only arducopter-sitl sweep.tlog; "
                                  "everything but the drag from arducopter-sitl: gsq identify")
    # re-fitting on the result does not nest the sources
    out2 = tmp_path / "q2.toml"
    assert main(["identify", "--drag-only", str(out), str(log), "-o", str(out2)]) == 0
    assert VehicleProfile.from_toml(out2).source.count("everything but the drag") == 1


def test_drag_only_at_one_speed_writes_a_zero_quadratic_term_and_says_why(tmp_path, capsys):
    log = tmp_path / "one.tlog"
    write_synthetic_tlog(log, duration=30.0, period=10.0, drag=0.25, drag_quadratic=0.04)
    out = tmp_path / "l.toml"
    assert main(["identify", "--drag-only", "arducopter-sitl", str(log), "-o", str(out),
                 "--json", str(tmp_path / "l.json")]) == 0
    assert "linear drag only" in json.loads((tmp_path / "l.json").read_text())["notes"][0]
    text = out.read_text()
    assert "drag_quadratic = 0.0\n" in text.split("[profile.roll]")[0]  # written, as 0
    prof = VehicleProfile.from_toml(out)
    assert prof.drag_quadratic == 0.0 and "linear drag only" in prof.fit["drag"]["note"]
    # at one speed the linear coefficient is the speed's: 0.25 + 0.04 x 3.14
    assert prof.drag + 0.005 == pytest.approx(0.25 + 0.04 * 3.1416, rel=0.03)
    assert "note: linear drag only" in capsys.readouterr().err


def test_drag_only_refusals(tmp_path, capsys):
    assert main(["identify", "--drag-only", "arducopter-sitl"]) == 2
    assert "at least one LOG" in capsys.readouterr().err
    assert main(["identify", "--drag-only", "arducopter-sitl", "--connect", "udpin:127.0.0.1:9"]) == 2
    assert "not --connect" in capsys.readouterr().err
    log = tmp_path / "nopos.tlog"
    write_synthetic_tlog(log, duration=5.0, position="none")
    assert main(["identify", "--drag-only", "arducopter-sitl", str(log)]) == 2
    assert "no position data" in capsys.readouterr().err
    assert main(["identify", str(log), str(log)]) == 2
    assert "several only with --drag-only" in capsys.readouterr().err
    assert main(["identify", "--drag-only", "no-such-profile", str(log)]) == 2
    assert "unknown vehicle profile" in capsys.readouterr().err


@pytest.mark.integration
def test_drag_only_on_the_shared_guided_logs_finds_the_sitl_frame_drag(tmp_path):
    """ArduCopter SITL's own position controller on the circle, helix and Lissajous curve
    (../shared/logs, no attitude setpoints): 0.233 v + 0.0338 v|v| against the SITL frame's
    0.242 + 0.033-0.034 measured on its truth (sim/vehicle/aero.py). arducopter-sitl.toml
    ships this fit."""
    logs = [SHARED_LOGS / f"arducopter-sitl-guided-{n}.tlog" for n in ("circle", "helix", "lissajous")]
    if not all(p.exists() for p in logs):
        pytest.skip(f"shared logs not found at {SHARED_LOGS} (../shared/logs)")
    out = tmp_path / "g.toml"
    assert main(["identify", "--drag-only", "arducopter-sitl", *map(str, logs), "-o", str(out)]) == 0
    prof = VehicleProfile.from_toml(out)
    assert prof.drag + 0.005 == pytest.approx(0.242, abs=0.015)
    assert prof.drag_quadratic == pytest.approx(0.033, abs=0.004)
