"""How the vehicle presents itself on the wire: PX4 (default) or ArduCopter.

Both personalities fly the same airframe; they differ in what a peer sees and may do:

============================  =========================================  ==========================================
                              PX4 (``--autopilot px4``)                  ArduPilot (``--autopilot ardupilot``)
============================  =========================================  ==========================================
HEARTBEAT autopilot           MAV_AUTOPILOT_PX4 (12)                     MAV_AUTOPILOT_ARDUPILOTMEGA (3)
HEARTBEAT type                MAV_TYPE_QUADROTOR (2)                     MAV_TYPE_QUADROTOR (2)
custom_mode                   main << 16 | sub << 24                     ArduCopter mode number
modes taking setpoints        OFFBOARD (6 << 16)                         GUIDED (4), GUIDED_NOGPS (20)
boot mode                     AUTO.LOITER ("Hold", 0x03040000)           STABILIZE (0)
thrust 0..1                   u1 = g thrust / MPC_THR_HOVER (0.5)        climb rate, (thrust - 0.5) 2 WPNAV_SPEED_UP/DN;
                                                                         GUID_OPTIONS bit 3: u1 = g thrust / MOT_THST_HOVER
quaternion                    normalised if | |q| - 1 | <= 0.1           rejected unless | |q| - 1 | <= 1e-3
body rates                    any subset used as feed-forward            all three or none (partial: rejected)
thrust ignored (bit 64)       previous thrust kept                       rejected
setpoint loss                 COM_OF_LOSS_T -> hold level, land, disarm  GUID_TIMEOUT -> level, hold altitude
default streams               ATTITUDE 50 Hz, LOCAL_POSITION_NED 50 ...  none but HEARTBEAT until SET_MESSAGE_INTERVAL
parameter encoding            bytewise (int32 bits in the float)         C cast (the value as a float)
============================  =========================================  ==========================================

The PX4 identity is the default because MAVSDK and most offboard examples expect PX4 on
UDP 14540 (docs/design.md §Conventions, "What real peers need of a vehicle"); the ArduPilot one
reproduces what was measured on a real ArduCopter SITL (same section, "ArduCopter SITL").
"""
from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from mavwire.modes import ARDUCOPTER, px4_custom_mode

__all__ = ["Mode", "Personality", "PX4", "ARDUPILOT", "personality", "px4_custom_mode",
           "ParamSpec"]

M = mavlink
_AUTO_FLAGS = (M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
               | M.MAV_MODE_FLAG_GUIDED_ENABLED)
_MAN = M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
_STAB = M.MAV_MODE_FLAG_STABILIZE_ENABLED
_GUID = M.MAV_MODE_FLAG_GUIDED_ENABLED


@dataclass(frozen=True)
class Mode:
    """A flight mode.

    Attributes
    ----------
    name : str
        As the autopilot's tools show it (``"OFFBOARD"``, ``"AUTO.LOITER"``, ``"GUIDED_NOGPS"``).
    custom_mode : int
        HEARTBEAT custom_mode.
    behaviour : str
        What the simulated vehicle does in it: ``"setpoint"`` (tracks SET_ATTITUDE_TARGET),
        ``"hold"`` (brakes, holds altitude), ``"land"`` (brakes, descends, disarms on the ground).
    flags : int
        base_mode bits besides CUSTOM_MODE_ENABLED and SAFETY_ARMED.
    armable : bool
        Whether arming is allowed in it.
    """

    name: str
    custom_mode: int
    behaviour: str
    flags: int = 0
    armable: bool = True


@dataclass(frozen=True)
class ParamSpec:
    """A parameter: wire name and type, the live setting it shows (``attr`` of
    :class:`sim.vehicle.params_store.Tunables`) times ``scale``, allowed range, read-only."""

    name: str
    type: int
    attr: str
    scale: float = 1.0
    lo: float = float("-inf")
    hi: float = float("inf")
    readonly: bool = False


