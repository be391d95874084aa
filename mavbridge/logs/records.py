"""What the log readers return: the sample streams and :class:`LogData` (named records).

Times are integer microseconds on the log's clock; positions world ENU (m); yaw the model's psi
(rad); attitude targets MAVLink roll, pitch, yaw (rad, NED/FRD). See :mod:`mavbridge.logs`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .flight_state import FlightState

__all__ = ["AttitudeSamples", "LogData", "PositionSamples", "YawSamples", "Targets", "Measurement",
           "FLAG_GLOBAL", "FLAG_XY_INVALID", "FLAG_Z_INVALID", "POSITION_SOURCES", "TIME_BASES",
           "TARGET_SOURCES", "MERGED"]

#: position sample flags (bits of ``PositionSamples.flags``)
FLAG_GLOBAL = 1        # derived from a global fix (flat earth about the first fix)
FLAG_XY_INVALID = 2    # the estimator flagged the horizontal position invalid (PX4 xy_valid = 0)
FLAG_Z_INVALID = 4     # ... the vertical position invalid (PX4 z_valid = 0)

#: ``position_source=`` choices per format, in the order ``"auto"`` tries them
POSITION_SOURCES = {
    "tlog": ("LOCAL_POSITION_NED+ODOMETRY", "LOCAL_POSITION_NED", "ODOMETRY", "GLOBAL_POSITION_INT"),
    "dataflash": ("XKF1", "NKF1", "POS"),
    "ulog": ("vehicle_local_position",),
}
TIME_BASES = ("auto", "record", "vehicle")
MERGED = "LOCAL_POSITION_NED+ODOMETRY"
TARGET_SOURCES = ("auto", "ATTITUDE_TARGET", "SET_ATTITUDE_TARGET")


# --------------------------------------------------------------------------- containers
@dataclass
class PositionSamples:
    """Accepted position samples: ``t_us`` (int64, strictly increasing), ``pos`` (N, 3) world
    ENU in m, ``flags`` (uint8, FLAG_* bits)."""

    t_us: np.ndarray
    pos: np.ndarray
    flags: np.ndarray

    def __len__(self) -> int:
        return int(self.t_us.shape[0])


@dataclass
class YawSamples:
    """Accepted yaw samples: ``t_us`` (int64, strictly increasing), ``psi`` model yaw in rad,
    wrapped to (-pi, pi] (the core unwraps it)."""

    t_us: np.ndarray
    psi: np.ndarray

    def __len__(self) -> int:
        return int(self.t_us.shape[0])


@dataclass
class Targets:
    """The vehicle's own attitude targets: MAVLink roll, pitch, yaw (rad, NED/FRD) and thrust
    (0..1; NaN where the log has none), at ``t_us``."""

    t_us: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    thrust: np.ndarray
    source: str

    def __len__(self) -> int:
        return int(self.t_us.shape[0])


@dataclass
class AttitudeSamples:
    """The vehicle's measured attitude: MAVLink roll, pitch, yaw (rad, NED/FRD) at ``t_us``
    (strictly increasing), for identification (``gsq identify``); ``source`` names the field."""

    t_us: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    source: str

    def __len__(self) -> int:
        return int(self.t_us.shape[0])


class Measurement(NamedTuple):
    """One position sample with the newest yaw at or before it (see ``LogData.measurements``)."""

    t_s: float        # seconds since the log's first record
    t_us: int         # the log's clock, us
    pos: np.ndarray   # (3,) world ENU, m
    psi: float        # model yaw, rad
    flags: int        # FLAG_* bits
    yaw_age_s: float  # age of that yaw at t


@dataclass
class LogData:
    """What :func:`read_log` found in a log.

    Attributes
    ----------
    path : Path
    format : str
        ``"tlog"``, ``"dataflash"`` or ``"ulog"``.
    position_source, yaw_source : str
        The messages and fields the samples come from.
    time_base : str
        What ``t_us`` counts (see the module docstring).
    sysid : int or None
        The vehicle's MAVLink system id (tlog).
    t0_us, t_end_us : int
        First and last time of the records the reader used.
    epoch_offset_us : int or None
        Add to a ``t_us`` to get us since the Unix epoch (tlog); None when the log's clock is
        the vehicle's boot clock only.
    position : PositionSamples
    yaw : YawSamples
    targets : Targets or None
        The vehicle's own attitude targets, when the log has them.
    attitude : AttitudeSamples or None
        The measured roll, pitch and yaw (tlog ATTITUDE, .bin ATT Roll/Pitch/Yaw, .ulg
        vehicle_attitude q), when the log has them.
    hover_thrust : (t_us, value) arrays or None
        The autopilot's own hover-thrust estimate (.bin CTUN.ThH), when the log has it.
    autopilot : int or None
        MAV_AUTOPILOT of the vehicle's HEARTBEAT (tlog), 3 for a .bin (ArduPilot), 12 for a
        .ulg (PX4).
    messages : dict
        Records read per message type (the types the reader decodes).
    rejected : dict
        ``{stream: {reason: count}}`` for streams ``position``, ``yaw``, ``target``, ``file``.
    notes : list of str
        Things the summary must say (derived positions, invalid-estimate flags).
    origin : dict or None
        The first fix when positions are derived from a global fix.
    """

    path: Path
    format: str
    position_source: str
    yaw_source: str
    time_base: str
    sysid: int | None
    t0_us: int
    t_end_us: int
    epoch_offset_us: int | None
    position: PositionSamples
    yaw: YawSamples
    targets: Targets | None
    messages: dict = field(default_factory=dict)
    rejected: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    origin: dict | None = None
    attitude: AttitudeSamples | None = None
    hover_thrust: tuple | None = None
    autopilot: int | None = None
    #: the autopilot's own position targets by source (:mod:`mavbridge.logs.targets`)
    position_targets: dict = field(default_factory=dict)
    #: whether the vehicle was flying its position target (mode, armed, in the air), or None
    flight_state: FlightState | None = None

    def n_rejected(self, stream: str | None = None) -> int:
        streams = [stream] if stream else list(self.rejected)
        return sum(sum(self.rejected.get(s, {}).values()) for s in streams)

    def measurements(self) -> list[Measurement]:
        """Each position sample paired with the newest yaw at or before it (samples before the
        first yaw are left out). A convenience view; replay pairs at each control step."""
        j = np.searchsorted(self.yaw.t_us, self.position.t_us, side="right") - 1
        out = []
        for i in np.nonzero(j >= 0)[0].tolist():
            t = int(self.position.t_us[i])
            ty = int(self.yaw.t_us[j[i]])
            out.append(Measurement((t - self.t0_us) * 1e-6, t, self.position.pos[i],
                                   float(self.yaw.psi[j[i]]), int(self.position.flags[i]),
                                   (t - ty) * 1e-6))
        return out

    def summary(self) -> dict:
        """JSON-serialisable description (part of ``gsq replay``'s summary)."""
        p = self.position

        def span(t):
            return [(int(t[0]) - self.t0_us) * 1e-6, (int(t[-1]) - self.t0_us) * 1e-6] if len(t) else None

        return {
            "path": str(self.path), "format": self.format,
            "position_source": self.position_source, "yaw_source": self.yaw_source,
            "targets_source": self.targets.source if self.targets is not None else None,
            "time_base": self.time_base, "sysid": self.sysid,
            "log_span_s": (self.t_end_us - self.t0_us) * 1e-6,
            "position_samples": len(p), "yaw_samples": len(self.yaw),
            "target_samples": len(self.targets) if self.targets is not None else 0,
            "position_span_s": span(p.t_us),
            "messages": dict(sorted(self.messages.items())),
            "rejected": {k: dict(sorted(v.items())) for k, v in sorted(self.rejected.items()) if v},
            "notes": list(self.notes), "origin": self.origin,
        }
