"""Flight-mode encodings of the autopilots on the wire (HEARTBEAT.custom_mode, DO_SET_MODE).

PX4: ``custom_mode = main << 16 | sub << 24`` (px4_custom_mode.h); DO_SET_MODE takes
param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = main, param3 = sub.
ArduCopter: ``custom_mode`` is the mode number; DO_SET_MODE param2 = number.
"""
from __future__ import annotations

__all__ = ["NOT_VEHICLE_TYPES", "MAV_AUTOPILOT_INVALID", "PX4_MAIN", "PX4_AUTO_SUB",
           "px4_custom_mode", "px4_mode", "px4_mode_name", "ARDUCOPTER",
           "arducopter_mode_name"]

#: HEARTBEAT.type values that are not vehicles (MAV_TYPE_GCS 6, ONBOARD_CONTROLLER 18, GIMBAL 26,
#: ADSB 27, CAMERA 30): the bridge's link and the log readers never lock onto them
NOT_VEHICLE_TYPES = frozenset({6, 18, 26, 27, 30})
#: HEARTBEAT.autopilot of a component that is no autopilot
MAV_AUTOPILOT_INVALID = 8

#: PX4 main modes
PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6,
            "STABILIZED": 7}
#: PX4 AUTO sub modes
PX4_AUTO_SUB = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's custom_mode encoding of numeric modes: ``main << 16 | sub << 24``."""
    return (int(main) & 0xFF) << 16 | (int(sub) & 0xFF) << 24


def px4_mode(main: str, sub: str | None = None) -> int:
    """custom_mode of a PX4 mode by name, e.g. ``px4_mode("OFFBOARD")`` = 6 << 16,
    ``px4_mode("AUTO", "LAND")``."""
    return px4_custom_mode(PX4_MAIN[main], PX4_AUTO_SUB[sub] if sub else 0)


def px4_mode_name(custom_mode: int) -> str:
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    names = {v: k for k, v in PX4_MAIN.items()}
    subs = {v: k for k, v in PX4_AUTO_SUB.items()}
    name = names.get(main, f"MAIN{main}")
    return f"{name}.{subs.get(sub, sub)}" if main == PX4_MAIN["AUTO"] and sub else name


#: ArduCopter mode numbers (ArduCopter/mode.h)
ARDUCOPTER = {"STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5,
              "RTL": 6, "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "FLIP": 14,
              "AUTOTUNE": 15, "POSHOLD": 16, "BRAKE": 17, "THROW": 18, "AVOID_ADSB": 19,
              "GUIDED_NOGPS": 20, "SMART_RTL": 21}


def arducopter_mode_name(custom_mode: int) -> str:
    return {v: k for k, v in ARDUCOPTER.items()}.get(custom_mode, f"MODE{custom_mode}")
