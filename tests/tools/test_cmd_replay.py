"""End-to-end tests of ``gsq replay`` through tools.cli.main (files in tmp_path)."""
from __future__ import annotations

import csv
import json
from argparse import Namespace

import numpy as np
import pytest

from mavbridge.replay import CSV_COLUMNS
from tools.cli import main
from tools.synthlog import Faults, write_synthetic_tlog

REAL = ("arducopter-stabilize.tlog", "arducopter-stabilize.bin", "arduplane-quadplane.tlog",
        "px4-quad-sample.ulg")


@pytest.fixture(scope="module")
def table_file(tmp_path_factory):
    from gs_core.config import Config
    from gs_core.design import build_table

    path = tmp_path_factory.mktemp("table") / "table.npz"
    build_table(Config())[0].save(path)
    return path


def _one_line_error(capsys, rc) -> str:
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("gsq replay: error: ") and "Traceback" not in err
    return lines[0]


def _json(path) -> dict:
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    return json.loads(text)


def test_replay_end_to_end(tmp_path, table_file, capsys):
    info = write_synthetic_tlog(tmp_path / "flight.tlog", 6.0, 50.0, targets=True,
                                faults=Faults(nan_every=13, duplicate_every=29, garbage_every=19,
                                              gap=(2.0, 1.0), truncate=3))
    out, sp, js, png = (tmp_path / n for n in ("out.csv", "out.tlog", "out.json", "out.png"))
    rc = main(["replay", str(info.path), "--table", str(table_file), "-o", str(out),
               "--tlog", str(sp), "--json", str(js), "--plot", str(png)])
    text = capsys.readouterr()
    assert rc == 0, text.err
    assert "Traceback" not in text.err and text.err == ""  # no progress bar off a terminal
    for word in ("LOCAL_POSITION_NED", "rejected: ", "non-finite field", "corrupted record",
                 "gaps (> 0.5 s stale timeout): 1", "ours - theirs (ATTITUDE_TARGET"):
        assert word in text.out, text.out
    s = _json(js)
    assert s["log"]["position_source"].startswith("LOCAL_POSITION_NED")
    assert s["log"]["rejected"]["position"]["non-finite field"] == info.faults["nan"]
    assert s["log"]["rejected"]["file"]["corrupted record"] == info.faults["garbage"]
    assert s["log"]["rejected"]["file"]["truncated record"] == 1
    assert s["replay"]["gaps"] == 1 and s["replay"]["samples_used"] > 200
    assert s["their_targets"]["roll"]["n"] > 0
    with out.open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == tuple(CSV_COLUMNS) and len(rows) - 1 == s["replay"]["steps"]
    vals = np.array([[float(v) for v in r[:46]] for r in rows[1:]])
    assert np.isfinite(vals).all()
    assert png.stat().st_size > 10_000 and sp.stat().st_size > 0


def test_replay_is_byte_identical(tmp_path, table_file):
    info = write_synthetic_tlog(tmp_path / "f.tlog", 4.0, 50.0, targets=True,
                                faults=Faults(backwards_every=7, corrupt_every=11))
    outs = []
    for run in ("a", "b"):
        d = tmp_path / run
        d.mkdir()
        rc = main(["replay", str(info.path), "--table", str(table_file), "-o", str(tmp_path / "x.csv"),
                   "--tlog", str(tmp_path / "x.tlog"), "--json", str(tmp_path / "x.json"), "--quiet"])
        assert rc == 0
        outs.append([(tmp_path / f"x.{e}").read_bytes() for e in ("csv", "tlog", "json")])
    assert outs[0] == outs[1]


@pytest.mark.parametrize("name", REAL)
def test_replay_real_logs(shared_logs, tmp_path, table_file, capsys, name):
    js = tmp_path / "s.json"
    rc = main(["replay", str(shared_logs / name), "--table", str(table_file),
               "-o", str(tmp_path / "o.csv"), "--json", str(js)])
    out = capsys.readouterr()
    assert rc == 0, out.err
    s = _json(js)
    assert s["log"]["position_source"] and "position:" in out.out
    r = s["replay"]
    assert r["samples_used"] > 0 and r["steps"] > r["samples_used"]
    assert r["refused_steps"] == {}
    if name == "px4-quad-sample.ulg":
        assert s["their_targets"]["yaw"]["n"] > 0 and "xy_valid" in out.out


def test_log_without_position_exit_2(shared_logs, tmp_path, table_file, capsys):
    rc = main(["replay", str(shared_logs / "arducopter-poshold-no-position.tlog"),
               "--table", str(table_file), "-o", str(tmp_path / "o.csv")])
    line = _one_line_error(capsys, rc)
    assert "no position data" in line and "LOCAL_POSITION_NED" in line
    assert not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("kind", ["empty", "garbage", "no-position", "no-attitude", "missing"])
