"""Handshake profiles: how the bridge takes control of a vehicle and gives it back.

Each profile is a small non-blocking state machine that the loop calls once per control step
while it streams idle setpoints (``update`` returns ``"running"``, ``"done"`` or raises
:class:`HandshakeError`). Timeouts are on the monotonic clock.

- ``px4``: stream setpoints for ``presend`` seconds (PX4 refuses OFFBOARD without a stream),
  switch to OFFBOARD (DO_SET_MODE 1, 6, 0) until the HEARTBEAT shows it, then arm
  (COMPONENT_ARM_DISARM 1) until the HEARTBEAT shows armed.
- ``ardupilot``: read GUID_OPTIONS and refuse unless bit 3 (value 8) is set (otherwise ArduCopter
  reads ``thrust`` as a climb rate), switch to GUIDED_NOGPS (mode 20), then arm.
- ``none``: the user arms and switches mode; the bridge waits until the vehicle is armed.

Release: ``disarm`` (COMPONENT_ARM_DISARM 0) once the vehicle is on the ground.
"""
from __future__ import annotations

import time

from mavwire.modes import ARDUCOPTER, px4_mode

from .link import Link, mavlink
from .telemetry import Telemetry

__all__ = ["HandshakeError", "Handshake", "make_handshake"]


class HandshakeError(RuntimeError):
    """The vehicle did not accept control (reason in the message)."""


class Handshake:
    """Base: arm-and-mode sequence with retries."""

    name = "none"

    def __init__(self, link: Link, telem: Telemetry, *, rate_hz: float, timeout: float = 10.0,
                 presend: float = 1.0, clock=time.monotonic) -> None:
        self.link, self.telem, self.clock = link, telem, clock
        self.rate_hz, self.timeout, self.presend = rate_hz, timeout, presend
        self.t0 = clock()
        self.ticks = 0
        self.stage = "start"
        self._last_cmd = -1e9
        self.log: list[str] = []

    def _say(self, text: str) -> None:
        self.log.append(text)

    def _retry(self, command: int, *params: float, every: float = 1.0) -> None:
        now = self.clock()
        if now - self._last_cmd >= every:
            self._last_cmd = now
            self.link.command_long(command, *params)
        result = self.link.acks.get(command)
        if result not in (None, mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS):
            self._say(f"{self.stage}: COMMAND_ACK result {result}, retrying")
            self.link.acks.pop(command, None)

    def _check_timeout(self) -> None:
        if self.clock() - self.t0 > self.timeout:
            raise HandshakeError(f"{self.name} handshake timed out in stage {self.stage!r} after "
                                 f"{self.timeout:.0f} s (armed={self.telem.armed}, "
                                 f"custom_mode={self.telem.custom_mode:#x})")

    def update(self) -> str:
        """Advance by one control step; ``"done"`` when the bridge has control."""
        self.ticks += 1
        self._check_timeout()
        self.stage = "wait for arming by the user"
        return "done" if self.telem.armed else "running"

    def disarm(self) -> None:
        self.link.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)

    def in_control(self) -> bool:
        """Does the vehicle still fly our setpoints? (its HEARTBEAT shows the profile's mode; for
        ``none``: it is armed). False when the autopilot's own failsafe or a pilot took over."""
        return self.telem.armed

    def _mode_then_arm(self, mode_ok: bool, set_mode) -> str:
        if self.stage in ("start", "mode"):
            self.stage = "mode"
            if not mode_ok:
                set_mode()
                return "running"
            self.stage = "arm"
            self._last_cmd = -1e9
            self._say("mode accepted")
        if not self.telem.armed:
            self._retry(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            return "running"
        self._say("armed")
        return "done"


class PX4Handshake(Handshake):
    name = "px4"

    def in_control(self) -> bool:
        return self.telem.armed and (self.telem.custom_mode & 0x00FF0000) == px4_mode("OFFBOARD")

    def update(self) -> str:
        self.ticks += 1
        self._check_timeout()
        if self.ticks < self.presend * self.rate_hz:
            self.stage = "presend"
            return "running"
        if self.stage == "presend":
            self.stage = "mode"
        offboard = px4_mode("OFFBOARD")
        mode_ok = (self.telem.custom_mode & 0x00FF0000) == offboard
        return self._mode_then_arm(mode_ok, lambda: self._retry(
            mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0))


class ArduPilotHandshake(Handshake):
    name = "ardupilot"

    def in_control(self) -> bool:
        return self.telem.armed and self.telem.custom_mode == ARDUCOPTER["GUIDED_NOGPS"]

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        self.guid_options = None

    def update(self) -> str:
        self.ticks += 1
        self._check_timeout()
        if self.guid_options is None:
            self.stage = "read GUID_OPTIONS"
            for value in self.telem.params.get("GUID_OPTIONS", []):
                self.guid_options = int(value)
            if self.guid_options is None:
                now = self.clock()
                if now - self._last_cmd >= 1.0:
                    self._last_cmd = now
                    self.link.mav.param_request_read_send(self.link.target_system,
                                                          self.link.target_component, b"GUID_OPTIONS", -1)
                return "running"
            if not self.guid_options & 8:
                raise HandshakeError(
                    f"ArduPilot GUID_OPTIONS = {self.guid_options}: bit 3 (value 8) is not set, so the "
                    "vehicle would read thrust as a climb rate; set GUID_OPTIONS to include 8")
            self.stage = "start"
            self._last_cmd = -1e9
        mode_ok = self.telem.custom_mode == ARDUCOPTER["GUIDED_NOGPS"]
        return self._mode_then_arm(mode_ok, lambda: self._retry(
            mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            ARDUCOPTER["GUIDED_NOGPS"]))


def make_handshake(profile: str, link: Link, telem: Telemetry, **kw) -> Handshake:
    try:
        cls = {"px4": PX4Handshake, "ardupilot": ArduPilotHandshake, "none": Handshake}[profile]
    except KeyError:
        raise ValueError(f"unknown profile {profile!r}") from None
    return cls(link, telem, **kw)
