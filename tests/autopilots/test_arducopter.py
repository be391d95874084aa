"""ArduCopter SITL (``../shared/autopilots/arducopter``, ``--speedup 5``): start, handshake,
its own position controller, its failsafes, and the bridge (``gsq fly``) as it is today."""
from __future__ import annotations

import pytest

from gs_core.reference import make_scenario
from mavbridge.outcome_check import check_flight
from mavbridge.position_target import fly_and_check

pytestmark = pytest.mark.integration

HOVER_THRUST = 0.39  # MOT_THST_HOVER of the SITL quad


def test_ready_streams_and_the_bridge_handshake_arms_guided_nogps_then_guid_timeout_levels_and_holds(
        arducopter, attitude_flight, tmp_path):
    ap = arducopter
    r = ap.ready
    assert ap.alive and ap.connect == f"tcp:127.0.0.1:{5760 + 10 * ap.instance}"
    # EKF origin and pre-arm checks before LOCAL_POSITION_NED streams (about 40 s of vehicle time)
    assert r["origin_s"] <= r["position_s"] and 30.0 < r["vehicle_s"] < 60.0, r
    out = attitude_flight(ap, tmp_path / "f.tlog", hover_thrust=HOVER_THRUST).run()
    assert out["armed_mode"] == "GUIDED_NOGPS", out
    assert out["handshake_log"] == ["mode accepted", "armed"]
    silent = out["silent"]
    assert silent and out["height_at_silence"] > 2.0
    # GUID_TIMEOUT (3 s): then level and hold the height with its own z controller, still GUIDED_NOGPS
    after = [s for s in silent if s[0] >= 3.5]
    assert after and all(s[4] == "GUIDED_NOGPS" and s[5] for s in silent), silent[-1]
    assert max(s[2] for s in after) < 2.0 and max(s[3] for s in after) < 2.0  # pitch, roll deg
    heights = [s[1] for s in after]
    assert max(heights) - min(heights) < 0.3 and min(heights) > 1.5, heights
    # LAND (DO_SET_MODE 9) brings it down and it disarms itself
    assert "disarmed_after_land_s" in out, out["modes"]
    facts = check_flight(tmp_path / "f.tlog")
    assert facts.ok, facts.summary()


def test_its_own_position_controller_flies_the_tangent_yaw_circle_and_lands(arducopter, tmp_path):
    rec, facts = fly_and_check(arducopter.connect, "ardupilot", make_scenario("circle-tangent"), feedforward=True,
                               log_base=str(tmp_path / "circle"), rmse_bound=0.5)
    assert rec.outcome == "landed", rec.messages
    assert "takeoff_s" in rec.events and rec.skipped < rec.steps // 20
    # measured 0.31 m here (README: 0.27 m); 0.5 m bounds a working position-target path
    assert facts.ok, facts.summary()


def test_position_target_stream_loss_holds_position_then_land_disarms(arducopter, tmp_path):
    mission = make_scenario("hover", x0=1.0, y0=-1.0, z0=2.5, duration=6.0)
    rec, facts = fly_and_check(arducopter.connect, "ardupilot", mission, feedforward=True,
                               log_base=str(tmp_path / "silent"), silence=(11.0, 6.0))  # the mission (a hover) starts at 9.3 s
    assert rec.events.get("silent_mode") == "GUIDED", rec.messages  # no failsafe: it keeps the target
    silent = [r for r in rec.rows if r[1] == "silent"]
    assert len(silent) > 100
    err = max(((r[4] - 1.0) ** 2 + (r[5] + 1.0) ** 2 + (r[6] - 2.5) ** 2) ** 0.5 for r in silent)
    assert err < 0.3, err  # holds the last position target
    assert rec.outcome == "landed" and facts.ok, facts.summary()


def test_gsq_fly_hover_designed_for_arducopter_sitl_lands(start_stack, gsq_fly, tmp_path):
    """The bridge with the profile identified on ArduCopter SITL (at --speedup 5, on the
    vehicle's clock): take-off, hover, the touchdown leg, disarm (by COMPONENT_ARM_DISARM, or,
    where ArduCopter's land detector has not seen the landing and it refuses, by its LAND mode on
    the ground), every outcome fact checked on the autopilot's own telemetry. Measured in
    December 2026: landed, RMSE 0.20-0.56 m, touchdown 0.26-0.47 m/s."""
    ap = start_stack("arducopter", speedup=5.0)
    cfg = tmp_path / "b.toml"
    cfg.write_text("[bridge]\nland_timeout = 30.0\n")  # bounded: the test's wall time
    rc, m, out, facts = gsq_fly(ap, tmp_path / "bridge-hover", "--scenario", "hover", "--set", "duration=5",
                                "--vehicle-profile", "arducopter-sitl", "--config", str(cfg))
    assert rc == 0 and m["outcome"] == "landed", out
    assert m["disarmed"] and m["touchdown_speed_mps"] < 1.0, out
    assert m["rmse_pos_m"] < 0.8, out  # the facts below: the same bound on the logged CSV
    assert facts.ok, (rc, m.get("outcome"), m.get("rmse_pos_m"), facts.summary())
