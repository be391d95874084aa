"""Log readers (mavbridge.logs): the shared real logs as they are, synthetic logs with faults."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from mavwire import frames
from mavbridge.logs import (FLAG_GLOBAL, FLAG_XY_INVALID, geodetic_to_local_enu, read_log)
from tools.synthlog import Faults, write_synthetic_tlog

REAL = ("arducopter-stabilize.tlog", "arducopter-stabilize.bin", "arduplane-quadplane.tlog",
        "px4-quad-sample.ulg")


def _check_streams(d) -> None:
    p, y = d.position, d.yaw
    assert len(p) > 0 and len(y) > 0
    assert np.all(np.diff(p.t_us) > 0) and np.all(np.diff(y.t_us) > 0)
    assert np.isfinite(p.pos).all() and np.isfinite(y.psi).all()
    assert np.all(np.abs(y.psi) <= math.pi)
    assert p.t_us.dtype == np.int64 and p.pos.shape == (len(p), 3)


# --------------------------------------------------------------------------- real logs
@pytest.mark.parametrize("name", REAL)
def test_real_logs_read(shared_logs, name):
    d = read_log(shared_logs / name)
    _check_streams(d)
    s = d.summary()
    assert s["position_source"] and s["yaw_source"] and s["format"] in ("tlog", "dataflash", "ulog")
    assert s["position_samples"] == len(d.position)
    assert d.t0_us <= int(d.position.t_us[0]) and int(d.position.t_us[-1]) <= d.t_end_us
    meas = d.measurements()
    assert meas and all(m.yaw_age_s >= 0 for m in meas)


def test_real_log_sources(shared_logs):
    d = read_log(shared_logs / "arducopter-stabilize.tlog")
    assert d.format == "tlog" and d.position_source.startswith("LOCAL_POSITION_NED")
    assert d.sysid == 1 and len(d.position) == 24 and d.targets is None
    d = read_log(shared_logs / "arducopter-stabilize.bin")
    assert d.format == "dataflash" and d.position_source.startswith("XKF1")
    assert d.yaw_source.startswith("ATT.Yaw") and len(d.position) == 152
    assert d.targets is not None and d.targets.source.startswith("ATT.DesRoll")
    assert np.isfinite(d.targets.thrust).any()
    d = read_log(shared_logs / "px4-quad-sample.ulg")
    assert d.format == "ulog" and d.position_source.startswith("vehicle_local_position")
    assert d.targets is not None and "vehicle_attitude_setpoint" in d.targets.source
    # PX4 had no horizontal estimate in this log: kept, flagged and said
    assert np.all(d.position.flags & FLAG_XY_INVALID) and any("xy_valid" in n for n in d.notes)
    d = read_log(shared_logs / "arduplane-quadplane.tlog")
    assert len(d.position) == 807 and len(d.yaw) == 888


def test_real_log_bin_position_from_pos(shared_logs):
    """POS (lat/lng) against the first fix, on request; agrees with XKF1 on the ground."""
    d = read_log(shared_logs / "arducopter-stabilize.bin", position_source="POS")
    assert d.position_source.startswith("POS") and np.all(d.position.flags & FLAG_GLOBAL)
    assert d.origin is not None and any("flat-earth" in n for n in d.notes)
    np.testing.assert_allclose(d.position.pos[0], [0.0, 0.0, d.position.pos[0, 2]])


def test_real_log_without_position_is_refused(shared_logs):
    """GLOBAL_POSITION_INT without a fix (lat = lon = 0 throughout) is no position."""
    with pytest.raises(ValueError, match="no position data") as e:
        read_log(shared_logs / "arducopter-poshold-no-position.tlog")
    msg = str(e.value)
    assert "LOCAL_POSITION_NED" in msg and "GLOBAL_POSITION_INT" in msg and "no GPS fix" in msg


def test_truncated_and_corrupted_real_logs(shared_logs, tmp_path):
    """Damaged copies (in tmp_path) of the real .bin/.ulg: partial data, counted, no traceback."""
    for name in ("arducopter-stabilize.bin", "px4-quad-sample.ulg", "arduplane-quadplane.tlog"):
        data = (shared_logs / name).read_bytes()
        full = len(read_log(shared_logs / name).position)
        cut = tmp_path / f"cut-{name}"
        cut.write_bytes(data[: len(data) // 2 + 7])
        d = read_log(cut)
        assert 0 < len(d.position) < full
        bad = bytearray(data)
        bad[len(data) // 3: len(data) // 3 + 300] = b"\x55" * 300
        broken = tmp_path / f"broken-{name}"
        broken.write_bytes(bytes(bad))
        d = read_log(broken)
        assert 0 < len(d.position) <= full
        assert d.rejected.get("file"), name
    head = tmp_path / "head.ulg"
    head.write_bytes((shared_logs / "px4-quad-sample.ulg").read_bytes()[:300])
    with pytest.raises(ValueError, match="no position data"):
        read_log(head)


# --------------------------------------------------------------------------- synthetic
def test_synthetic_round_trip(tmp_path):
    info = write_synthetic_tlog(tmp_path / "a.tlog", 4.0, 50.0, radius=5.0, period=20.0)
    d = read_log(info.path)
    _check_streams(d)
    assert len(d.position) == 200 and len(d.yaw) == 200 and d.rejected == {}
    assert d.sysid == 1 and d.time_base.startswith("tlog record")
    # the circle in ENU and the tangent yaw, through the frames module both ways
    t = (d.position.t_us - info.start_epoch_us - 200) * 1e-6
    w = 2 * math.pi / 20.0
    np.testing.assert_allclose(d.position.pos[:, 0], 5 * np.cos(w * t), atol=1e-5)
    np.testing.assert_allclose(d.position.pos[:, 1], 5 * np.sin(w * t), atol=1e-5)
    np.testing.assert_allclose(d.position.pos[:, 2], 10.0, atol=1e-5)
    ty = (d.yaw.t_us - info.start_epoch_us) * 1e-6
    np.testing.assert_allclose(frames.wrap_pi(d.yaw.psi - (w * ty + math.pi / 2)), 0, atol=1e-6)


def test_time_base_vehicle(tmp_path):
    info = write_synthetic_tlog(tmp_path / "a.tlog", 2.0, 50.0)
    d = read_log(info.path, time_base="vehicle")
    assert d.position.t_us[0] == 0 and np.all(d.position.t_us % 1000 == 0)
    assert d.epoch_offset_us == info.start_epoch_us
    with pytest.raises(ValueError, match="time base"):
        read_log(info.path, time_base="gps")


@pytest.mark.parametrize("fault, stream, reason", [
    ("nan_every", "position", "non-finite field"),
    ("nan_yaw_every", "yaw", "non-finite field"),
    ("duplicate_every", "position", "duplicate timestamp"),
    ("backwards_every", "position", "non-monotonic timestamp"),
    ("other_sysid_every", "position", "other system id"),
    ("corrupt_every", "file", "corrupted record"),
    ("garbage_every", "file", "corrupted record"),
])
def test_each_fault_counted(tmp_path, fault, stream, reason):
    n = 250
    info = write_synthetic_tlog(tmp_path / "f.tlog", n / 50.0, 50.0, faults=Faults(**{fault: 7}))
    injected = next(iter(info.faults.values()))
    assert injected == (n - 1) // 7
    d = read_log(info.path)
    assert d.rejected[stream][reason] == injected
    lost = {"nan_every": injected, "corrupt_every": injected}.get(fault, 0)
    assert len(d.position) == n - lost
    assert len(d.yaw) == n - (injected if fault == "nan_yaw_every" else 0)
    _check_streams(d)


def test_truncated_tlog(tmp_path):
    info = write_synthetic_tlog(tmp_path / "t.tlog", 2.0, 50.0, faults=Faults(truncate=7))
    d = read_log(info.path)
    assert d.rejected["file"]["truncated record"] == 1
    assert len(d.position) == 99  # the last position record lost its tail


def test_all_faults_together(tmp_path):
    f = Faults(nan_every=7, nan_yaw_every=11, duplicate_every=13, backwards_every=17,
               garbage_every=19, corrupt_every=23, other_sysid_every=29, gap=(3.0, 2.0), truncate=5)
    info = write_synthetic_tlog(tmp_path / "all.tlog", 10.0, 50.0, faults=f)
    d = read_log(info.path)
    _check_streams(d)
    for stream in ("file", "position", "yaw"):
        assert d.n_rejected(stream) > 0
    assert 300 < len(d.position) < 400


def test_global_position_derived(tmp_path):
    info = write_synthetic_tlog(tmp_path / "g.tlog", 4.0, 50.0, position="global", radius=50.0,
                                period=20.0)
    d = read_log(info.path)
    assert d.position_source.startswith("GLOBAL_POSITION_INT") and "first fix" in d.position_source
    assert np.all(d.position.flags == FLAG_GLOBAL) and d.origin is not None
    assert any("GLOBAL_POSITION_INT" in n for n in d.notes)
    t = (d.position.t_us - info.start_epoch_us - 200) * 1e-6
    w = 2 * math.pi / 20.0
    truth = np.column_stack([50 * np.cos(w * t), 50 * np.sin(w * t), np.full_like(t, 10.0)])
    np.testing.assert_allclose(d.position.pos - d.position.pos[0], truth - truth[0], atol=0.02)


def test_global_no_fix_samples_rejected(tmp_path):
    """Out-of-range latitudes (the synthetic NaN stand-in for an integer field) are rejected."""
    info = write_synthetic_tlog(tmp_path / "g.tlog", 2.0, 50.0, position="global",
                                faults=Faults(nan_every=10))
    d = read_log(info.path)
    assert d.rejected["position"]["latitude/longitude out of range"] == info.faults["nan"]


def test_odometry(tmp_path):
    info = write_synthetic_tlog(tmp_path / "o.tlog", 2.0, 50.0, position="odometry", attitude=False)
    d = read_log(info.path)
    assert d.position_source.startswith("ODOMETRY") and d.yaw_source.startswith("ODOMETRY.q")
    assert len(d.position) == len(d.yaw) == 100
    np.testing.assert_array_equal(d.position.t_us, d.yaw.t_us)
    np.testing.assert_allclose(d.yaw.psi[0], math.pi / 2, atol=1e-6)


def test_their_targets_from_attitude_target(tmp_path):
    info = write_synthetic_tlog(tmp_path / "t.tlog", 2.0, 50.0, targets=True)
    d = read_log(info.path)
    assert d.targets is not None and len(d.targets) == 100
    np.testing.assert_allclose(d.targets.thrust, 0.5)
    # the synthetic target is the true attitude: the same yaw as ATTITUDE
    psi = np.asarray(frames.model_euler_from_mavlink(d.targets.roll, d.targets.pitch, d.targets.yaw)[2])
    np.testing.assert_allclose(frames.wrap_pi(psi - d.yaw.psi), 0, atol=1e-6)


# --------------------------------------------------------------------------- nothing usable
def test_no_position_message(tmp_path):
    info = write_synthetic_tlog(tmp_path / "n.tlog", 1.0, 50.0, position="none")
    with pytest.raises(ValueError, match="no position data: the log has neither "
                                         "LOCAL_POSITION_NED, ODOMETRY nor GLOBAL_POSITION_INT"):
        read_log(info.path)


def test_no_attitude(tmp_path):
    info = write_synthetic_tlog(tmp_path / "n.tlog", 1.0, 50.0, attitude=False)
    with pytest.raises(ValueError, match="no yaw data.*no ATTITUDE"):
        read_log(info.path)


def test_all_positions_nan(tmp_path):
    info = write_synthetic_tlog(tmp_path / "n.tlog", 1.0, 50.0, faults=Faults(nan_every=1))
    with pytest.raises(ValueError, match="no usable position samples: all 49 LOCAL_POSITION_NED "
                                         "records were rejected \\(non-finite field: 49\\)"):
        read_log(_without_finite_positions(info.path, tmp_path))


def _without_finite_positions(path, tmp_path):
    """Copy of a synthetic tlog without its LOCAL_POSITION_NED records that hold finite data."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    data = path.read_bytes()
    out = bytearray()
    mav = mavlink.MAVLink(None)
    ofs = 0
    while ofs + 18 <= len(data):
        flen = data[ofs + 9] + 12
        rec = data[ofs:ofs + 8 + flen]
        msg = mav.decode(bytearray(rec[8:]))
        if not (msg.get_type() == "LOCAL_POSITION_NED" and math.isfinite(msg.x)):
            out += rec
        ofs += 8 + flen
    p = tmp_path / "all-nan.tlog"
    p.write_bytes(bytes(out))
    return p


