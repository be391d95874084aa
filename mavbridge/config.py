"""The bridge's configuration: the ``[bridge]`` table of the project's TOML file.

Every field has a default a user can keep on the simulated vehicle; ``gsq fly --help`` lists
the command-line flags that override them. See docs/bridge.md for the meaning of each.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

from gs_core.config import from_table, load_toml
from gs_core.step_shaping import STEP_ACCEL

__all__ = ["BridgeConfig", "PROFILES", "TIMING_MODES"]

PROFILES = ("px4", "ardupilot", "none")
TIMING_MODES = ("rate", "event")


@dataclass(frozen=True)
class BridgeConfig:
    """Connection, handshake, loop, limits and failsafe settings of the bridge.

    Attributes
    ----------
    connect : str
        pymavlink connection string (``udpout:127.0.0.1:14540``, ``tcp:HOST:5760``,
        ``/dev/ttyUSB0,921600``...). Loopback by default.
    profile : {"px4", "ardupilot", "none"}
        Handshake: PX4 (stream setpoints, OFFBOARD, arm), ArduPilot (GUIDED_NOGPS, arm, raw
        thrust with GUID_OPTIONS bit 3) or none (the user arms and switches mode).
    source_system, source_component : int
        Our own ids (default: component MAV_COMP_ID_ONBOARD_COMPUTER on system 1, a companion
        computer beside the autopilot).
    target_system, target_component : int
        The vehicle; 0 = lock onto the first autopilot heard.
    rate_hz : float
        Control rate; must equal 1 / the table's dt.
    timing : {"rate", "event"}
        ``rate``: a fixed-rate loop on the monotonic clock. ``event``: one step per control
        period of vehicle time, driven by the vehicle's own timestamps (lowest latency; the
        mode for a lockstep vehicle).
    stale_timeout : float
        Position telemetry older than this (s) triggers the failsafe.
    hover_thrust : float
        The vehicle's normalised hover thrust (thrust = hover_thrust u1 / g).
    max_tilt_deg, max_rate_dps : float
        Setpoint limits.
    thrust_min, thrust_max : float
        Normalised thrust bounds of the setpoints.
    descent_rate : float
        Average vertical speed of the landing leg, m/s.
    climb_rate : float
        Average vertical speed of the take-off leg, m/s.
    run_accel : float
        Mean acceleration of the plan's run-in leg into a mission that starts moving and its
        run-out leg after one that ends moving, m/s^2 (0: none; the reference's velocity then
        jumps at the mission's start and end). gs_core.flight_plan.flight_plan.
    step_accel : float
        Peak vertical acceleration of the smooth transitions the plan flies for a mission's
        height steps (the Lissajous'), m/s^2 (0: the steps as they are); tracking is still
        scored against the steps. gs_core.step_shaping.
    spool_s : float
        Seconds the plan holds the vehicle on the ground before it climbs (its motors spool up;
        ArduCopter lifts off 1.5-2 s after its first command), s (0: none).
    air_u1_min : float
        Least thrust per mass the core commands to a vehicle flown through attitude setpoints
        (profile tables), as a fraction of g: an autopilot at zero throttle has no attitude
        authority (ArduCopter at spin-min), so the core never asks for less in the air.
    telemetry_hz : float
        Rate requested for LOCAL_POSITION_NED and ATTITUDE with SET_MESSAGE_INTERVAL.
    signing_key : str
        Key file for MAVLink 2 signing ("" = off).
    table : str
        Gain table file (.npz) for ``gsq fly --config`` ("" = design one from the config, which
        needs the design extra; on a companion computer give the file).
    connect_timeout : float
        Seconds to wait for the vehicle's heartbeat and first telemetry.
    handshake_timeout : float
        Seconds for the mode switch and arming.
    failsafe_action : {"land", "hold_then_land"}
        What the failsafe commands the autopilot to do (its own LAND mode at once, or its
        position hold for ``hold_s`` seconds first; mavbridge.handover).
    hold_s : float
        Seconds of position hold of ``hold_then_land``.
    land_timeout : float
        Seconds the bridge watches the autopilot land after a hand-over before giving up.
    link_timeout : float
        Seconds without a HEARTBEAT after which the link counts as lost.
    max_track_error : float
        Estimated tracking error that counts as divergence, m.
    max_est_tilt_deg : float
        Estimated tilt that counts as divergence, deg.
    min_height, max_speed, max_accel : float
        What the reference may ask (checked before take-off): height above the take-off ground
        while airborne (m), speed (m/s), acceleration (m/s^2); its tilt is limited by
        ``max_tilt_deg``.
    crosscheck : bool
        Watch for a second controller (the vehicle's ATTITUDE_TARGET, other sources' setpoints).
    """

    connect: str = "udpout:127.0.0.1:14540"
    profile: str = "px4"
    source_system: int = 1
    source_component: int = 191
    target_system: int = 0
    target_component: int = 0
    rate_hz: float = 100.0
    timing: str = "rate"
    stale_timeout: float = 0.5
    hover_thrust: float = 0.5
    max_tilt_deg: float = 35.0
    max_rate_dps: float = 220.0
    thrust_min: float = 0.0
    thrust_max: float = 1.0
    descent_rate: float = 0.5
    climb_rate: float = 1.0
    spool_s: float = 2.0
    run_accel: float = 1.0
    step_accel: float = STEP_ACCEL
    air_u1_min: float = 0.3
    telemetry_hz: float = 50.0
    signing_key: str = ""
    table: str = ""
    connect_timeout: float = 15.0
    handshake_timeout: float = 10.0
    failsafe_action: str = "land"
    hold_s: float = 5.0
    land_timeout: float = 120.0
    link_timeout: float = 3.0
    max_track_error: float = 5.0
    max_est_tilt_deg: float = 60.0
    min_height: float = 0.5
    max_speed: float = 15.0
    max_accel: float = 8.0
    crosscheck: bool = True

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f"bridge.profile must be one of {PROFILES}, got {self.profile!r}")
        if self.timing not in TIMING_MODES:
            raise ValueError(f"bridge.timing must be one of {TIMING_MODES}, got {self.timing!r}")
        if not isinstance(self.connect, str) or not self.connect:
            raise ValueError("bridge.connect must be a pymavlink connection string")
        for name in ("source_system", "source_component", "target_system", "target_component"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 255:
                raise ValueError(f"bridge.{name} must be an integer 0..255, got {v!r}")
        if self.source_system == 0:
            raise ValueError("bridge.source_system must be 1..255")
        for name in ("rate_hz", "stale_timeout", "hover_thrust", "max_tilt_deg", "max_rate_dps",
                     "thrust_max", "descent_rate", "climb_rate", "telemetry_hz",
                     "connect_timeout", "handshake_timeout", "hold_s", "land_timeout", "link_timeout",
                     "max_track_error", "max_est_tilt_deg", "min_height", "max_speed", "max_accel"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"bridge.{name} must be a finite number > 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        if not 0.0 <= self.thrust_min < self.thrust_max <= 1.0 or not 0 < self.hover_thrust < 1:
            raise ValueError("bridge: need 0 <= thrust_min < thrust_max <= 1 and 0 < hover_thrust < 1")
        for name in ("spool_s", "air_u1_min", "run_accel", "step_accel"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"bridge.{name} must be a finite number >= 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.air_u1_min >= 1.0:
            raise ValueError(f"bridge.air_u1_min must be below 1 (a fraction of g), got {self.air_u1_min}")
        if self.failsafe_action not in ("land", "hold_then_land"):
            raise ValueError(f"bridge.failsafe_action must be 'land' or 'hold_then_land', "
                             f"got {self.failsafe_action!r}")
        if not isinstance(self.crosscheck, bool):
            raise ValueError(f"bridge.crosscheck must be true or false, got {self.crosscheck!r}")
        if self.max_tilt_deg >= 90:
            raise ValueError(f"bridge.max_tilt_deg must be below 90, got {self.max_tilt_deg}")
        for name in ("signing_key", "table"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"bridge.{name} must be a path (string)")

    @classmethod
    def from_toml(cls, path: str | Path) -> "BridgeConfig":
        """The ``[bridge]`` table of a TOML file (other tables are left to their owners); an
        unknown key or a bad value is a ``ValueError`` naming the file (gs_core.config)."""
        return from_table(cls, load_toml(path).get("bridge", {}), "bridge", source=path)

    def with_overrides(self, **kw) -> "BridgeConfig":
        """A copy with the given fields replaced (``None`` values are ignored)."""
        return replace(self, **{k: v for k, v in kw.items() if v is not None})

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz
