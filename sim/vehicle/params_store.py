"""Live settings and the MAVLink parameter protocol view of them.

:class:`Tunables` holds the values that a parameter write may change while the vehicle flies
(hover thrust, timeouts, attitude-loop gains, ...). :class:`ParamStore` exposes a
personality's :class:`~sim.vehicle.personality.ParamSpec` list over PARAM_REQUEST_LIST /
PARAM_REQUEST_READ / PARAM_SET: names, indices, MAV_PARAM_TYPE, range checks and the wire
encoding of integers (PX4: *bytewise*, the int32's bits in the float field; ArduPilot: *C cast*,
the integer's value as a float).
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from .config import VehicleConfig
from .personality import ParamSpec, Personality

__all__ = ["Tunables", "ParamStore"]

_FLOAT_TYPES = (mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_REAL64)
_INT_FMT = {mavlink.MAV_PARAM_TYPE_UINT8: "<B", mavlink.MAV_PARAM_TYPE_INT8: "<b",
            mavlink.MAV_PARAM_TYPE_UINT16: "<H", mavlink.MAV_PARAM_TYPE_INT16: "<h",
            mavlink.MAV_PARAM_TYPE_UINT32: "<I", mavlink.MAV_PARAM_TYPE_INT32: "<i"}


@dataclass
class Tunables:
    """Settings a parameter write changes at run time (SI units)."""

    hover: float
    loss_timeout: float
    offboard_fresh: float
    failsafe_hold: float
    land_speed: float
    land_disarm_delay: float
    preflight_disarm: float
    guid_timeout: float
    guid_options: int
    speed_up: float
    speed_down: float
    att_wn: float
    att_zeta: float
    yaw_wn: float
    yaw_zeta: float
    motor_tau: float
    sysid: int
    mav_type: int = mavlink.MAV_TYPE_QUADROTOR
    frame_class: int = 1  # ArduCopter FRAME_CLASS 1 = quad

    @classmethod
    def from_config(cls, cfg: VehicleConfig) -> "Tunables":
        return cls(hover=cfg.hover, loss_timeout=cfg.offboard_loss_timeout,
                   offboard_fresh=cfg.offboard_fresh, failsafe_hold=cfg.failsafe_hold,
                   land_speed=cfg.descent_speed, land_disarm_delay=cfg.land_disarm_delay,
                   preflight_disarm=cfg.preflight_disarm, guid_timeout=cfg.guid_timeout,
                   guid_options=cfg.guid_options, speed_up=cfg.speed_up,
                   speed_down=cfg.speed_down, att_wn=cfg.att_wn, att_zeta=cfg.att_zeta,
                   yaw_wn=cfg.yaw_wn, yaw_zeta=cfg.yaw_zeta, motor_tau=cfg.motor_tau,
                   sysid=cfg.sysid)


class ParamStore:
    """The parameter table of one personality over a :class:`Tunables`.

    ``on_change(name)`` is called after a successful write (e.g. to re-tune the attitude loop).
    """

    def __init__(self, personality: Personality, tunables: Tunables, on_change=None) -> None:
        self.specs: tuple[ParamSpec, ...] = personality.params
        self.bytewise = personality.param_bytewise
        self.tunables = tunables
        self.on_change = on_change
        self._index = {s.name: i for i, s in enumerate(self.specs)}

    def __len__(self) -> int:
        return len(self.specs)

    @property
    def names(self) -> list[str]:
        return [s.name for s in self.specs]

    def index(self, name: str) -> int | None:
        return self._index.get(name)

    def value(self, name: str) -> float | int:
        """The parameter's value in its wire unit (e.g. cm/s for WPNAV_SPEED_UP)."""
        s = self.specs[self._index[name]]
        v = getattr(self.tunables, s.attr) * s.scale
        return v if s.type in _FLOAT_TYPES else int(round(v))

    def encode(self, name: str) -> tuple[float, int]:
        """(param_value float field, param_type) as sent in PARAM_VALUE."""
        s = self.specs[self._index[name]]
        v = self.value(name)
        if s.type in _FLOAT_TYPES:
            return float(v), s.type
        if self.bytewise:
            raw = struct.pack(_INT_FMT[s.type], int(v)).ljust(4, b"\0")
            return struct.unpack("<f", raw)[0], s.type
        return float(v), s.type

    def decode(self, name: str, wire_value: float) -> float | int:
        """Value of a PARAM_SET's float field for this parameter."""
        s = self.specs[self._index[name]]
        if s.type in _FLOAT_TYPES:
            return float(wire_value)
        if self.bytewise:
            raw = struct.pack("<f", wire_value)
            size = struct.calcsize(_INT_FMT[s.type])
            return struct.unpack(_INT_FMT[s.type], raw[:size])[0]
        if not math.isfinite(wire_value):
            raise ValueError("not finite")
        return int(round(wire_value))

    def set(self, name: str, wire_value: float) -> str | None:
        """Apply a PARAM_SET. Returns None on success, else the reason it was refused
        (unknown, read-only, not finite, out of range); the value is then unchanged."""
        i = self._index.get(name)
        if i is None:
            return "unknown"
        s = self.specs[i]
        if s.readonly:
            return "read-only"
        try:
            v = self.decode(name, wire_value)
        except (ValueError, struct.error, OverflowError):
            return "not finite"
        if isinstance(v, float) and not math.isfinite(v):
            return "not finite"
        if not s.lo <= v <= s.hi:
            return "out of range"
        new = v / s.scale
        setattr(self.tunables, s.attr, int(new) if isinstance(v, int) and s.scale == 1 else new)
        if self.on_change is not None:
            self.on_change(name)
        return None