@pytest.mark.parametrize("content", [b"", b"hello world, not a log at all" * 10,
                                     bytes(range(256)) * 40])
def test_garbage_files_refused(tmp_path, content):
    p = tmp_path / "x.tlog"
    p.write_bytes(content)
    with pytest.raises(ValueError, match="no position data|not a MAVLink|no readable"):
        read_log(p)


def test_unknown_format_and_options(tmp_path):
    p = tmp_path / "x.txt"
    p.write_text("t,x,y\n1,2,3\n")
    with pytest.raises(ValueError, match="not a MAVLink telemetry log"):
        read_log(p)
    with pytest.raises(FileNotFoundError):
        read_log(tmp_path / "missing.tlog")
    info = write_synthetic_tlog(tmp_path / "a.tlog", 1.0, 50.0)
    with pytest.raises(ValueError, match="position source"):
        read_log(info.path, position_source="XKF1")
    with pytest.raises(ValueError, match="unknown log source"):
        read_log(info.path, source="csv")


def test_huge_timestamp_jump_is_rejected(tmp_path):
    """A record stamp years away (a flipped bit in the stamp) is dropped, as pymavlink does."""
    info = write_synthetic_tlog(tmp_path / "a.tlog", 2.0, 50.0)
    data = bytearray(info.path.read_bytes())
    # the 11th record's stamp + ~9 years
    ofs = 0
    for _ in range(10):
        ofs += 8 + data[ofs + 9] + 12
    stamp = struct.unpack(">Q", data[ofs:ofs + 8])[0]
    data[ofs:ofs + 8] = struct.pack(">Q", stamp + (1 << 48))
    p = tmp_path / "jump.tlog"
    p.write_bytes(bytes(data))
    d = read_log(p)
    assert d.rejected["file"]["record stamp jumps by more than a day"] == 1
    _check_streams(d)


