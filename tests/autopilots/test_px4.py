"""PX4 SIH (``../shared/autopilots/px4``, speed factor 2): start, handshake, its own position
controller, its offboard-loss failsafe, and the bridge (``gsq fly``) as it is today."""
from __future__ import annotations

import pytest

from gs_core.reference import make_scenario
from mavbridge.outcome_check import check_flight
from mavbridge.position_target import fly_and_check

pytestmark = pytest.mark.integration

HOVER_THRUST = 0.5  # MPC_THR_HOVER (true SIH hover about 0.49)


def test_ready_streams_and_the_bridge_handshake_arms_offboard_then_offboard_loss_is_px4s_failsafe(
        px4, attitude_flight, tmp_path):
    ap = px4
    r = ap.ready
    assert ap.alive and ap.connect == f"udpin:127.0.0.1:{14540 + ap.instance}" and ap.sysid == ap.instance + 1
    assert r["heartbeat_s"] <= r["prearm_s"] and r["vehicle_s"] < 20.0, r
    out = attitude_flight(ap, tmp_path / "f.tlog", hover_thrust=HOVER_THRUST).run()
    assert out["armed_mode"] == "OFFBOARD", out
    assert out["handshake_log"] == ["mode accepted", "armed"]
    silent = out["silent"]
    assert silent and out["height_at_silence"] > 2.0
    # COM_OF_LOSS_T (1 s), then PX4's failsafe takes the vehicle out of OFFBOARD (measured: POSCTL
    # about 3 s after the last setpoint) and keeps it armed
    left = next((s for s in silent if s[4] != "OFFBOARD"), None)
    assert left is not None and 1.0 <= left[0] <= 5.0 and left[5], (left, out["modes"])
    assert all(s[2] < 5.0 and s[3] < 5.0 for s in silent)  # level, pitch and roll in deg
    # AUTO.LAND (DO_SET_MODE 1, 4, 6) brings it down and it disarms itself
    assert "disarmed_after_land_s" in out, out["modes"]
    facts = check_flight(tmp_path / "f.tlog")
    assert facts.ok, facts.summary()


def test_its_own_position_controller_flies_the_tangent_yaw_circle_and_lands(px4, tmp_path):
    rec, facts = fly_and_check(px4.connect, "px4", make_scenario("circle-tangent"), feedforward=True,
                               log_base=str(tmp_path / "circle"), rmse_bound=1.2)
    assert rec.outcome == "landed", rec.messages
    assert rec.skipped < rec.steps // 20
    # measured 0.83 m in real time, 0.91 m at speed factor 2 (README: 0.78-0.86 m)
    assert facts.ok, facts.summary()


def test_position_target_stream_loss_is_px4s_failsafe_then_land_disarms(px4, tmp_path):
    mission = make_scenario("hover", x0=1.0, y0=-1.0, z0=2.5, duration=6.0)
    rec, facts = fly_and_check(px4.connect, "px4", mission, feedforward=True,
                               log_base=str(tmp_path / "silent"), silence=(13.5, 6.0))  # in the mission: PX4 SIH boots facing away, so the approach turns for ~6 s
    silent = [r for r in rec.rows if r[1] == "silent"]
    t0 = silent[0][2]
    left = next((r for r in silent if r[-2] != "OFFBOARD"), None)
    # COM_OF_LOSS_T (1 s) and then PX4's failsafe: out of OFFBOARD (measured: POSCTL 2-3 s after
    # the last target), still armed, no drift; without RC it then descends (measured 0.85 m/s)
    assert left is not None and 1.0 <= left[2] - t0 <= 5.0 and left[-1], rec.events
    assert rec.events.get("silent_mode") == left[-2]
    # its failsafe's drift from the last target (measured 1.003 and 1.005 m in two CI-like
    # runs of December 2026, under 1 m before, 1.70 m in a clean-clone run of 70d3b88): PX4's
    # behaviour, not the bridge's, bounded loosely
    assert max(((r[4] - 1.0) ** 2 + (r[5] + 1.0) ** 2) ** 0.5 for r in silent) < 2.5
    assert max(r[6] for r in silent) < 3.5
    # AUTO.LAND then disarms it (if the failsafe's descent has not already put it down)
    assert rec.outcome == "landed" and facts.ok, facts.summary()


def test_gsq_fly_hover_designed_for_px4_sih(start_stack, gsq_fly, tmp_path):
    """The bridge with the profile identified on PX4 SIH (gs_core/profiles/px4-sih.toml): a
    hover, take-off to landing, every outcome fact checked on the autopilot's own telemetry."""
    ap = start_stack("px4", speedup=1.0)  # real time: what a user runs
    rc, m, out, facts = gsq_fly(ap, tmp_path / "bridge-hover", "--scenario", "hover", "--set", "duration=5",
                                "--vehicle-profile", "px4-sih")
    # measured: it lands (the touchdown leg presses it down; its EKF height is 0.2-0.5 m off
    # the ground); PX4 refuses the first disarm, so AUTO.LAND on the ground disarms it: landed.
    # RMSE 0.31-0.55 m in five runs: an offset after the take-off that the integrator removes
    # slowly, SIH's estimator (docs/autopilots.md, "Why SIH was harder", item 2)
    assert rc == 0 and m["outcome"] == "landed", out
    assert m["disarmed"] and m["touchdown_speed_mps"] is not None and m["touchdown_speed_mps"] < 1.0, out
    assert m["rmse_pos_m"] < 0.8, out
    assert facts.ok, (rc, m.get("outcome"), m.get("rmse_pos_m"), facts.summary())
