"""Hand the vehicle back to its autopilot: its own landing (or hold) mode, over DO_SET_MODE.

The bridge's failsafe. The bridge stops streaming setpoints and commands the autopilot's own
mode, so the vehicle's estimator (not the bridge's dead reckoning) brings it down:

=============  ===========================================  ==================================
autopilot      ``land``                                     ``hold`` (position hold)
=============  ===========================================  ==================================
PX4            AUTO.LAND (DO_SET_MODE 1, 4, 6)              AUTO.LOITER (DO_SET_MODE 1, 4, 3)
ArduPilot      LAND (DO_SET_MODE 1, 9)                      BRAKE (DO_SET_MODE 1, 17)
=============  ===========================================  ==================================

``hold_then_land`` holds for ``hold_s`` seconds, then lands. The command is repeated once a
second until the HEARTBEAT shows the mode. :class:`Handover` is a non-blocking state machine the
bridge calls while it keeps its own HEARTBEAT going and reads telemetry.
"""
from __future__ import annotations

from mavwire.modes import ARDUCOPTER, PX4_AUTO_SUB, PX4_MAIN, px4_mode

from .link import mavlink

__all__ = ["Handover", "ACTIONS", "mode_command"]

ACTIONS = ("land", "hold_then_land")

_PX4 = {"land": (PX4_MAIN["AUTO"], PX4_AUTO_SUB["LAND"]), "hold": (PX4_MAIN["AUTO"], PX4_AUTO_SUB["LOITER"])}
_ARDU = {"land": ARDUCOPTER["LAND"], "hold": ARDUCOPTER["BRAKE"]}


def mode_command(autopilot: int, what: str) -> tuple[tuple[float, ...], int, int] | None:
    """(DO_SET_MODE params, expected custom_mode, mask of custom_mode to compare) for ``what``
    ("land" or "hold") on an autopilot of type ``autopilot`` (HEARTBEAT.autopilot), or None if
    the bridge does not know that autopilot's modes."""
    flag = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        main, sub = _PX4[what]
        return (flag, main, sub), px4_mode("AUTO", "LAND" if what == "land" else "LOITER"), 0xFFFF0000
    if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
        n = _ARDU[what]
        return (flag, n), n, 0xFFFFFFFF
    return None


class Handover:
    """Command the autopilot's own mode and watch it land.

    Parameters
    ----------
    link : mavbridge.link.Link
    telem : mavbridge.telemetry.Telemetry
        Must know the vehicle's ``autopilot`` (from its HEARTBEAT).
    action : {"land", "hold_then_land"}
    hold_s : float
        Seconds of position hold before landing (``hold_then_land``).
    now : float
        Monotonic time of the hand-over, s.

    Attributes
    ----------
    stage : str
        "hold", "land" (commanding), "landing" (the HEARTBEAT shows the land mode), or
        "unsupported" (unknown autopilot: the bridge can only stop streaming and rely on the
        autopilot's own offboard-loss failsafe).
    accepted_at : float or None
        When the HEARTBEAT first showed the commanded mode.
    """

    def __init__(self, link, telem, *, action: str = "land", hold_s: float = 5.0, now: float) -> None:
        if action not in ACTIONS:
            raise ValueError(f"failsafe action must be one of {ACTIONS}, got {action!r}")
        self.link, self.telem = link, telem
        self.t0 = now
        self.hold_s = float(hold_s)
        self.stage = "hold" if action == "hold_then_land" else "land"
        self.accepted_at: float | None = None
        self._last_cmd = -1e9
        self.log: list[str] = []
        if mode_command(telem.autopilot, "land") is None:
            self.stage = "unsupported"

    def _mode_is(self, what: str) -> bool:
        cmd = mode_command(self.telem.autopilot, what)
        return cmd is not None and (self.telem.custom_mode & cmd[2]) == (cmd[1] & cmd[2])

    def update(self, now: float) -> str:
        """Advance; returns the stage. Sends DO_SET_MODE at most once a second."""
        if self.stage == "unsupported":
            return self.stage
        if self.stage == "hold":
            if self._mode_is("hold"):
                if self.accepted_at is None:
                    self.accepted_at = now
                    self.log.append("hold mode shown by the vehicle")
                if now - self.accepted_at >= self.hold_s:
                    self.stage, self.accepted_at, self._last_cmd = "land", None, -1e9
            elif now - self.t0 > 5.0:  # the vehicle will not hold: land at once
                self.log.append("hold mode not shown within 5 s: landing instead")
                self.stage, self._last_cmd = "land", -1e9
            self._command("hold", now)
            return self.stage
        if self._mode_is("land"):
            if self.accepted_at is None:
                self.accepted_at = now
                self.log.append("land mode shown by the vehicle")
            self.stage = "landing"
            return self.stage
        self._command("land", now)
        return self.stage

    def _command(self, what: str, now: float) -> None:
        if now - self._last_cmd < 1.0 or self._mode_is(what):
            return
        self._last_cmd = now
        params, _, _ = mode_command(self.telem.autopilot, what)
        self.link.command_long(mavlink.MAV_CMD_DO_SET_MODE, *params)
