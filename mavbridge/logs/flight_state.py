"""Where the vehicle was flying its position target: the flight state of each format and the
segments of a replay.

A target is *fresh* while its newest sample is at most the stale timeout old. A *segment* is a
stretch where the target is fresh and the flight state says the vehicle flies it: armed, in the
target-flying mode (ArduPilot GUIDED, PX4 OFFBOARD), in the air. A tlog's HEARTBEAT is believed
for :data:`STATE_TIMEOUT_S` (3 s: it comes at 1 Hz); the .bin and .ulg states are logged on
change. Take-off and landing are outside the segments: ArduCopter's LAND and PX4's land are other
modes, take-off in GUIDED precedes the first SET_POSITION_TARGET_LOCAL_NED, and a landed state
of TAKEOFF or LANDING is not IN_AIR (see :mod:`mavbridge.logs.targets` for the fields read).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mavwire.modes import ARDUCOPTER, PX4_MAIN
from .targets import PositionTargets

__all__ = ["FlightState", "Segment", "StateBeat", "LandedState", "STATE_TIMEOUT_S",
           "tlog_flight_state", "dataflash_flight_state", "ulog_flight_state",
           "state_from_samples", "flight_segments", "in_segments"]

#: how long one flight state sample (e.g. a 1 Hz HEARTBEAT) is believed, s
STATE_TIMEOUT_S = 3.0
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_ACTIVE = 4
MAV_LANDED_STATE_IN_AIR = 2
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12

#: PX4 vehicle_status.nav_state NAVIGATION_STATE_OFFBOARD, arming_state ARMING_STATE_ARMED
PX4_NAV_STATE_OFFBOARD = 14
PX4_ARMING_STATE_ARMED = 2
_ON_CHANGE_US = 1 << 62  # states logged on change are believed until the next sample


@dataclass
class FlightState:
    """Whether the vehicle was flying its position target, sampled: ``ok[k]`` holds from
    ``t_us[k]`` until the next sample, for at most ``timeout_us``; ``source`` says what was read."""

    t_us: np.ndarray
    ok: np.ndarray
    source: str
    timeout_us: int = int(STATE_TIMEOUT_S * 1e6)

    def __len__(self) -> int:
        return int(self.t_us.shape[0])


class StateBeat(NamedTuple):
    """The vehicle's HEARTBEAT: time (us), custom_mode, base_mode, system_status."""

    t_us: int
    custom_mode: int
    base_mode: int
    system_status: int


class LandedState(NamedTuple):
    """The vehicle's EXTENDED_SYS_STATE: time (us), landed_state (MAV_LANDED_STATE)."""

    t_us: int
    landed_state: int


class Segment(NamedTuple):
    """A stretch [t0_us, t1_us) where the vehicle flew its position target."""

    t0_us: int
    t1_us: int


def _target_mode(autopilot: int | None, custom_mode: int) -> bool:
    if autopilot == MAV_AUTOPILOT_PX4:
        return (custom_mode >> 16) & 0xFF == PX4_MAIN["OFFBOARD"]
    return custom_mode == ARDUCOPTER["GUIDED"]


def tlog_flight_state(heartbeats: list[StateBeat], extended: list[LandedState], autopilot: int | None) -> FlightState | None:
    """The flight state of a tlog's vehicle.

    ``heartbeats``: the vehicle's HEARTBEATs (:class:`StateBeat`) in time order; ``extended``:
    its EXTENDED_SYS_STATE (:class:`LandedState`).
    Flying the target: armed, GUIDED (ArduPilot) / OFFBOARD (PX4), and in the air: landed_state
    IN_AIR (the newest at or before the HEARTBEAT, not older than the state timeout) where the log
    has EXTENDED_SYS_STATE, else system_status ACTIVE.
    """
    if not heartbeats:
        return None
    t = np.array([h.t_us for h in heartbeats], dtype=np.int64)
    mode = np.array([_target_mode(autopilot, h.custom_mode) for h in heartbeats], bool)
    armed = np.array([bool(h.base_mode & MAV_MODE_FLAG_SAFETY_ARMED) for h in heartbeats], bool)
    timeout = int(STATE_TIMEOUT_S * 1e6)
    if extended:
        # one state stream: each HEARTBEAT and EXTENDED_SYS_STATE sample re-evaluates it
        te = np.array([e.t_us for e in extended], dtype=np.int64)
        le = np.array([e.landed_state for e in extended], dtype=np.int64)
        tt = np.union1d(t, te)
        jh = np.searchsorted(t, tt, side="right") - 1
        je = np.searchsorted(te, tt, side="right") - 1
        okh = (jh >= 0) & (tt - t[np.maximum(jh, 0)] <= timeout)
        oke = (je >= 0) & (tt - te[np.maximum(je, 0)] <= timeout)
        ok = okh & oke & mode[np.maximum(jh, 0)] & armed[np.maximum(jh, 0)] \
            & (le[np.maximum(je, 0)] == MAV_LANDED_STATE_IN_AIR)
        src = ("HEARTBEAT (armed, GUIDED/OFFBOARD) and EXTENDED_SYS_STATE (landed_state IN_AIR)")
        return FlightState(tt, ok, src, timeout)
    air = np.array([h.system_status == MAV_STATE_ACTIVE for h in heartbeats], bool)
    src = "HEARTBEAT (armed, GUIDED/OFFBOARD, system_status ACTIVE: in the air)"
    return FlightState(t, mode & armed & air, src, timeout)