def test_bad_logs_exit_2(tmp_path, table_file, capsys, kind):
    p = tmp_path / "bad.tlog"
    if kind == "empty":
        p.write_bytes(b"")
    elif kind == "garbage":
        p.write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8)))
    elif kind == "no-position":
        write_synthetic_tlog(p, 1.0, 50.0, position="none")
    elif kind == "no-attitude":
        write_synthetic_tlog(p, 1.0, 50.0, attitude=False)
    rc = main(["replay", str(p), "--table", str(table_file), "-o", str(tmp_path / "o.csv")])
    line = _one_line_error(capsys, rc)
    expect = {"empty": "no position data", "garbage": "no position data", "missing": "not found",
              "no-position": "neither LOCAL_POSITION_NED, ODOMETRY nor GLOBAL_POSITION_INT",
              "no-attitude": "no yaw data"}[kind]
    assert expect in line


def test_bad_options_exit_2(tmp_path, table_file, capsys):
    info = write_synthetic_tlog(tmp_path / "f.tlog", 1.0, 50.0)
    base = ["replay", str(info.path), "-o", str(tmp_path / "o.csv")]
    assert "gain table not found" in _one_line_error(capsys, main(base + ["--table", str(tmp_path / "no.npz")]))
    args = base + ["--table", str(table_file)]
    assert "stale_timeout" in _one_line_error(capsys, main(args + ["--stale-timeout", "-1"]))
    assert "position source" in _one_line_error(capsys, main(args + ["--position-source", "POS"]))
    assert "overwrite the log" in _one_line_error(capsys, main(["replay", str(info.path), "--table",
                                                              str(table_file), "-o", str(info.path)]))
    bad_ref = tmp_path / "ref.csv"
    bad_ref.write_text("t,x,y,z,psi\n0,0,0,1\n")
    assert "ref.csv" in _one_line_error(capsys, main(args + ["--reference", str(bad_ref)]))


