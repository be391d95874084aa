"""The bridge: telemetry -> measurement -> ``Controller.step`` -> command -> setpoint, safely.

One :class:`Bridge` flies one flight plan (take-off, mission, landing; see
:func:`gs_core.reference.flight_plan`) on one vehicle over a :class:`~mavbridge.link.Link`:

``connect``   our HEARTBEAT, lock onto the vehicle, request LOCAL_POSITION_NED, ATTITUDE and
              EXTENDED_SYS_STATE with SET_MESSAGE_INTERVAL, wait for the first position and yaw;
``handshake`` stream idle setpoints (level, zero thrust) while the profile switches mode and arms;
``fly``       the core steps at its fixed dt; plan time is steps x dt;
``touchdown`` idle setpoints, disarm, wait for the HEARTBEAT to show it;
``failsafe``  (stale or non-finite telemetry, a refused step) :class:`~mavbridge.failsafe.Failsafe`:
              level attitude, slow descent, disarm on the ground.

Timing (``BridgeConfig.timing``): ``rate`` steps on a fixed-rate monotonic clock (jitter measured);
``event`` steps once per control period of *vehicle* time, as the vehicle's timestamped telemetry
arrives (no waiting: the lowest latency, and the mode for a lockstep vehicle: each setpoint
advances it one period and it answers with telemetry). A stop request (SIGINT/SIGTERM, see
``request_stop``) while flying replaces the rest of the plan by a landing from where the vehicle is.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from gs_core.reference import FlightPlan, TransferTrajectory

from .config import BridgeConfig
from .failsafe import Failsafe
from .flightlog import FlightLog
from .link import Link, mavlink
from .profiles import HandshakeError, make_handshake
from .setpoint import AttitudeSetpoint, SetpointMapping, attitude_setpoint
from .telemetry import Telemetry, acquire

__all__ = ["Bridge", "FlightResult", "BridgeError"]

#: the fixed-rate loop busy-waits this long before each step (select() wakes late under load)
SPIN_S = 0.001


class BridgeError(RuntimeError):
    """The flight could not start or had to be abandoned (reason in the message)."""


@dataclass
class FlightResult:
    """What happened, for the summary, the metrics JSON and the tests."""

    outcome: str = "not started"      # "landed", "failsafe-landed", "aborted"
    failsafe_reason: str = ""
    touchdown: str = ""
    disarmed: bool = False
    steps: int = 0
    wall_s: float = 0.0
    period_jitter_us: list = field(default_factory=list)
    latency_us: list = field(default_factory=list)
    overruns: int = 0
    log: FlightLog = field(default_factory=FlightLog)
    messages: list = field(default_factory=list)


class Bridge:
    """Fly ``plan_factory(start_position, start_yaw) -> FlightPlan`` with ``controller``.

    Parameters
    ----------
    cfg : BridgeConfig
    link : Link
    controller : gs_core.Controller
        Output feedback (y = position and yaw from telemetry); its dt must be 1 / cfg.rate_hz.
    plan_factory : callable
        Builds the flight plan from the vehicle's ground position (ENU, m) and yaw (rad).
    feedforward : bool
        Regulate to the flatness reference (x_ref, u_ref) instead of x_ref = C^T r.
    clock, sleep : callables
        Monotonic clock and sleep (tests may pass their own).
    """

    def __init__(self, cfg: BridgeConfig, link: Link, controller, plan_factory, *,
                 feedforward: bool = False, clock=time.monotonic, echo=print) -> None:
        if abs(controller.dt - cfg.dt) > 1e-9:
            raise ValueError(f"the table's dt ({controller.dt} s) does not match the bridge rate "
                             f"({cfg.rate_hz} Hz); design the table for {cfg.dt} s or set rate_hz")
        if controller.feedback != "output":
            raise ValueError("the bridge flies output feedback (position and yaw telemetry)")
        self.cfg, self.link, self.ctl = cfg, link, controller
        self.plan_factory = plan_factory
        self.feedforward = feedforward
        self.clock, self.echo = clock, echo
        self.telem = Telemetry()
        self.mapping = SetpointMapping(hover_thrust=cfg.hover_thrust, g=controller.params.g,
                                       max_tilt=math.radians(cfg.max_tilt_deg),
                                       max_rate=math.radians(cfg.max_rate_dps),
                                       thrust_min=cfg.thrust_min, thrust_max=cfg.thrust_max)
        self.result = FlightResult()
        self._stop = ""
        self.plan: FlightPlan | None = None
        self._plan_t0 = 0.0
        self._ground_z = 0.0

    # -- helpers -----------------------------------------------------------------
    def request_stop(self, why: str = "stop requested") -> None:
        """Ask the bridge to land and finish (signal handlers call this)."""
        self._stop = why

    def _say(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        self.result.messages.append(text)
        self.echo(f"gsq fly: {text}")
        try:
            self.link.statustext(f"gsq: {text}", severity)
        except Exception:  # a dead link must not mask the message
            pass

    def _drain(self) -> int:
        n_pos = 0
        for rx in self.link.poll():
            if self.telem.update(rx) == "position":
                n_pos += 1
        return n_pos

    def _idle(self) -> AttitudeSetpoint:
        x = np.zeros(12)
        x[5] = self.telem.euler[2]
        return attitude_setpoint(np.zeros(4), x, self.mapping)

    def _time_ms(self) -> int:
        return int(self.clock() * 1000.0)

    # -- phases --------------------------------------------------------------------
    def connect(self) -> None:
        cfg, link = self.cfg, self.link
        streams = {mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: cfg.telemetry_hz,
                   mavlink.MAVLINK_MSG_ID_ATTITUDE: cfg.telemetry_hz,
                   mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0}
        try:
            acquire(link, self.telem, streams, timeout=cfg.connect_timeout, clock=self.clock)
        except TimeoutError as e:
            raise BridgeError(str(e)) from None
        self._say(f"connected to system {link.target_system} component {link.target_component}; "
                  f"position ({', '.join(f'{v:.2f}' for v in self.telem.pos)}) m ENU")

    def run(self) -> FlightResult:
        """Connect, take control, fly the plan, land, disarm. Never leaves the vehicle armed
        in the air on purpose: every exit path goes through a landing."""
        t_start = self.clock()
        try:
            self.connect()
            self._loop()
        except HandshakeError as e:
            self.result.outcome = "aborted"
            raise BridgeError(str(e)) from None
        finally:
            self.result.wall_s = self.clock() - t_start
        return self.result

    # -- the loop ------------------------------------------------------------------
    def _loop(self) -> None:
        cfg, link, ctl = self.cfg, self.link, self.ctl
        dt = cfg.dt
        dt_us = round(dt * 1e6)
        step_vehicle_us = -1  # vehicle time of the current step (event timing), us
        hs = make_handshake(cfg.profile, link, self.telem, rate_hz=cfg.rate_hz,
                            timeout=cfg.handshake_timeout, clock=self.clock)
        phase = "handshake"
        k_fly = 0
        last_pos_count = self.telem.pos_count
        steps_since_pos = 0
        failsafe: Failsafe | None = None
        touchdown_t = None
        last_sp = self._idle()
        last_send = -math.inf
        res = self.result
        # timing
        next_t = self.clock()
        next_vehicle_us = None
        # event timing: repeat the last setpoint when no telemetry came for this long (it starts
        # a lockstep vehicle, recovers from a lost packet, and keeps PX4's offboard stream fed)
        keepalive = max(2 * dt, 0.1)

        while True:
            # ---- wait for the next step -------------------------------------------------
            if cfg.timing == "rate":
                while True:  # sleep in select() (taking telemetry as it comes), spin the last ms
                    now = self.clock()
                    if now >= next_t:
                        break
                    if next_t - now > SPIN_S:
                        link.wait_readable(next_t - now - SPIN_S)
                    self._drain()
                self._drain()
                late = self.clock() - next_t
                res.period_jitter_us.append(late * 1e6)
                next_t += dt
                if self.clock() - next_t > 5 * dt:
                    res.overruns += 1
                    next_t = self.clock() + dt
            else:
                link.wait_readable(2 * dt)
                self._drain()
                vt = self.telem.vehicle_us
                if next_vehicle_us is None and vt >= 0:
                    next_vehicle_us = vt
                if next_vehicle_us is None or vt < next_vehicle_us:
                    if self.clock() - last_send > keepalive:  # wake a lockstep vehicle
                        link.send_setpoint(last_sp, self._time_ms())
                        last_send = self.clock()
                        if phase == "fly" and self.clock() - self.telem.pos_mono > cfg.stale_timeout \
                                and failsafe is None:
                            failsafe = self._enter_failsafe("no telemetry for "
                                                            f"{cfg.stale_timeout} s")
                            phase = "failsafe"
                    continue
                step_vehicle_us = next_vehicle_us
                next_vehicle_us += dt_us
            now = self.clock()
            link.heartbeat(now)

            new_meas = self.telem.pos_count != last_pos_count
            last_pos_count = self.telem.pos_count
            steps_since_pos = 0 if new_meas else steps_since_pos + 1

            # ---- the phases -----------------------------------------------------------
            if phase == "handshake":
                sp = self._idle()
                if self._stop:
                    res.outcome = "aborted"
                    self._say(f"{self._stop} before take-off")
                    if self.telem.armed:
                        hs.disarm()
                    return
                if hs.update() == "done":
                    phase = "fly"
                    ctl.reset()
                    self._ground_z = float(self.telem.pos[2])
                    self.plan = self.plan_factory(self.telem.pos.copy(), float(self.telem.euler[2]))
                    self._say(f"{cfg.profile} handshake done; flying a {self.plan.duration:.1f} s plan")
            elif phase == "fly":
                fault = self.telem.fault
                stale = steps_since_pos * dt > cfg.stale_timeout or \
                    (cfg.timing == "rate" and now - self.telem.pos_mono > cfg.stale_timeout)
                if fault or stale:
                    why = f"{fault} telemetry" if fault else \
                        f"position telemetry stale for more than {cfg.stale_timeout} s"
                    failsafe = self._enter_failsafe(why)
                    phase = "failsafe"
                    sp = failsafe.step(None, None, False)
                else:
                    if self._stop:
                        self._land_now(k_fly * dt)
                        self._say(f"{self._stop}: landing")
                        self._stop = ""
                    t = k_fly * dt - self._plan_t0
                    plan = self.plan
                    r = plan.full(t, ctl.params) if self.feedforward else plan.output(t)
                    # a new sample, or the latest one to initialise the estimate at take-off
                    y = self.telem.measurement() if new_meas or not ctl.initialised else None
                    try:
                        u = ctl.step(y, r)
                        sp = attitude_setpoint(u, ctl.x_hat, self.mapping)
                    except ValueError as e:
                        failsafe = self._enter_failsafe(f"controller refused: {e}")
                        phase = "failsafe"
                        sp = failsafe.step(None, None, False)
                    else:
                        lat = (self.clock() - self.telem.pos_mono) * 1e6 if new_meas else float("nan")
                        if new_meas:
                            res.latency_us.append(lat)
                        res.log.append(t=t, phase=plan.phase(t), new_meas=new_meas,
                                       step_time=(step_vehicle_us * 1e-6 if cfg.timing == "event"
                                                  else self.telem.vehicle_time),
                                       meas=self.telem.measurement(), meas_time=self.telem.pos_time,
                                       ref=(r if r.shape[0] == 4 else r[[0, 1, 2, 5]]), u=u,
                                       sector=ctl.sector, switches=ctl.switches, sigma=ctl.sigma,
                                       x_hat=ctl.x_hat, sp=sp, latency_us=lat)
                        k_fly += 1
                        if t >= plan.duration:
                            phase = "touchdown"
                            touchdown_t = self.clock()
                            res.touchdown = "plan complete"
                            sp = self._idle()
            elif phase == "failsafe":
                fresh = new_meas and not self.telem.fault
                sp = failsafe.step(self.telem.pos if fresh else None, self.telem.vel if fresh else None,
                                   self.telem.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND)
                if failsafe.touchdown:
                    res.touchdown = failsafe.touchdown
                    phase = "touchdown"
                    touchdown_t = self.clock()
                    self._say(f"failsafe touchdown: {failsafe.touchdown}")
            if phase == "touchdown":
                sp = self._idle()
                waited = self.clock() - touchdown_t
                if waited > 0.5 and self.telem.armed and int(waited * 2) != int((waited - dt) * 2):
                    hs.disarm()  # twice a second until the HEARTBEAT shows it
                if not self.telem.armed and waited > 0.5:
                    res.disarmed = True
                    res.outcome = "failsafe-landed" if failsafe else "landed"
                    self._say(f"{res.outcome}; disarmed")
                    return
                if waited > 5.0:
                    res.outcome = "failsafe-landed" if failsafe else "landed"
                    self._say("touchdown but the vehicle did not confirm disarming within 5 s",
                              mavlink.MAV_SEVERITY_ERROR)
                    return
            link.send_setpoint(sp, self._time_ms())
            last_sp, last_send = sp, self.clock()
            res.steps += 1

    def _enter_failsafe(self, why: str) -> Failsafe:
        self.result.failsafe_reason = why
        self._say(f"FAILSAFE: {why}: level attitude, descending at {self.cfg.descent_rate} m/s",
                  mavlink.MAV_SEVERITY_CRITICAL)
        return Failsafe(why, self.ctl.x_hat.copy(), self._ground_z, self.mapping, self.cfg.dt,
                        self.cfg.descent_rate)

    def _land_now(self, t: float) -> None:
        """Replace the rest of the plan by a landing from the current estimate."""
        x = self.ctl.x_hat
        ground = self._ground_z
        here = np.array([x[0], x[1], x[2]])
        down = np.array([x[0], x[1], ground])
        t_down = max(2.0, 1.875 * max(float(x[2]) - ground, 0.0) / self.cfg.descent_rate)
        self.plan = FlightPlan([("land", TransferTrajectory(here, float(x[5]), down, float(x[5]),
                                                            t_down, "land"))])
        self._plan_t0 = t