def state_from_samples(streams: list, source: str, timeout_us: int) -> FlightState | None:
    """A flight state that is ok where every stream's newest sample says ok.

    ``streams``: ``(t_us, ok)`` array pairs (each in time order), e.g. mode, arming, landed. A
    stream with no sample before a time makes the state not ok there; a sample is believed
    until the next one (not for a limited time: logged on change).
    """
    streams = [(np.asarray(t, dtype=np.int64), np.asarray(o, bool)) for t, o in streams]
    if not streams or any(t.shape[0] == 0 for t, _ in streams):
        return None
    tt = streams[0][0]
    for t, _ in streams[1:]:
        tt = np.union1d(tt, t)
    ok = np.ones(tt.shape, bool)
    for t, o in streams:
        j = np.searchsorted(t, tt, side="right") - 1
        ok &= (j >= 0) & o[np.maximum(j, 0)]
    return FlightState(tt, ok, source, timeout_us)


def dataflash_flight_state(state: dict) -> FlightState | None:
    """ArduPilot .bin: flying the position target while MODE.ModeNum is GUIDED and ARM.ArmState
    armed (both logged on change). ``state["mode"]``, ``state["arm"]``: records with ``t_us`` and
    ``values`` ((ModeNum,), (ArmState,)). None without MODE records."""
    streams = []
    mode, arm = state.get("mode", []), state.get("arm", [])
    if mode:
        streams.append(([r.t_us for r in mode], [r.values[0] == ARDUCOPTER["GUIDED"] for r in mode]))
    if arm:
        streams.append(([r.t_us for r in arm], [r.values[0] == 1 for r in arm]))
    fstate = None
    if mode:
        src = "MODE.ModeNum GUIDED" + (", ARM.ArmState armed" if arm else " (no ARM records)")
        fstate = state_from_samples(streams, src, _ON_CHANGE_US)
    return fstate

def ulog_flight_state(topics: dict) -> FlightState | None:
    """PX4 .ulg: flying the position target while vehicle_status says nav_state OFFBOARD and
    arming_state ARMED, and vehicle_land_detected.landed = 0 where the log has it (all logged on
    change). None without vehicle_status.nav_state."""
    streams = []
    vs = topics.get("vehicle_status")
    src = None
    if vs is not None and "nav_state" in vs and len(vs["timestamp"]):
        streams.append((vs["timestamp"], np.asarray(vs["nav_state"]) == PX4_NAV_STATE_OFFBOARD))
        src = "vehicle_status nav_state OFFBOARD"
        if "arming_state" in vs:
            streams.append((vs["timestamp"], np.asarray(vs["arming_state"]) == PX4_ARMING_STATE_ARMED))
            src += ", arming_state ARMED"
        ld = topics.get("vehicle_land_detected")
        if ld is not None and "landed" in ld and len(ld["timestamp"]):
            streams.append((ld["timestamp"], np.asarray(ld["landed"]) == 0))
            src += ", vehicle_land_detected.landed = 0"
    fstate = state_from_samples(streams, src, _ON_CHANGE_US) if streams else None
    return fstate

# --------------------------------------------------------------------------- segments
def _intervals(t: np.ndarray, ok: np.ndarray, hold_us: int, end_us: int | None = None) -> list:
    """Merged [a, b) where ``ok[k]`` holds from t[k] to min(t[k+1], t[k] + hold_us)."""
    out: list = []
    n = t.shape[0]
    tl = t.tolist()
    okl = ok.tolist()
    for k in range(n):
        if not okl[k]:
            continue
        a = tl[k]
        b = a + hold_us
        if k + 1 < n:
            b = min(b, tl[k + 1])
        elif end_us is not None:
            b = min(b, max(end_us, a))
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return out


def flight_segments(targets: PositionTargets, state: FlightState | None, max_age_us: int,
                    end_us: int | None = None) -> list[Segment]:
    """The segments where the target was fresh (its newest sample at most ``max_age_us`` old)
    and the flight state, when known, says the vehicle flew it; ``end_us`` bounds the last."""
    if targets is None or len(targets) == 0:
        return []
    fresh = _intervals(targets.t_us, np.ones(len(targets), bool), int(max_age_us), end_us)
    if state is None:
        return [Segment(int(a), int(b)) for a, b in fresh if b > a]
    flying = _intervals(state.t_us, state.ok, int(state.timeout_us), end_us)
    out = []
    i = j = 0
    while i < len(fresh) and j < len(flying):
        a = max(fresh[i][0], flying[j][0])
        b = min(fresh[i][1], flying[j][1])
        if b > a:
            out.append(Segment(int(a), int(b)))
        if fresh[i][1] < flying[j][1]:
            i += 1
        else:
            j += 1
    return out


def in_segments(t_us, segments: list[Segment]) -> np.ndarray:
    """Boolean mask: which times lie in one of the segments."""
    t = np.asarray(t_us, dtype=np.int64)
    m = np.zeros(t.shape, bool)
    for s in segments:
        m |= (t >= s.t0_us) & (t < s.t1_us)
    return m