def test_reference_csv_and_options(tmp_path, table_file, capsys):
    info = write_synthetic_tlog(tmp_path / "f.tlog", 3.0, 50.0)
    ref = tmp_path / "ref.csv"
    ref.write_text("t,x,y,z,psi\n0,5,0,10,1.5707963\n10,5,1,10,1.5707963\n")
    js = tmp_path / "s.json"
    rc = main(["replay", str(info.path), "--table", str(table_file), "-o", str(tmp_path / "o.csv"),
               "--reference", str(ref), "--json", str(js), "--no-rates", "--hover-thrust", "0.39",
               "--stale-timeout", "1.0", "--time-base", "vehicle", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    s = _json(js)
    assert s["reference"] == {"kind": "csv", "csv": str(ref)} and s["stale_timeout_s"] == 1.0
    assert s["log"]["time_base"].startswith("vehicle time")
    with (tmp_path / "o.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {r["type_mask"] for r in rows} == {"7"}
    assert float(rows[-1]["ref_y"]) == pytest.approx(float(rows[-1]["t"]) / 10.0, abs=1e-9)


def test_bench_replay_quick(capsys, monkeypatch):
    from tools import bench_replay

    monkeypatch.setattr(bench_replay, "REAL_LOGS", ("arducopter-stabilize.tlog",
                                                     "arducopter-poshold-no-position.tlog"))
    rows = bench_replay.run(Namespace(quick=True))
    out = capsys.readouterr().out
    assert rows[0]["log"].startswith("synthetic") and rows[0]["speedup"] > 1
    assert "| log |" in out


def test_start_option(tmp_path, table_file, capsys):
    info = write_synthetic_tlog(tmp_path / "f.tlog", 3.0, 50.0)
    js = tmp_path / "s.json"
    rc = main(["replay", str(info.path), "--table", str(table_file), "-o", str(tmp_path / "o.csv"),
               "--start", "1.0", "--json", str(js), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    r = _json(js)["replay"]
    assert r["anchor_s"] == 1.0 and r["steps_span_s"][0] >= 1.0
    # 50 samples before 1.0 s: those more than the stale timeout (0.5 s) before it are dropped,
    # the newest is the first step's, the rest superseded
    assert r["samples_dropped"] == {"position: before the anchor": 25}
    line = _one_line_error(capsys, main(["replay", str(info.path), "--table", str(table_file),
                                         "-o", str(tmp_path / "o.csv"), "--start", "99"]))
    assert "nothing to replay" in line and "before the anchor" in line


def test_two_hour_gap_in_a_tlog(tmp_path, table_file, capsys):
    """A recorder paused for two hours: one gap, a controller reset, no steps in between."""
    import struct

    info = write_synthetic_tlog(tmp_path / "f.tlog", 2.0, 50.0)
    data = bytearray(info.path.read_bytes())
    ofs, k = 0, 0
    while ofs < len(data):
        if k >= 101:
            (stamp,) = struct.unpack(">Q", data[ofs:ofs + 8])
            data[ofs:ofs + 8] = struct.pack(">Q", stamp + 7200 * 10**6)
        ofs += 8 + data[ofs + 9] + 12
        k += 1
    p = tmp_path / "gap.tlog"
    p.write_bytes(bytes(data))
    js = tmp_path / "s.json"
    rc = main(["replay", str(p), "--table", str(table_file), "-o", str(tmp_path / "o.csv"),
               "--json", str(js), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    r = _json(js)["replay"]
    assert r["gaps"] == 1 and r["gap_longest_s"] > 7200 and r["resets"] == 1
    assert r["steps"] < 300


# -- the log's own position target (mavbridge.logs.targets) --------------------------------
SITL_CIRCLE = "arducopter-sitl-guided-circle.tlog"


def test_default_reference_is_the_logs_position_target(shared_logs, tmp_path, table_file, capsys):
    """ArduCopter SITL, GUIDED circle: the SET_POSITION_TARGET_LOCAL_NED sent to it is the
    reference; commands are compared over the GUIDED flight only (not take-off or LAND)."""
    js = tmp_path / "c.json"
    rc = main(["replay", str(shared_logs / SITL_CIRCLE), "--table", str(table_file),
               "-o", str(tmp_path / "c.csv"), "--json", str(js)])
    out = capsys.readouterr().out
    assert rc == 0
    assert "reference: the log's position target: SET_POSITION_TARGET_LOCAL_NED sent to the vehicle" in out
    assert "compared over 1 segment(s)" in out and "ours - the measured attitude" in out
    s = _json(js)
    assert s["reference"]["kind"] == "log target"
    assert s["reference"]["source"] == "SET_POSITION_TARGET_LOCAL_NED"
    [(a, b)] = s["segments_s"]
    assert 48.8 < a < 48.9 and 79.3 < b < 79.4
    # the controller starts with the segment (the grid anchor) and follows the target
    assert s["replay"]["anchor_s"] == pytest.approx(a)
    assert s["compared_steps"] == pytest.approx((b - a) * 100, abs=2)
    att = s["vs_measured_attitude"]
    for ax in ("roll", "pitch", "yaw"):
        assert att[ax]["n"] == s["compared_steps"]
        assert att[ax]["rms"] < np.radians(10.0)  # hold-first of the ground gives ~30 deg
    rows = list(csv.DictReader(open(tmp_path / "c.csv")))
    mid = [r for r in rows if 20.0 < float(r["t"]) < 21.0]
    # the reference follows the circle, 10 m up (not the first, on-ground position)
    assert all(abs(float(r["ref_z"]) - 9.99) < 0.02 for r in mid)
    assert max(abs(float(r["ref_x"])) for r in mid) > 1.0


def test_explicit_choices_override_the_log_target(shared_logs, tmp_path, table_file, capsys):
    log = str(shared_logs / SITL_CIRCLE)
    js = tmp_path / "h.json"
    rc = main(["replay", log, "--table", str(table_file), "--hold-first", "-o",
               str(tmp_path / "h.csv"), "--json", str(js), "--quiet"])
    assert rc == 0
    s = _json(js)
    assert s["reference"] == {"kind": "hold", "why": "--hold-first"} and s["segments_s"] is None
    ref = tmp_path / "ref.csv"
    ref.write_text("t,x,y,z,psi\n0,0,0,1,0\n10,0,0,1,0\n")
    rc = main(["replay", log, "--table", str(table_file), "--reference", str(ref), "-o",
               str(tmp_path / "r.csv"), "--json", str(js), "--quiet"])
    assert rc == 0 and _json(js)["reference"]["kind"] == "csv"
    rc = main(["replay", log, "--table", str(table_file), "--log-target", "POSITION_TARGET_LOCAL_NED",
               "-o", str(tmp_path / "p.csv"), "--json", str(js)])
    out = capsys.readouterr().out
    assert rc == 0 and "psi: not set by the target: the measured yaw" in out
    assert _json(js)["reference"]["source"] == "POSITION_TARGET_LOCAL_NED"


def test_log_without_target_says_so(shared_logs, tmp_path, table_file, capsys):
    log = str(shared_logs / "arducopter-stabilize.tlog")
    rc = main(["replay", log, "--table", str(table_file), "-o", str(tmp_path / "s.csv")])
    out = capsys.readouterr().out
    assert rc == 0
    assert ("reference: the first sample held (the log has no position target "
            "(POSITION_TARGET_LOCAL_NED, SET_POSITION_TARGET_LOCAL_NED, PSCN/PSCE/PSCD or "
            "trajectory_setpoint) and no --reference was given)") in out
    rc = main(["replay", log, "--table", str(table_file), "--log-target", "-o",
               str(tmp_path / "s.csv")])
    assert rc == 0  # "auto" without a target: the same fallback, said on stdout
    rc = main(["replay", log, "--table", str(table_file), "--log-target", "trajectory_setpoint",
               "-o", str(tmp_path / "s.csv")])
    line = _one_line_error(capsys, rc)
    assert "has no position target trajectory_setpoint (position targets in the log: none)" in line
