"""The simulated vehicle without any I/O: airframe, commander, parameters, telemetry builder.

:meth:`Vehicle.advance` runs plant steps; every ``guidance_div`` steps (100 Hz) the commander
updates timers and failsafes and picks the attitude command (so the outer logic runs at the
same simulated instants whatever the wall clock does: lockstep runs are deterministic).
A new setpoint or mode refreshes the command at once (:meth:`Vehicle.refresh`).

The server (:mod:`sim.vehicle.server`) owns sockets and clocks and calls into this object.
"""
from __future__ import annotations

import dataclasses

from gs_core.params import Params

from .aero import SitlFrameDrag
from .attitude import AttitudeLoop
from .inner_loop import SIH_DRAG, InnerLoop, make_inner_loop
from .commander import Commander
from .config import VehicleConfig
from .dynamics import Airframe
from .guidance import Guidance
from .motor_input import DirectInput, MotorInput, hil_mixer
from .params_store import ParamStore, Tunables
from .personality import personality as get_personality
from .stats import Stats
from .telemetry import Snapshot, Telemetry

__all__ = ["Vehicle", "GUIDANCE_RATE"]

#: rate of the commander/guidance update, Hz
GUIDANCE_RATE = 100.0


class Vehicle:
    """Airframe + commander + parameters + telemetry (module docstring).

    Parameters
    ----------
    cfg : VehicleConfig
    link_clock : callable or None
        The clock of the setpoint-stream rules (lockstep: the wall clock); None: simulated
        time.
    """

    def __init__(self, cfg: VehicleConfig, link_clock=None) -> None:
        self.cfg = cfg
        self.personality = get_personality(cfg.autopilot)
        self.params: Params = cfg.params
        #: the inner loop's name (cfg.inner: ideal, ardupilot, px4)
        self.inner = cfg.inner
        if self.inner == "px4":   # SIH's linear drag, not in the params the bridge designs with:
            p = self.params       # per unit mass as SIH's (1 N s/m on 1 kg), so k = m * 1.0 1/s
            k = p.m * SIH_DRAG
            self.params = dataclasses.replace(p, k1=p.k1 + k, k2=p.k2 + k, k3=p.k3 + k)
        #: drag beyond the params' linear one (cfg.airframe_drag_in_force): ArduPilot SITL's
        #: frame drag with the ardupilot inner loop (sim.vehicle.aero), else None
        self.aero = SitlFrameDrag() if cfg.airframe_drag_in_force == "ardupilot-sitl" else None
        self.tunables = Tunables.from_config(cfg)
        self.stats = Stats()
        tun = self.tunables
        self.airframe = Airframe(self.params, rate=cfg.plant_rate, limits=cfg.limits,
                                 motor_tau=tun.motor_tau, loop=self._loop(),
                                 wind=cfg.wind, noise=cfg.noise, height_error=cfg.height_error_in_force,
                                 horizontal_error=cfg.horizontal_error_in_force,
                                 estimate_bands=cfg.estimate_bands_in_force,
                                 seed=cfg.seed, aero=self.aero)
        #: HIL motor-command input (``cfg.motor_input``), else None
        self.motor: MotorInput | None = None
        if cfg.motor_input:
            # no attitude loop and no limits on u: the rotor forces are bounded by the commands
            self.airframe.loop = DirectInput()
            self.airframe.limits = self.airframe._lo = self.airframe._hi = None
            self.motor = MotorInput(hil_mixer(self.params, cfg.motor_f_max or None,
                                              cfg.motor_thrust_model), cfg.motor_timeout)
        loop = self.airframe.loop
        self.commander = Commander(self.personality, tun, g=self.params.g,
                                   guidance=Guidance(self.params.g),
                                   land_detect=loop.land_detect if isinstance(loop, InnerLoop)
                                   else 0.0)
        self.param_store = ParamStore(self.personality, tun, on_change=self._param_changed)
        self.telemetry = Telemetry(self)
        self.guidance_div = max(1, int(round(cfg.plant_rate / GUIDANCE_RATE)))
        self.link_clock = link_clock
        self._snap: Snapshot | None = None

    def _loop(self) -> AttitudeLoop | InnerLoop:
        t = self.tunables
        return make_inner_loop(self.inner, 1.0 / self.cfg.plant_rate, self.params.g,
                               self.params.drag[3:],
                               ideal_gains=(t.att_wn, t.att_zeta, t.yaw_wn, t.yaw_zeta))

    def _param_changed(self, name: str) -> None:
        if self.motor is not None and (name.startswith("SIM_ATT") or name.startswith("SIM_YAW")):
            return  # no attitude loop in motor-input mode
        if name.startswith("SIM_ATT") or name.startswith("SIM_YAW"):
            if self.inner == "ideal":   # the realistic loops have their stacks' gains
                self.airframe.loop = self._loop()
        elif name == "SIM_MOT_TAU":
            self.airframe.set_motor_tau(self.tunables.motor_tau)

    # -- time --------------------------------------------------------------------
    @property
    def steps(self) -> int:
        return self.airframe.steps

    @property
    def t(self) -> float:
        return self.airframe.t

    def link_t(self) -> float:
        return self.airframe.t if self.link_clock is None else self.link_clock()

    def advance(self, n: int) -> None:
        """Run ``n`` plant steps."""
        af, cmdr, div = self.airframe, self.commander, self.guidance_div
        if self.motor is not None:
            self._advance_motors(n)
            return
        lc = self.link_clock
        link_now = None if lc is None else lc()
        for _ in range(n):
            if af.steps % div == 0:
                t = af.t
                cmdr.update(af._x, af.on_ground, t, t if link_now is None else link_now)
            af.step(cmdr.command)

    def _advance_motors(self, n: int) -> None:
        """Motor-input mode: the plant flies the last motor command (None when it is stale);
        armed (in the HEARTBEAT) while the motors turn."""
        af, mi, cmdr, div = self.airframe, self.motor, self.commander, self.guidance_div
        for _ in range(n):
            if af.steps % div == 0:
                active = mi.active(af.t)
                if active != cmdr.armed:
                    cmdr.armed = active
                    cmdr.changed = True
            af.step(mi.command(af.t))

    def refresh(self) -> None:
        """Re-run the commander now (after a setpoint, a mode change or arming)."""
        af = self.airframe
        self.commander.update(af._x, af.on_ground, af.t, self.link_t())

    # -- telemetry ---------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        """The vehicle now (cached per step, so noise is drawn once per instant)."""
        s = self._snap
        af = self.airframe
        if s is None or s.step != af.steps:
            s = self._snap = Snapshot(af.steps, af.t, af._x, af.measure())
        return s