_COMMON_SIM_PARAMS = (
    ParamSpec("SIM_ATT_WN", M.MAV_PARAM_TYPE_REAL32, "att_wn", lo=1.0, hi=200.0),
    ParamSpec("SIM_ATT_ZETA", M.MAV_PARAM_TYPE_REAL32, "att_zeta", lo=0.1, hi=3.0),
    ParamSpec("SIM_YAW_WN", M.MAV_PARAM_TYPE_REAL32, "yaw_wn", lo=0.5, hi=200.0),
    ParamSpec("SIM_YAW_ZETA", M.MAV_PARAM_TYPE_REAL32, "yaw_zeta", lo=0.1, hi=3.0),
    ParamSpec("SIM_MOT_TAU", M.MAV_PARAM_TYPE_REAL32, "motor_tau", lo=0.0, hi=0.5),
)


@dataclass(frozen=True)
class Personality:
    """Wire identity and autopilot rules (module docstring)."""

    name: str
    autopilot: int
    modes: tuple[Mode, ...]
    boot_mode: str
    land_mode: str            # mode entered by MAV_CMD_NAV_LAND and by failsafes
    hold_mode: str            # mode of the PX4 failsafe's hold phase
    default_rates: dict
    params: tuple[ParamSpec, ...]
    param_bytewise: bool
    quat_tol: float
    strict_setpoints: bool    # ArduPilot: partial rates / ignored thrust are rejected
    reject_result: int        # COMMAND_ACK result when arming/disarming is refused
    capabilities: int
    flight_sw_version: int
    base_flags: int = 0       # base_mode bits present in every mode

    def mode(self, name: str) -> Mode:
        for m in self.modes:
            if m.name == name:
                return m
        raise KeyError(name)

    def mode_by_custom(self, custom_mode: int) -> Mode | None:
        """The mode with this custom_mode (PX4: sub-mode 0 of AUTO means LOITER), or None."""
        for m in self.modes:
            if m.custom_mode == custom_mode:
                return m
        return None

    def mode_from_do_set_mode(self, p1: float, p2: float, p3: float) -> Mode | None:
        """MAV_CMD_DO_SET_MODE: p1 base mode (CUSTOM_MODE_ENABLED must be set), p2 custom
        mode (PX4: main mode), p3 custom sub mode (PX4 only). None: no such mode."""
        def i(v):
            return 0 if v != v else int(v)  # NaN -> 0
        if not i(p1) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        if self.autopilot == M.MAV_AUTOPILOT_PX4:
            return self.mode_by_custom(px4_custom_mode(i(p2), i(p3)))
        return self.mode_by_custom(i(p2))

    def base_mode(self, mode: Mode, armed: bool) -> int:
        b = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mode.flags | self.base_flags
        if armed:
            b |= M.MAV_MODE_FLAG_SAFETY_ARMED
        return b


_PX4_MODES = (
    Mode("MANUAL", px4_custom_mode(1), "hold", _MAN | _STAB),
    Mode("ALTCTL", px4_custom_mode(2), "hold", _MAN | _STAB),
    Mode("POSCTL", px4_custom_mode(3), "hold", _MAN | _STAB | _GUID),
    Mode("AUTO.LOITER", px4_custom_mode(4, 3), "hold", _AUTO_FLAGS),
    Mode("AUTO.RTL", px4_custom_mode(4, 5), "land", _AUTO_FLAGS, armable=False),
    Mode("AUTO.LAND", px4_custom_mode(4, 6), "land", _AUTO_FLAGS, armable=False),
    Mode("OFFBOARD", px4_custom_mode(6), "setpoint", _AUTO_FLAGS),
    Mode("STABILIZED", px4_custom_mode(7), "hold", _MAN | _STAB),
)

