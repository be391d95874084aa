"""mavbridge.crosscheck, mavbridge.outcome, mavbridge.handover's mode encodings."""
import math

import pytest
from pymavlink import mavutil

from mavbridge.bridge import FlightResult
from mavbridge.crosscheck import CrossCheck
from mavbridge.handover import mode_command
from mavbridge.outcome import exit_code, judge

M = mavutil.mavlink
LEVEL = (1.0, 0.0, 0.0, 0.0)
TILTED = (math.cos(0.25), math.sin(0.25), 0.0, 0.0)  # 28.6 deg roll


def test_crosscheck_accepts_its_own_shaped_setpoints_and_flags_another_controller():
    cc = CrossCheck()
    for k in range(40):  # the vehicle reports what we sent, 0.1 s later (input shaping)
        t = 0.02 * k
        cc.sent(t, LEVEL, 0.5)
        if k % 5 == 0:
            assert cc.target(t + 0.1, LEVEL, 0.52) == ""
    assert cc.targets > 0 and cc.mismatched == 0
    cc2 = CrossCheck()
    why = ""
    for k in range(40):  # somebody else's zero-thrust setpoints win two times in three
        t = 0.02 * k
        cc2.sent(t, LEVEL, 0.5)
        why = cc2.target(t, TILTED if k % 3 else LEVEL, 0.0 if k % 3 else 0.5) or why
    assert "another controller" in why
    assert CrossCheck().foreign(2) == "" and "another source" in CrossCheck().foreign(3)


def _res(**kw):
    r = FlightResult(took_off=True, disarmed=True, touchdown_speed=0.4)
    for k, v in kw.items():
        setattr(r, k, v)
    return r


@pytest.mark.parametrize("kw, outcome, code", [
    ({}, "landed", 0),
    ({"touchdown_speed": 1.3}, "hard-landing", 8),
    ({"touchdown_speed": None}, "hard-landing", 8),
    ({"failsafe_kind": "stale", "touchdown_speed": None}, "failsafe-landed", 3),
    ({"failsafe_kind": "diverged"}, "diverged", 5),
    ({"failsafe_kind": "refused"}, "diverged", 5),
    ({"failsafe_kind": "stop"}, "aborted", 4),
    ({"disarmed": False}, "disarm-refused", 6),
    ({"link_lost": True, "disarmed": False}, "lost-link", 7),
    ({"took_off": False, "disarmed": False}, "aborted", 4),
])
def test_outcomes_tell_the_checked_facts(kw, outcome, code):
    assert judge(_res(**kw)) == outcome and exit_code(outcome) == code


def test_landing_modes_of_the_autopilots():
    flag = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert mode_command(M.MAV_AUTOPILOT_PX4, "land") == ((flag, 4, 6), 6 << 24 | 4 << 16, 0xFFFF0000)
    assert mode_command(M.MAV_AUTOPILOT_PX4, "hold")[1] == 3 << 24 | 4 << 16
    assert mode_command(M.MAV_AUTOPILOT_ARDUPILOTMEGA, "land") == ((flag, 9), 9, 0xFFFFFFFF)
    assert mode_command(M.MAV_AUTOPILOT_ARDUPILOTMEGA, "hold")[1] == 17
    assert mode_command(M.MAV_AUTOPILOT_GENERIC, "land") is None