def test_sysid_option(tmp_path):
    info = write_synthetic_tlog(tmp_path / "a.tlog", 2.0, 50.0, faults=Faults(other_sysid_every=5))
    assert read_log(info.path).rejected["position"]["other system id"] == info.faults["other_sysid"]
    with pytest.raises(ValueError, match="no yaw data.*system 2"):  # system 2 sent positions only
        read_log(info.path, sysid=2)


def test_reader_is_deterministic(tmp_path):
    info = write_synthetic_tlog(tmp_path / "a.tlog", 3.0, 50.0, faults=Faults(garbage_every=9))
    a, b = read_log(info.path), read_log(info.path)
    np.testing.assert_array_equal(a.position.pos, b.position.pos)
    assert a.summary() == b.summary()


# --------------------------------------------------------------------------- geodesy
def _ecef(lat, lon, h):
    a, e2 = 6378137.0, 6.69437999014e-3
    lat, lon = np.radians(lat), np.radians(lon)
    n = a / np.sqrt(1 - e2 * np.sin(lat) ** 2)
    return np.array([(n + h) * np.cos(lat) * np.cos(lon), (n + h) * np.cos(lat) * np.sin(lon),
                     (n * (1 - e2) + h) * np.sin(lat)])


def test_flat_earth_accuracy():
    """Against an exact tangent-plane ENU (WGS-84 via ECEF): < 0.1 m horizontally at 1 km."""
    lat0, lon0 = 47.4, 8.5
    p, l_ = np.radians(lat0), np.radians(lon0)
    R = np.array([[-np.sin(l_), np.cos(l_), 0],
                  [-np.sin(p) * np.cos(l_), -np.sin(p) * np.sin(l_), np.cos(p)],
                  [np.cos(p) * np.cos(l_), np.cos(p) * np.sin(l_), np.sin(p)]])
    for d_m, tol in ((100.0, 1e-3), (1000.0, 0.1)):
        for ang in np.linspace(0, 2 * np.pi, 12, endpoint=False):
            lat = lat0 + np.degrees(d_m * np.sin(ang) / 6367000.0)
            lon = lon0 + np.degrees(d_m * np.cos(ang) / (6389000.0 * np.cos(p)))
            exact = R @ (_ecef(lat, lon, 0.0) - _ecef(lat0, lon0, 0.0))
            flat = geodetic_to_local_enu([lat], [lon], [0.0], lat0, lon0)[0]
            assert np.hypot(*(flat[:2] - exact[:2])) < tol