_PX4_CAPS = (M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
             | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
             | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
_ARDU_CAPS = (M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
              | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
              | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)

PX4 = Personality(
    name="px4",
    autopilot=M.MAV_AUTOPILOT_PX4,
    modes=_PX4_MODES,
    boot_mode="AUTO.LOITER",
    land_mode="AUTO.LAND",
    hold_mode="AUTO.LOITER",
    default_rates={"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0,
                   "HOME_POSITION": 0.5, "LOCAL_POSITION_NED": 50.0,
                   "GLOBAL_POSITION_INT": 10.0, "ODOMETRY": 30.0, "ATTITUDE_QUATERNION": 50.0,
                   "ATTITUDE_TARGET": 10.0, "ATTITUDE": 50.0},
    params=(
        ParamSpec("MPC_THR_HOVER", M.MAV_PARAM_TYPE_REAL32, "hover", lo=0.05, hi=0.95),
        ParamSpec("COM_OF_LOSS_T", M.MAV_PARAM_TYPE_REAL32, "loss_timeout", lo=0.05, hi=60.0),
        ParamSpec("COM_DISARM_LAND", M.MAV_PARAM_TYPE_REAL32, "land_disarm_delay", lo=0.0, hi=60.0),
        ParamSpec("COM_DISARM_PRFLT", M.MAV_PARAM_TYPE_REAL32, "preflight_disarm", lo=0.0, hi=600.0),
        ParamSpec("MPC_LAND_SPEED", M.MAV_PARAM_TYPE_REAL32, "land_speed", lo=0.1, hi=5.0),
        ParamSpec("MAV_SYS_ID", M.MAV_PARAM_TYPE_INT32, "sysid", readonly=True),
        ParamSpec("MAV_TYPE", M.MAV_PARAM_TYPE_INT32, "mav_type", readonly=True),
    ) + _COMMON_SIM_PARAMS,
    param_bytewise=True,
    quat_tol=0.1,
    strict_setpoints=False,
    reject_result=M.MAV_RESULT_TEMPORARILY_REJECTED,
    capabilities=_PX4_CAPS,
    flight_sw_version=(1 << 24) | (15 << 16) | (0 << 8) | 255,   # v1.15.0 release
)

_ARDU_MODES = (
    Mode("STABILIZE", ARDUCOPTER["STABILIZE"], "hold"),
    Mode("ALT_HOLD", ARDUCOPTER["ALT_HOLD"], "hold"),
    Mode("GUIDED", ARDUCOPTER["GUIDED"], "setpoint", _GUID),
    Mode("LOITER", ARDUCOPTER["LOITER"], "hold", _GUID),
    Mode("RTL", ARDUCOPTER["RTL"], "land", _GUID, armable=False),
    Mode("LAND", ARDUCOPTER["LAND"], "land", armable=False),
    Mode("BRAKE", ARDUCOPTER["BRAKE"], "hold", _GUID),
    Mode("GUIDED_NOGPS", ARDUCOPTER["GUIDED_NOGPS"], "setpoint"),
)

ARDUPILOT = Personality(
    name="ardupilot",
    autopilot=M.MAV_AUTOPILOT_ARDUPILOTMEGA,
    modes=_ARDU_MODES,
    boot_mode="STABILIZE",
    land_mode="LAND",
    hold_mode="LOITER",
    default_rates={"HEARTBEAT": 1.0},
    params=(
        ParamSpec("MOT_THST_HOVER", M.MAV_PARAM_TYPE_REAL32, "hover", lo=0.125, hi=0.6875),
        ParamSpec("GUID_OPTIONS", M.MAV_PARAM_TYPE_INT32, "guid_options", lo=0, hi=2**31 - 1),
        ParamSpec("GUID_TIMEOUT", M.MAV_PARAM_TYPE_REAL32, "guid_timeout", lo=0.1, hi=5.0),
        ParamSpec("WPNAV_SPEED_UP", M.MAV_PARAM_TYPE_REAL32, "speed_up", scale=100.0, lo=10.0, hi=1000.0),
        ParamSpec("WPNAV_SPEED_DN", M.MAV_PARAM_TYPE_REAL32, "speed_down", scale=100.0, lo=10.0, hi=500.0),
        ParamSpec("LAND_SPEED", M.MAV_PARAM_TYPE_INT16, "land_speed", scale=100.0, lo=30.0, hi=200.0),
        ParamSpec("SYSID_THISMAV", M.MAV_PARAM_TYPE_INT16, "sysid", readonly=True),
        ParamSpec("FRAME_CLASS", M.MAV_PARAM_TYPE_INT8, "frame_class", readonly=True),
    ) + _COMMON_SIM_PARAMS,
    param_bytewise=False,
    quat_tol=1e-3,
    strict_setpoints=True,
    reject_result=M.MAV_RESULT_FAILED,
    capabilities=_ARDU_CAPS,
    flight_sw_version=(4 << 24) | (6 << 16) | (0 << 8) | 255,    # 4.6.0 official
    base_flags=_MAN | _STAB,
)


def personality(name: str) -> Personality:
    """``"px4"`` or ``"ardupilot"``."""
    if name == "px4":
        return PX4
    if name == "ardupilot":
        return ARDUPILOT
    raise ValueError(f"unknown autopilot personality {name!r}; use px4 or ardupilot")
