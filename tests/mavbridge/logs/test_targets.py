"""The autopilot's own position target in a log (mavbridge.logs.targets, .flight_state, and
mavbridge.replay.reference, through read_log): per
format, the frames, type_mask / NaN handling, the segments where the vehicle flew it, the
reference made of it.

Real files only: the shared ArduCopter SITL guided logs, and, for what no shared log holds, files
written by the real libraries (pymavlink packets in a tlog, pyulog's own writer) or in the
documented DataFlash layout that pymavlink's DFReader then reads.
"""
from __future__ import annotations

import copy
import math
import struct

import numpy as np
import pytest

from mavbridge.logs.flight_state import FlightState, Segment, flight_segments, in_segments
from mavbridge.logs.targets import PositionTargets, pick_target
from mavbridge.replay.reference import target_reference
from mavbridge.logs import read_log

SITL = "arducopter-sitl-guided-{}.tlog"


# --------------------------------------------------------------------------- shared tlogs
def test_sitl_guided_tlog_targets(shared_logs):
    d = read_log(shared_logs / SITL.format("circle"))
    sp = d.position_targets["SET_POSITION_TARGET_LOCAL_NED"]
    pt = d.position_targets["POSITION_TARGET_LOCAL_NED"]
    assert len(sp) == 1526 and sp.fields_set() == ("x", "y", "z", "yaw")
    # ArduCopter reports its own target with yaw ignored (type_mask 3576: bit 10 set); the 4
    # reports before take-off ignore x, y, z too (3079) and are not references
    assert len(pt) == 397 and pt.fields_set() == ("x", "y", "z")
    assert np.isnan(pt.psi).all()
    assert d.rejected["position target"] == {"POSITION_TARGET_LOCAL_NED: type_mask ignores x, y, z and yaw": 4}
    # NED -> ENU: the circle is flown 10 m up (z NED -9.99 in the log)
    assert sp.pos[0, 2] == pytest.approx(9.993287, abs=1e-5)
    assert np.all(np.abs(sp.pos[:, 2] - 9.99) < 0.02)
    # auto: the one setting the most fields
    assert pick_target(d.position_targets)[0] == "SET_POSITION_TARGET_LOCAL_NED"


def test_sitl_guided_segment_is_the_guided_flight(shared_logs):
    """One segment: from the first SET_POSITION_TARGET_LOCAL_NED (after take-off) to the switch
    to LAND; the hold before LAND is in it, take-off and landing are not."""
    d = read_log(shared_logs / SITL.format("circle"))
    sp = d.position_targets["SET_POSITION_TARGET_LOCAL_NED"]
    segs = flight_segments(sp, d.flight_state, 500_000, d.t_end_us)
    assert len(segs) == 1
    a, b = ((t - d.t0_us) * 1e-6 for t in segs[0])
    assert a == pytest.approx((int(sp.t_us[0]) - d.t0_us) * 1e-6)
    assert 48.8 < a < 48.9 and 79.3 < b < 79.4
    # the vehicle was at the target's height throughout (not taking off or landing)
    m = in_segments(d.position.t_us, segs)
    assert np.all(np.abs(d.position.pos[m, 2] - 10.0) < 1.0)
    assert np.any(d.position.pos[~m, 2] < 1.0)