def test_local_position_and_odometry_merged(tmp_path):
    """Both in the log (as gsq vehicle sends them): one position source, as the bridge's
    telemetry takes them: ODOMETRY only while no LOCAL_POSITION_NED came for a second, so here
    (both at 50 Hz) every ODOMETRY is left out, counted, its yaw too."""
    info = write_synthetic_tlog(tmp_path / "b.tlog", 2.0, 50.0, position="both")
    for base in ("record", "vehicle"):
        d = read_log(info.path, time_base=base)
        assert d.position_source.startswith("LOCAL_POSITION_NED + ODOMETRY")
        assert len(d.position) == 100 and len(d.yaw) == 100
        assert d.rejected["position"] == {"ODOMETRY while LOCAL_POSITION_NED streams": 100}
        assert "yaw" not in d.rejected
    d = read_log(info.path, position_source="ODOMETRY")
    assert d.yaw_source.startswith("ODOMETRY.q") and len(d.position) == 100
    d = read_log(info.path, position_source="LOCAL_POSITION_NED")
    assert d.yaw_source.startswith("ATTITUDE") and len(d.position) == 100


@pytest.mark.parametrize("speedup", [1.0, 5.0])
def test_time_base_auto_takes_the_clock_of_a_sped_up_vehicle(tmp_path, speedup):
    """A SITL with --speedup 5 stamps its messages with a clock five times the recorder's: on
    record time every velocity of the log would come out five times too large. ``auto`` takes
    the vehicle's clock then (and says so), the record clock otherwise; the setpoints a bridge
    sent, which carry the bridge's clock, land on the vehicle's clock just after the position
    they answered."""
    info = write_synthetic_tlog(tmp_path / "s.tlog", 4.0, 50.0, setpoints=True, speedup=speedup)
    d = read_log(info.path)
    speed = 5.0 * 2 * math.pi / 60.0  # the synthetic circle: radius 5 m, period 60 s
    t = d.position.t_us * 1e-6
    v = np.linalg.norm(np.diff(d.position.pos, axis=0), axis=1) / np.diff(t)
    np.testing.assert_allclose(np.median(v), speed, rtol=0.02)
    if speedup == 1.0:
        assert d.time_base.startswith("tlog record") and not d.notes
    else:
        assert d.time_base.startswith("vehicle time")
        assert any("5.00 times as fast" in n for n in d.notes), d.notes
        rec = read_log(info.path, time_base="record")
        v_rec = np.linalg.norm(np.diff(rec.position.pos, axis=0), axis=1) / np.diff(rec.position.t_us * 1e-6)
        np.testing.assert_allclose(np.median(v_rec), speed * speedup, rtol=0.02)
    assert d.targets is not None and d.targets.source.startswith("SET_ATTITUDE_TARGET")
    assert len(d.targets.t_us) == len(d.position.t_us)
    lag = d.targets.t_us - d.position.t_us
    assert np.all((lag >= 0) & (lag <= 1000)), lag
