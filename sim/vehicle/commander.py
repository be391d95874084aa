"""Arming, modes, setpoint freshness and failsafes: the autopilot's commander (pure).

Clocks: ``sim_t`` is simulated time; ``link_t`` is the clock the setpoint-stream rules are
measured on (simulated time in real-time mode, the wall clock in lockstep, where simulated
time stands still without setpoints; see docs/vehicle.md).

PX4 personality
    - OFFBOARD is entered (DO_SET_MODE) and armed in only if a setpoint arrived within the last
      ``offboard_fresh`` s (0.5), else TEMPORARILY_REJECTED.
    - Offboard loss: armed in OFFBOARD and no setpoint for COM_OF_LOSS_T (1 s) -> failsafe:
      AUTO.LOITER with level attitude at hover thrust (u1 = g) for ``failsafe_hold`` s (1), then
      AUTO.LAND (brake, descend at MPC_LAND_SPEED 0.7 m/s), disarm COM_DISARM_LAND (2 s) after
      touchdown. HEARTBEAT system_status is MAV_STATE_CRITICAL from the loss until disarmed or
      until a new mode is commanded; STATUSTEXT says what happens.
    - Auto-disarm: on the ground for COM_DISARM_LAND after having flown (any mode), or
      COM_DISARM_PRFLT (10 s) after arming without taking off.
ArduPilot personality
    - SET_ATTITUDE_TARGET is flown in GUIDED and GUIDED_NOGPS only. After entering the mode,
      and whenever no setpoint came for GUID_TIMEOUT (3 s), the vehicle levels and holds its
      altitude (climb rate 0), staying in the mode (STATUSTEXT once per timeout).
    - Thrust: a climb rate ``(thrust - 0.5) * 2 * WPNAV_SPEED_UP (or _DN)`` unless GUID_OPTIONS
      bit 3 (8) is set, then raw thrust ``u1 = g thrust / MOT_THST_HOVER``.
    - LAND disarms ``land_disarm_delay`` after touchdown.
Both
    - Disarming in the air needs the force magic (p2 = 21196); arming is refused in land modes.
      With a realistic inner loop the land detector must have seen the vehicle on the ground
      for ``land_detect`` s (1 s) first (sim.vehicle.inner_loop).
    - Hold modes brake and hold the altitude of mode entry; land modes brake and descend; on the
      ground both idle.
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from gs_core.model import IPHI, IPSI, ITHETA, IZ

from .attitude import AttitudeCommand
from .guidance import Guidance
from .params_store import Tunables
from .personality import Mode, Personality
from .setpoints import AttitudeTarget

__all__ = ["Commander"]

M = mavlink
_NEVER = -math.inf


class Commander:
    """The vehicle's mode and arming state machine (module docstring)."""

    def __init__(self, personality: Personality, tunables: Tunables, *, g: float = 9.8,
                 guidance: Guidance | None = None, land_detect: float = 0.0) -> None:
        self.p = personality
        self.tun = tunables
        self.g = float(g)
        self.guid = guidance if guidance is not None else Guidance(g)
        self.px4 = personality.autopilot == M.MAV_AUTOPILOT_PX4
        self.armed = False
        self.mode: Mode = personality.mode(personality.boot_mode)
        self.failsafe: str | None = None      # PX4 offboard loss: "hold", then "land"
        self.fs_t0 = 0.0
        self.guided_timeout = True            # ArduPilot: no (fresh) setpoint in GUIDED
        self.target: AttitudeTarget | None = None
        self.last_sp_link = _NEVER
        self.ref = [0.0, 0.0, 0.0]            # reference angles (rate-only setpoints integrate)
        self._last_update_t = None
        self.thrust_prev: float | None = None
        self.z_hold = 0.0
        self.psi_hold = 0.0
        self.armed_t = 0.0
        self.took_off = False
        self.ground_since: float | None = None
        self.events: list[tuple[int, str]] = []
        self.changed = False
        self.command: AttitudeCommand | None = None
        #: time on the ground before the land detector says "landed" (disarm allowed), s
        self.land_detect = float(land_detect)
        self.sp_count = 0                     # setpoints accepted (AttitudeCommand.stamp)

    # -- helpers ---------------------------------------------------------------
    def _event(self, severity: int, text: str) -> None:
        self.events.append((severity, text))

    def pop_events(self) -> list[tuple[int, str]]:
        ev, self.events = self.events, []
        return ev

    def fresh(self, link_t: float) -> bool:
        """A setpoint arrived within ``offboard_fresh`` (link clock)."""
        return link_t - self.last_sp_link <= self.tun.offboard_fresh

    def _enter(self, mode: Mode, x) -> None:
        if mode is not self.mode:
            self.changed = True
        self.mode = mode
        self.z_hold = x[IZ]
        self.psi_hold = x[IPSI]
        self.ref = [x[ITHETA], x[IPHI], x[IPSI]]
        if not self.px4 and mode.behaviour == "setpoint":
            self.guided_timeout = True

    @property
    def system_status(self) -> int:
        if self.failsafe is not None:
            return M.MAV_STATE_CRITICAL
        return M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY

    @property
    def mode_name(self) -> str:
        return self.mode.name

    # -- inputs ----------------------------------------------------------------
    def on_setpoint(self, target: AttitudeTarget, sim_t: float, link_t: float) -> None:
        """A checked setpoint arrived (in any mode: it refreshes the stream)."""
        self.target = target
        self.sp_count += 1
        self.last_sp_link = link_t
        if target.angles is not None:
            self.ref = list(target.angles)
        if target.thrust is not None:
            self.thrust_prev = target.thrust
        if self.guided_timeout and self.mode.behaviour == "setpoint" and not self.px4:
            self.guided_timeout = False
            if self.armed:
                self._event(M.MAV_SEVERITY_INFO, "Guided: attitude target received")

    def arm(self, x, on_ground: bool, sim_t: float, link_t: float) -> int:
        if self.armed:
            return M.MAV_RESULT_ACCEPTED
        if not self.mode.armable:
            self._event(M.MAV_SEVERITY_CRITICAL, f"Arming denied: mode {self.mode.name}")
            return self.p.reject_result
        if self.px4 and self.mode.behaviour == "setpoint" and not self.fresh(link_t):
            self._event(M.MAV_SEVERITY_CRITICAL, "Arming denied: no offboard signal")
            return self.p.reject_result
        self.armed = True
        self.armed_t = sim_t
        self.took_off = not on_ground
        self.ground_since = sim_t if on_ground else None
        self.z_hold, self.psi_hold = x[IZ], x[IPSI]
        self.ref = [x[ITHETA], x[IPHI], x[IPSI]]
        self.changed = True
        self._event(M.MAV_SEVERITY_INFO, "Armed by external command")
        return M.MAV_RESULT_ACCEPTED

    def disarm(self, on_ground: bool, force: bool, reason: str = "external command") -> int:
        if not self.armed:
            return M.MAV_RESULT_ACCEPTED
        landed = on_ground and (self.land_detect <= 0 or (
            self.ground_since is not None and self._last_update_t is not None
            and self._last_update_t - self.ground_since >= self.land_detect))
        if not landed and not force:
            self._event(M.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return self.p.reject_result
        self._disarm(reason)
        return M.MAV_RESULT_ACCEPTED

    def _disarm(self, reason: str) -> None:
        self.armed = False
        self.failsafe = None
        self.command = None
        self.changed = True
        self._event(M.MAV_SEVERITY_INFO, f"Disarmed by {reason}")

    def set_mode(self, mode: Mode, x, sim_t: float, link_t: float) -> int:
        """A commanded mode change (DO_SET_MODE, SET_MODE, NAV_LAND)."""
        if self.px4 and mode.behaviour == "setpoint" and not self.fresh(link_t):
            self._event(M.MAV_SEVERITY_WARNING, "Offboard denied: no setpoint stream")
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if mode is self.mode and self.failsafe is None:
            return M.MAV_RESULT_ACCEPTED
        if self.failsafe is not None:
            self.failsafe = None
            self.changed = True
        self._enter(mode, x)
        return M.MAV_RESULT_ACCEPTED

    # -- the 100 Hz update -----------------------------------------------------
    def update(self, x, on_ground: bool, sim_t: float, link_t: float) -> AttitudeCommand | None:
        """Advance timers and failsafes, then return what the attitude loop tracks (None:
        motors off)."""
        dt = 0.0 if self._last_update_t is None else max(sim_t - self._last_update_t, 0.0)
        self._last_update_t = sim_t
        tun = self.tun
        if self.armed:
            if on_ground:
                if self.ground_since is None:
                    self.ground_since = sim_t
            else:
                self.ground_since = None
                self.took_off = True
            on_ground_for = 0.0 if self.ground_since is None else sim_t - self.ground_since
            if on_ground and self.took_off and on_ground_for >= tun.land_disarm_delay \
                    and (self.px4 or self.mode.behaviour == "land"):
                self._disarm("landing")
            elif self.px4 and not self.took_off and tun.preflight_disarm > 0 \
                    and sim_t - self.armed_t >= tun.preflight_disarm:
                self._disarm("auto preflight disarming (no takeoff)")
        if self.armed and self.mode.behaviour == "setpoint":
            if self.px4:
                if link_t - self.last_sp_link > tun.loss_timeout:
                    self.failsafe = "hold"
                    self.fs_t0 = sim_t
                    self._enter(self.p.mode(self.p.hold_mode), x)
                    self.changed = True
                    self._event(M.MAV_SEVERITY_CRITICAL,
                                "Failsafe: offboard signal lost, holding level")
            elif not self.guided_timeout and link_t - self.last_sp_link > tun.guid_timeout:
                self.guided_timeout = True
                self.z_hold, self.psi_hold = x[IZ], x[IPSI]
                self._event(M.MAV_SEVERITY_WARNING, "Guided: attitude target timeout, levelling")
        if self.failsafe == "hold" and sim_t - self.fs_t0 >= tun.failsafe_hold:
            self.failsafe = "land"
            self._enter(self.p.mode(self.p.land_mode), x)
            self._event(M.MAV_SEVERITY_CRITICAL, "Failsafe: landing")
        if not self.armed:
            self.command = None
            return None
        self.command = self._command(x, on_ground, dt)
        return self.command

    def _command(self, x, on_ground: bool, dt: float) -> AttitudeCommand:
        g, tun, guid = self.g, self.tun, self.guid
        if self.failsafe == "hold":
            return guid.level(self.psi_hold, g)
        beh = self.mode.behaviour
        if beh == "setpoint":
            tgt = self.target
            if self.px4:
                if tgt is None:
                    return guid.idle(x[IPSI]) if on_ground else guid.level(x[IPSI], g)
                self._integrate_ref(tgt, dt)
                thrust = self.thrust_prev if self.thrust_prev is not None else tun.hover
                r = tgt.euler_rates
                return AttitudeCommand(self.ref[0], self.ref[1], self.ref[2], r[0], r[1], r[2],
                                       g * thrust / tun.hover, thrust, self.sp_count)
            if self.guided_timeout or tgt is None:
                return guid.climb(x, 0.0, self.psi_hold)
            self._integrate_ref(tgt, dt)
            r = tgt.euler_rates
            th, ph, ps = self.ref
            if tun.guid_options & 8:
                return AttitudeCommand(th, ph, ps, r[0], r[1], r[2], g * tgt.thrust / tun.hover,
                                       tgt.thrust, self.sp_count)
            t = tgt.thrust
            vz = (t - 0.5) * 2.0 * (tun.speed_up if t >= 0.5 else tun.speed_down)
            return guid.climb(x, vz, ps, theta=th, phi=ph, rates=r)
        if beh == "land":
            return guid.idle(self.psi_hold) if on_ground else guid.land(x, tun.land_speed,
                                                                        self.psi_hold)
        # hold
        if on_ground and self.z_hold < 0.1:
            return guid.idle(self.psi_hold)
        return guid.hold(x, self.z_hold, self.psi_hold)

    def _integrate_ref(self, tgt: AttitudeTarget, dt: float) -> None:
        if tgt.angles is None and dt > 0:
            r = tgt.euler_rates
            self.ref = [self.ref[0] + r[0] * dt, self.ref[1] + r[1] * dt, self.ref[2] + r[2] * dt]