# --------------------------------------------------------------------------- tlog by pymavlink
def _tlog(path, *, ext_state: bool = False, frame_body: bool = False, px4: bool = False,
          nan_x: bool = False) -> None:
    """20 s at 10 Hz: HEARTBEAT (GUIDED armed ACTIVE from 5 s, LAND from 15 s; with ``px4``
    PX4's OFFBOARD and AUTO.LAND), ATTITUDE, LOCAL_POSITION_NED, and
    SET_POSITION_TARGET_LOCAL_NED from a GCS from 4 s: yaw ignored (type_mask bit 10) in the
    second half, everything ignored in one, BODY_NED in one, x NaN (not ignored) in one."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from mavwire.modes import px4_mode

    veh = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    t0 = 1_700_000_000_000_000
    out = []

    def rec(t_us, mav, msg):
        out.append(struct.pack(">Q", t0 + t_us) + bytes(msg.pack(mav)))

    for k in range(200):
        t = k * 100_000
        ms = t // 1000
        if k % 10 == 0:
            guided = 5_000_000 <= t < 15_000_000
            mode = 4 if t < 15_000_000 else 9
            if px4:
                mode = px4_mode("OFFBOARD") if t < 15_000_000 else px4_mode("AUTO", "LAND")
            armed = 128 if t >= 4_000_000 else 0
            status = 4 if guided or 15_000_000 <= t < 18_000_000 else 3
            rec(t, veh, mavlink.MAVLink_heartbeat_message(2, 12 if px4 else 3, armed | 1, mode, status, 3))
            if ext_state:
                landed = 2 if 7_000_000 <= t < 15_000_000 else 3 if t >= 5_000_000 and t < 7_000_000 else 1
                rec(t + 1, veh, mavlink.MAVLink_extended_sys_state_message(0, landed))
        rec(t + 10, veh, mavlink.MAVLink_attitude_message(ms, 0.0, 0.0, 0.3, 0, 0, 0))
        rec(t + 20, veh, mavlink.MAVLink_local_position_ned_message(ms, 1.0, 2.0, -5.0, 0, 0, 0))
        if t >= 4_000_000:
            mask = 0b0000_1001_1111_1000 if t < 10_000_000 else 0b0000_1101_1111_1000
            if k == 120:
                mask = 0b0000_1101_1111_1111
            frame = 8 if frame_body and k == 130 else 1
            x = math.nan if nan_x and k in (60, 125) else 3.0 + 0.01 * k
            if nan_x and k == 125:
                mask |= 1  # ignored: NaN is "anything"
            rec(t + 30, gcs, mavlink.MAVLink_set_position_target_local_ned_message(
                ms, 1, 1, frame, mask, x, 4.0, -6.0, 0, 0, 0, 0, 0, 0, 0.5, 0))
    path.write_bytes(b"".join(out))


def test_tlog_set_position_target_type_mask_and_frame(tmp_path):
    p = tmp_path / "g.tlog"
    _tlog(p, frame_body=True)
    d = read_log(p)
    sp = d.position_targets["SET_POSITION_TARGET_LOCAL_NED"]
    assert "POSITION_TARGET_LOCAL_NED" not in d.position_targets
    rej = d.rejected["position target"]
    assert rej["SET_POSITION_TARGET_LOCAL_NED: type_mask ignores x, y, z and yaw"] == 1
    assert rej["SET_POSITION_TARGET_LOCAL_NED: coordinate_frame not LOCAL_NED"] == 1
    assert len(sp) == 160 - 2
    # NED (3 + 0.01 k, 4, -6) -> ENU (4, 3 + 0.01 k, 6); yaw 0.5 rad NED -> psi = pi/2 - 0.5
    assert sp.pos[0].tolist() == pytest.approx([4.0, 3.4, 6.0])
    first = (sp.t_us - sp.t_us[0]) < 6_000_000
    assert sp.psi[first] == pytest.approx(np.full(int(first.sum()), math.pi / 2 - 0.5))
    # from 10 s on the yaw is ignored: no yaw reference there
    late = (sp.t_us - d.t0_us) >= 10_000_000
    assert np.isnan(sp.psi[late]).all() and np.isfinite(sp.pos[late]).all()


def test_tlog_nan_in_a_used_field_is_rejected_in_an_ignored_one_not(tmp_path):
    p = tmp_path / "n.tlog"
    _tlog(p, nan_x=True)
    d = read_log(p)
    sp = d.position_targets["SET_POSITION_TARGET_LOCAL_NED"]
    assert d.rejected["position target"]["non-finite field"] == 1
    assert len(sp) == 160 - 1 - 1  # the NaN one and the one ignoring everything
    # the NaN x that type_mask ignores (k = 125, 12.5 s): kept, north unset, east 4 m
    [k] = np.flatnonzero(np.isnan(sp.pos[:, 1]))
    assert (sp.t_us[k] - d.t0_us) / 1e6 == pytest.approx(12.5, abs=1e-3) and sp.pos[k, 0] == 4.0


def test_tlog_px4_offboard_segment(tmp_path):
    p = tmp_path / "px4.tlog"
    _tlog(p, px4=True)
    d = read_log(p)
    assert d.autopilot == 12
    segs = flight_segments(d.position_targets["SET_POSITION_TARGET_LOCAL_NED"], d.flight_state,
                           500_000, d.t_end_us)
    assert [((a - d.t0_us) / 1e6, (b - d.t0_us) / 1e6) for a, b in segs] == \
        [pytest.approx((5.0, 15.0), abs=1e-3)]


def test_tlog_segments_from_heartbeat_and_extended_sys_state(tmp_path):
    p = tmp_path / "g.tlog"
    _tlog(p)
    d = read_log(p)
    sp = d.position_targets["SET_POSITION_TARGET_LOCAL_NED"]
    segs = flight_segments(sp, d.flight_state, 500_000, d.t_end_us)
    # GUIDED + armed + ACTIVE from the 5 s HEARTBEAT; LAND from 15 s
    assert [((a - d.t0_us) / 1e6, (b - d.t0_us) / 1e6) for a, b in segs] == \
        [pytest.approx((5.0, 15.0), abs=1e-3)]
    p2 = tmp_path / "e.tlog"
    _tlog(p2, ext_state=True)
    d2 = read_log(p2)
    assert "EXTENDED_SYS_STATE" in d2.flight_state.source
    segs2 = flight_segments(d2.position_targets["SET_POSITION_TARGET_LOCAL_NED"], d2.flight_state,
                            500_000, d2.t_end_us)
    # landed_state TAKEOFF until 7 s: not in the segment
    assert [((a - d2.t0_us) / 1e6, (b - d2.t0_us) / 1e6) for a, b in segs2] == \
        [pytest.approx((7.0, 15.0), abs=1e-3)]


def test_stale_target_splits_segments():
    t = np.array([0, 100_000, 200_000, 1_000_000, 1_100_000], dtype=np.int64)
    tg = PositionTargets(t, np.zeros((5, 3)), np.zeros(5), "test")
    assert flight_segments(tg, None, 500_000, 2_000_000) == [Segment(0, 700_000), Segment(1_000_000, 1_600_000)]
    st = FlightState(np.array([0, 150_000], dtype=np.int64), np.array([True, False]), "test", 10**9)
    assert flight_segments(tg, st, 500_000, 2_000_000) == [Segment(0, 150_000)]


# --------------------------------------------------------------------------- .bin
def _df(path, n: int = 200) -> None:
    """A DataFlash log (the documented binary layout, FMT records first) of a GUIDED flight:
    ATT, XKF1 and PSCN/PSCE/PSCD at 10 Hz, MODE GUIDED at 2 s, LOITER at 15 s, ARM at 1 s."""
    fmts = {"ATT": (129, "Qffffff", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw"),
            "XKF1": (130, "QBfff", "TimeUS,C,PN,PE,PD"),
            "PSCN": (131, "Qfff", "TimeUS,DPN,TPN,PN"), "PSCE": (132, "Qfff", "TimeUS,DPE,TPE,PE"),
            "PSCD": (133, "Qfff", "TimeUS,DPD,TPD,PD"), "MODE": (134, "QBB", "TimeUS,Mode,ModeNum"),
            "ARM": (135, "QB", "TimeUS,ArmState")}
    out = [b"\xa3\x95\x80" + struct.pack("<BB4s16s64s", 128, 89, b"FMT", b"BBnNZ",
                                          b"Type,Length,Name,Format,Columns")]
    for name, (i, f, cols) in fmts.items():
        out.append(b"\xa3\x95\x80" + struct.pack("<BB4s16s64s", i, 3 + struct.calcsize("<" + f),
                                                  name.encode(), f.encode(), cols.encode()))

    def rec(name, *vals):
        i, f, _ = fmts[name]
        out.append(b"\xa3\x95" + bytes([i]) + struct.pack("<" + f, *vals))

    rec("ARM", 1_000_000, 1)
    rec("MODE", 2_000_000, 4, 4)
    for k in range(n):
        t = 100_000 + k * 100_000
        if t == 15_000_000:
            rec("MODE", t, 5, 5)
        rec("ATT", t, 0.0, 0.0, 0.0, 0.0, 30.0, 30.0)
        rec("XKF1", t + 10, 0, 1.0, 2.0, -5.0)
        rec("PSCN", t + 20, 0.0, 1.5 + 0.01 * k, 1.0)
        rec("PSCE", t + 30, 0.0, 2.5, 2.0)
        rec("PSCD", t + 40, 0.0, -5.5, -5.0)
    path.write_bytes(b"".join(out))


def test_dataflash_psc_targets_and_segments(tmp_path):
    p = tmp_path / "g.bin"
    _df(p)
    d = read_log(p)
    tg = d.position_targets["PSCN/PSCE/PSCD"]
    assert len(tg) == 200 and tg.fields_set() == ("x", "y", "z")
    # TPN, TPE, TPD (m, NED) -> ENU (TPE, TPN, -TPD)
    assert tg.pos[0].tolist() == pytest.approx([2.5, 1.5, 5.5])
    segs = flight_segments(tg, d.flight_state, 500_000, d.t_end_us)
    assert [(a / 1e6, b / 1e6) for a, b in segs] == [pytest.approx((2.0, 15.0), abs=1e-4)]
    # no yaw in PSC*: the reference's yaw is the autopilot's attitude target (ATT.DesYaw 30 deg)
    from tools.cmd_replay import log_reference

    info, ref, segs2, anchor = log_reference(d, "auto", None, 500_000)
    assert segs2 == segs and anchor == segs[0].t0_us
    assert "ATT.DesRoll/DesPitch/DesYaw" in info["fields"]["psi"]
    r = ref(1.0)
    assert r[3] == pytest.approx(math.pi / 2 - math.radians(30.0))
    # t = 1 s after the anchor (2 s) is 3 s on the log's clock: PSCN sample k = 29 (TPN 1.79)
    assert r[:3].tolist() == pytest.approx([2.5, 1.79, 5.5], abs=1e-3)


def test_shared_bin_has_no_position_target(shared_logs):
    """The shared .bin is a STABILIZE flight: its PSCN format is declared, never written."""
    d = read_log(shared_logs / "arducopter-stabilize.bin")
    assert d.position_targets == {}
    assert pick_target(d.position_targets) is None


# --------------------------------------------------------------------------- .ulg
def _ulog(src, path) -> None:
    """The shared PX4 sample with a trajectory_setpoint topic added by pyulog's writer (position
    NED, yaw; x NaN in the first half: "not controlled") and vehicle_status switched to
    OFFBOARD armed over the middle third."""
    from pyulog import ULog

    u = ULog(str(src), ["vehicle_local_position", "vehicle_attitude", "vehicle_status"])
    lp = next(d for d in u.data_list if d.name == "vehicle_local_position")
    vs = next(d for d in u.data_list if d.name == "vehicle_status")
    ts = lp.data["timestamp"]
    t_a, t_b = ts[len(ts) // 3], ts[2 * len(ts) // 3]
    inside = (vs.data["timestamp"] >= t_a) & (vs.data["timestamp"] < t_b)
    vs.data["nav_state"] = np.where(inside, 14, vs.data["nav_state"]).astype(vs.data["nav_state"].dtype)
    vs.data["arming_state"] = np.where(inside, 2, vs.data["arming_state"]).astype(vs.data["arming_state"].dtype)
    fields = [("uint64_t", 0, "timestamp"), ("float", 3, "position"), ("float", 0, "yaw")]
    fmt = copy.copy(u.message_formats["vehicle_local_position"])
    fmt.name, fmt.fields = "trajectory_setpoint", fields
    u.message_formats["trajectory_setpoint"] = fmt
    sp = copy.copy(lp)
    sp.name, sp.msg_id, sp.multi_id = "trajectory_setpoint", max(d.msg_id for d in u.data_list) + 1, 0
    fd = []
    for name, typ in [("timestamp", "uint64_t"), ("position[0]", "float"), ("position[1]", "float"),
                      ("position[2]", "float"), ("yaw", "float")]:
        f = copy.copy(lp.field_data[0])
        f.field_name, f.type_str = name, typ
        fd.append(f)
    sp.field_data = fd
    n = len(ts)
    x = np.where(np.arange(n) < n // 2, np.nan, 1.0).astype(np.float32)
    sp.data = {"timestamp": ts.copy(), "position[0]": x, "position[1]": np.full(n, 2.0, np.float32),
               "position[2]": np.full(n, -3.0, np.float32), "yaw": np.full(n, 0.25, np.float32)}
    u.data_list.append(sp)
    u.write_ulog(str(path))


def test_ulog_trajectory_setpoint(shared_logs, tmp_path):
    d0 = read_log(shared_logs / "px4-quad-sample.ulg")
    assert d0.position_targets == {}  # the sample has no trajectory_setpoint
    p = tmp_path / "t.ulg"
    _ulog(shared_logs / "px4-quad-sample.ulg", p)
    d = read_log(p)
    tg = d.position_targets["trajectory_setpoint"]
    assert len(tg) == len(d.position)
    # NaN x (NED north -> ENU y) is "not set", kept as NaN, not a reference
    n = len(tg)
    assert np.isnan(tg.pos[: n // 2, 1]).all() and (tg.pos[n // 2:, 1] == 1.0).all()
    assert (tg.pos[:, 0] == 2.0).all() and (tg.pos[:, 2] == 3.0).all()
    assert tg.psi == pytest.approx(np.full(n, math.pi / 2 - 0.25), abs=1e-6)
    assert "OFFBOARD" in d.flight_state.source
    segs = flight_segments(tg, d.flight_state, 500_000, d.t_end_us)
    assert len(segs) == 1
    ts = d.position.t_us
    assert ts[n // 3] - 1_000_000 <= segs[0].t0_us <= ts[n // 3] + 1_000_000
    assert ts[2 * n // 3] - 1_000_000 <= segs[0].t1_us <= ts[2 * n // 3] + 1_000_000


# --------------------------------------------------------------------------- the reference
def test_target_reference_interpolates_each_field_and_falls_back():
    t = np.array([0, 1_000_000, 2_000_000], dtype=np.int64)
    pos = np.array([[0.0, 0.0, 1.0], [1.0, np.nan, 2.0], [2.0, 4.0, 3.0]])
    psi = np.array([3.0, -3.0, np.nan])  # unwrapped: 3.0 -> 2 pi - 3.0
    f, used = target_reference(PositionTargets(t, pos, psi, "t"), 500_000)
    assert used == {"x": "target", "y": "target", "z": "target", "psi": "target"}
    r = f(1.0)  # 1.5 s on the log's clock
    # y between its two samples only; psi held after its last (t = 1 s)
    assert r.tolist() == pytest.approx([1.5, 3.0, 2.5, 2 * math.pi - 3.0])
    assert f(-5.0).tolist() == pytest.approx([0.0, 0.0, 1.0, 3.0])  # held before the first
    g, used = target_reference(PositionTargets(t, pos, np.full(3, np.nan), "t"), 0,
                               yaw_fallback=(np.array([0]), np.array([0.7])))
    assert used["psi"] == "fallback" and g(1.0)[3] == pytest.approx(0.7)
    with pytest.raises(ValueError, match="sets no psi"):
        target_reference(PositionTargets(t, pos, np.full(3, np.nan), "t"), 0)


def test_pick_target_named_missing_is_a_clear_error():
    with pytest.raises(ValueError, match="no position target PSCN/PSCE/PSCD .*none"):
        pick_target({}, "PSCN/PSCE/PSCD")
    assert pick_target({}) is None
