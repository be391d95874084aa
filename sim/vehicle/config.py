"""Configuration of the simulated vehicle: the ``[vehicle]`` table of a TOML file.

Every key has a default; the command line (``gsq vehicle --help``) overrides the file. Keys::

    [vehicle]
    connect = "udpin:127.0.0.1:14540"   # main endpoint, any pymavlink connection string
    gcs = ""                    # optional second endpoint for a ground station, e.g. udpin:127.0.0.1:14550
    autopilot = "px4"           # personality: "px4" or "ardupilot"
    sysid = 1                   # our MAVLink system id (component id is always 1, the autopilot)
    gcs_sysids = []             # if not empty: only these source system ids may send untargeted
                                # messages; others are accepted only when targeted to us
    lockstep = false            # advance simulated time only when setpoints arrive
    lockstep_period = 0.01      # simulated seconds per accepted setpoint in lockstep
    plant_rate = 1000.0         # RK4 rate of the plant, Hz (the attitude loop runs at it too)
    hover_thrust = 0.5          # normalised thrust that hovers; default: personality's
                                # (PX4 MPC_THR_HOVER 0.5, ArduPilot MOT_THST_HOVER 0.39)
    home = [47.397742, 8.545594, 488.0]   # lat deg, lon deg, alt m (AMSL) of the local origin
    inner_loop = "auto"         # attitude loop: "auto" (the autopilot's, as real as the stacks),
                                # "ideal" (PD below), "ardupilot" or "px4"
                                # (sim.vehicle.inner_loop: input shaping, rate loops, angle
                                # boost, spool-up, drag, delays as the real stacks), "auto":
                                # the one of the autopilot personality
    att_wn = 25.0               # roll/pitch attitude loop natural frequency, rad/s
    att_zeta = 0.8              # roll/pitch damping
    yaw_wn = 12.0               # yaw loop natural frequency, rad/s
    yaw_zeta = 0.9              # yaw damping
    motor_tau = 0.02            # first-order motor time constant, s (0: none)
    max_body_rate = 20.0        # largest accepted |body rate| in a setpoint, rad/s
    offboard_loss_timeout = 1.0 # PX4 COM_OF_LOSS_T: no setpoint this long -> failsafe, s
    offboard_fresh = 0.5        # PX4: OFFBOARD is accepted only with a setpoint this recent, s
    failsafe_hold = 1.0         # PX4 failsafe: hold level at hover thrust this long, then land, s
    land_speed = 0.7            # landing descent, m/s; default: PX4 MPC_LAND_SPEED 0.7,
                                # ArduPilot LAND_SPEED 0.5
    land_disarm_delay = 2.0     # PX4 COM_DISARM_LAND: disarm after this long on the ground, s
    preflight_disarm = 10.0     # PX4 COM_DISARM_PRFLT: disarm if no take-off this long, s (0 off)
    guid_timeout = 3.0          # ArduPilot GUID_TIMEOUT, s
    guid_options = 0            # ArduPilot GUID_OPTIONS (bit 3 = 8: thrust is raw thrust)
    speed_up = 2.5              # ArduPilot WPNAV_SPEED_UP (thrust 1 -> climb at this), m/s
    speed_down = 1.5            # ArduPilot WPNAV_SPEED_DN (thrust 0 -> descend at this), m/s
    noise = [0.0, 0.0]          # telemetry noise std: position m, yaw rad (seeded)
    height_error = "auto"       # estimator height error on the reported z: [std m, correlation
                                # time s] (seeded), [0, 0] none; "auto": the inner loop's
                                # (px4: PX4 SIH's EKF, [0.35, 6]; ardupilot: ArduCopter SITL's
                                # EKF, [0.007, 2.4]; ideal: none; docs/vehicle.md)
    horizontal_error = "auto"   # the same on the reported x and y ("auto": px4: PX4 SIH's EKF
                                # in the air, [0.15, 4.5]; ardupilot: ArduCopter SITL's,
                                # [0.007, 2.3]; ideal: none)
    estimate_bands = "auto"     # the estimate errors' faster part, 0.08-2.56 Hz, in octave
                                # bands: "px4" (PX4 SIH's EKF in the air), "ardupilot"
                                # (ArduCopter SITL's), "none"; "auto": the inner loop's
                                # (ideal: "none")
    airframe_drag = "auto"      # drag beyond the params' linear k1..k3: "ardupilot-sitl"
                                # (ArduPilot SITL's frame drag, momentum + quadratic in body
                                # axes, sim.vehicle.aero), "none"; "auto": "ardupilot-sitl"
                                # with the ardupilot inner loop, else "none"
    wind = [0.0, 0.0, 0.0]      # constant disturbance acceleration, world ENU, m/s^2
    latency = 0.0               # added telemetry latency, s (outgoing packets, wall clock)
    loss_in = 0.0               # probability of dropping an incoming datagram
    loss_out = 0.0              # probability of dropping an outgoing packet
    seed = 0                    # seed of noise, loss and latency
    log = ""                    # .tlog file ("" = none)
    signing_key = ""            # key file ("" = no signing)
    duration = 0.0              # exit after this many wall-clock seconds (0: run until signalled)
    ready_file = ""             # written (JSON) once the endpoints are bound
    stats_file = ""             # written (JSON) at exit: the counters and the wire latency
    stats_interval = 10.0       # STATUSTEXT with the counters this often when they changed, s
    motor_input = ""            # HIL: a CAN bus spec (mavwire.can_bus.open_bus, e.g. "udp_multicast"):
                                # fly the DroneCAN RawCommand motor commands received there, with no
                                # attitude loop (docs/hil.md); "" = attitude setpoints over MAVLink
    motor_f_max = 0.0           # HIL: rotor force at full command, N (0: m g, thrust-to-weight 4)
    motor_thrust_model = 1.0    # HIL: force model k, F / f_max = (1 - k) c + k c^2 (PX4 THR_MDL_FAC)
    motor_timeout = 0.1         # HIL: motors stop when no command came for this long, s
    motor_node = 0              # HIL: accept RawCommand only from this DroneCAN node (0: any)
    bundle_datagrams = "auto"   # UDP: send the state messages of one instant (LOCAL_POSITION_NED,
                                # ODOMETRY, ATTITUDE_QUATERNION, ATTITUDE) in one datagram, or
                                # one datagram per message (as pymavlink); "auto": bundled in
                                # lockstep (a tick arrives whole), one per message otherwise

    [vehicle.rates]             # stream rates, Hz (0 = off); default: the personality's
    LOCAL_POSITION_NED = 50.0

    [vehicle.limits]            # motor limits on u (gs_core.config.Limits); default:
    u1_min = 0.0                # thrust/mass, m/s^2
    u1_max = 19.6               # 2 g
    u_ang_max = [60.0, 60.0, 30.0]   # |pitch|, |roll|, |yaw| angular acceleration, rad/s^2

    [vehicle.params]            # physical parameters (gs_core.params.Params); default: the
                                # file's top-level [params] table, else the thesis' Appendix A

Unknown keys and wrong types are refused with a ``ValueError`` naming the file, the table and
the key (the loader and table check of ``gs_core.config``).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gs_core.config import Limits, build, check_table, from_table, load_toml
from gs_core.params import Params

__all__ = ["VehicleConfig", "DEFAULT_HOME", "PERSONALITIES", "INNER_LOOP_CHOICES", "PX4_HEIGHT_ERROR",
           "PX4_HORIZONTAL_ERROR", "PX4_ESTIMATE_BANDS", "ARDUPILOT_HEIGHT_ERROR", "ARDUPILOT_HORIZONTAL_ERROR",
           "ARDUPILOT_ESTIMATE_BANDS", "ESTIMATE_ERRORS", "ESTIMATE_BANDS_CHOICES", "AIRFRAME_DRAG_CHOICES",
           "STREAM_NAMES",
           "load_config", "vehicle_limits"]

PERSONALITIES = ("px4", "ardupilot")
#: values of ``inner_loop`` (sim.vehicle.inner_loop.INNER_LOOPS plus "auto")
INNER_LOOP_CHOICES = ("ideal", "ardupilot", "px4", "auto")
#: PX4 SIH's EKF height error, (std m, correlation time s): measured on three Lissajous flights
#: of PX4 SIH (0.31-0.39 m, 5.6-6.9 s; docs/vehicle.md, "Height estimate error")
PX4_HEIGHT_ERROR = (0.35, 6.0)
#: PX4 SIH's EKF horizontal position error in the air, its slow part (std m, correlation time
#: s): against SIH's truth (HIL_STATE_QUATERNION) on hover and circle flights (docs/vehicle.md,
#: "Horizontal estimate error")
PX4_HORIZONTAL_ERROR = (0.15, 4.5)
#: PX4 SIH's EKF position error in the air above 0.08 Hz, octave bands (f_lo Hz, f_hi Hz, rms m)
#: horizontal (x and y pooled) and vertical: against SIH's truth on the same flights
#: (docs/vehicle.md, "The estimate error's faster part")
PX4_ESTIMATE_BANDS = {
    "horizontal": ((0.08, 0.16, 0.046), (0.16, 0.32, 0.026), (0.32, 0.64, 0.0115),
                   (0.64, 1.28, 0.0048), (1.28, 2.56, 0.0022)),
    "vertical": ((0.08, 0.16, 0.057), (0.16, 0.32, 0.026), (0.32, 0.64, 0.0147),
                 (0.64, 1.28, 0.0071), (1.28, 2.56, 0.0023)),
}
#: ArduCopter SITL's EKF height error in the air, its slow part (std m, correlation time s):
#: against SITL's truth (SIM_STATE) on a hover and two circles at ``--speedup 1``, the std with
#: the bands below taken out (docs/vehicle.md, "ArduCopter SITL, against its truth")
ARDUPILOT_HEIGHT_ERROR = (0.007, 2.4)
#: the same horizontally, from the hover (the circles' error is mostly the estimate's lag at
#: the circle's frequency, which a random wander does not reproduce)
ARDUPILOT_HORIZONTAL_ERROR = (0.007, 2.3)
#: ArduCopter SITL's EKF position error in the air above 0.08 Hz, octave bands (f_lo Hz, f_hi
#: Hz, rms m), x and y pooled as horizontal: the rms over the same three flights
ARDUPILOT_ESTIMATE_BANDS = {
    "horizontal": ((0.08, 0.16, 0.0034), (0.16, 0.32, 0.0016), (0.32, 0.64, 0.0015),
                   (0.64, 1.28, 0.0014), (1.28, 2.56, 0.0012)),
    "vertical": ((0.08, 0.16, 0.0006), (0.16, 0.32, 0.0021), (0.32, 0.64, 0.0024),
                 (0.64, 1.28, 0.0014), (1.28, 2.56, 0.0013)),
}
#: the estimate errors of each autopilot's simulator (its EKF against its truth), by inner
#: loop: what "auto" resolves to (the ideal inner loop: none)
ESTIMATE_ERRORS = {
    "px4": {"height": PX4_HEIGHT_ERROR, "horizontal": PX4_HORIZONTAL_ERROR,
            "bands": PX4_ESTIMATE_BANDS},
    "ardupilot": {"height": ARDUPILOT_HEIGHT_ERROR, "horizontal": ARDUPILOT_HORIZONTAL_ERROR,
                  "bands": ARDUPILOT_ESTIMATE_BANDS},
}
#: values of ``estimate_bands``
ESTIMATE_BANDS_CHOICES = ("auto", "px4", "ardupilot", "none")
#: values of ``airframe_drag``
AIRFRAME_DRAG_CHOICES = ("auto", "ardupilot-sitl", "none")
#: PX4 SITL's default home (Zurich), harmless and familiar to every PX4 user
DEFAULT_HOME = (47.397742, 8.545594, 488.0)
#: messages the vehicle can stream (names as in pymavlink)
STREAM_NAMES = ("HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "HOME_POSITION",
                "GLOBAL_POSITION_INT", "ATTITUDE_TARGET", "HIL_STATE_QUATERNION",
                "LOCAL_POSITION_NED", "ODOMETRY", "ATTITUDE_QUATERNION", "ATTITUDE")


def vehicle_limits() -> Limits:
    """The vehicle's default motor limits: 2 g of thrust, more angular authority than the
    controller's own saturation (so the attitude loop can realise what the core asks for)."""
    return Limits(u1_min=0.0, u1_max=19.6, u_ang_max=(60.0, 60.0, 30.0))


def _num(name: str, v: Any, *, lo: float | None = None, hi: float | None = None,
         lo_open: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"vehicle.{name} must be a finite number, got {v!r}")
    v = float(v)
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ValueError(f"vehicle.{name} must be {'>' if lo_open else '>='} {lo:g}, got {v:g}")
    if hi is not None and v > hi:
        raise ValueError(f"vehicle.{name} must be <= {hi:g}, got {v:g}")
    return v


def _int(name: str, v: Any, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ValueError(f"vehicle.{name} must be an integer in {lo}..{hi}, got {v!r}")
    return v


def _str(name: str, v: Any) -> str:
    if not isinstance(v, str):
        raise ValueError(f"vehicle.{name} must be a string, got {v!r}")
    return v


def _vec(name: str, v: Any, n: int) -> tuple[float, ...]:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise ValueError(f"vehicle.{name} must be a list of {n} numbers, got {v!r}")
    return tuple(_num(f"{name}[{i}]", x) for i, x in enumerate(v))


@dataclass(frozen=True)
class VehicleConfig:
    """Everything ``gsq vehicle`` is configured with (see the module docstring for keys)."""

    connect: str = "udpin:127.0.0.1:14540"
    gcs: str = ""
    autopilot: str = "px4"
    sysid: int = 1
    gcs_sysids: tuple[int, ...] = ()
    lockstep: bool = False
    lockstep_period: float = 0.01
    plant_rate: float = 1000.0
    hover_thrust: float | None = None
    home: tuple[float, float, float] = DEFAULT_HOME
    inner_loop: str = "auto"
    att_wn: float = 25.0
    att_zeta: float = 0.8
    yaw_wn: float = 12.0
    yaw_zeta: float = 0.9
    motor_tau: float = 0.02
    max_body_rate: float = 20.0
    offboard_loss_timeout: float = 1.0
    offboard_fresh: float = 0.5
    failsafe_hold: float = 1.0
    land_speed: float | None = None
    land_disarm_delay: float = 2.0
    preflight_disarm: float = 10.0
    guid_timeout: float = 3.0
    guid_options: int = 0
    speed_up: float = 2.5
    speed_down: float = 1.5
    noise: tuple[float, float] = (0.0, 0.0)
    height_error: tuple[float, float] | str = "auto"
    horizontal_error: tuple[float, float] | str = "auto"
    estimate_bands: str = "auto"
    airframe_drag: str = "auto"
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    latency: float = 0.0
    loss_in: float = 0.0
    loss_out: float = 0.0
    seed: int = 0
    log: str = ""
    signing_key: str = ""
    duration: float = 0.0
    ready_file: str = ""
    stats_file: str = ""
    stats_interval: float = 10.0
    bundle_datagrams: bool | str = "auto"
    motor_input: str = ""
    motor_f_max: float = 0.0
    motor_thrust_model: float = 1.0
    motor_timeout: float = 0.1
    motor_node: int = 0
    rates: dict = field(default_factory=dict)
    limits: Limits = field(default_factory=vehicle_limits)
    params: Params = field(default_factory=Params)

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        for k in ("connect", "gcs", "log", "signing_key", "ready_file", "stats_file",
                  "motor_input"):
            _str(k, getattr(self, k))
        if not self.connect:
            raise ValueError("vehicle.connect must not be empty")
        if self.autopilot not in PERSONALITIES:
            raise ValueError(f"vehicle.autopilot must be one of {PERSONALITIES}, got {self.autopilot!r}")
        if self.inner_loop not in INNER_LOOP_CHOICES:
            raise ValueError(f"vehicle.inner_loop must be one of {INNER_LOOP_CHOICES}, "
                             f"got {self.inner_loop!r}")
        if self.inner not in ("ideal", self.autopilot):
            raise ValueError(f"vehicle.inner_loop {self.inner_loop!r} needs the autopilot "
                             f"personality {self.inner_loop!r} (got {self.autopilot!r}); "
                             f"use ideal or auto")
        if self.motor_input and self.inner != "ideal":
            raise ValueError("vehicle.motor_input flies motor commands with no attitude loop; "
                             "drop inner_loop")
        set_("sysid", _int("sysid", self.sysid, 1, 255))
        if not isinstance(self.gcs_sysids, (list, tuple)):
            raise ValueError(f"vehicle.gcs_sysids must be a list of system ids, got {self.gcs_sysids!r}")
        set_("gcs_sysids", tuple(_int("gcs_sysids[]", s, 1, 255) for s in self.gcs_sysids))
        if not isinstance(self.lockstep, bool):
            raise ValueError(f"vehicle.lockstep must be true or false, got {self.lockstep!r}")
        if not (isinstance(self.bundle_datagrams, bool) or self.bundle_datagrams == "auto"):
            raise ValueError("vehicle.bundle_datagrams must be true, false or \"auto\", got "
                             f"{self.bundle_datagrams!r}")
        set_("plant_rate", _num("plant_rate", self.plant_rate, lo=0.0, lo_open=True))
        set_("lockstep_period", _num("lockstep_period", self.lockstep_period, lo=0.0, lo_open=True))
        n = self.lockstep_period * self.plant_rate
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ValueError(f"vehicle.lockstep_period ({self.lockstep_period:g} s) must be a whole "
                             f"number of plant steps (plant_rate {self.plant_rate:g} Hz)")
        if self.hover_thrust is not None:
            set_("hover_thrust", _num("hover_thrust", self.hover_thrust, lo=0.0, lo_open=True, hi=0.99))
        home = _vec("home", self.home, 3)
        if not (-90 <= home[0] <= 90 and -180 <= home[1] <= 180):
            raise ValueError(f"vehicle.home latitude/longitude out of range: {home}")
        set_("home", home)
        if self.land_speed is not None:
            set_("land_speed", _num("land_speed", self.land_speed, lo=0.0, lo_open=True))
        for k in ("att_wn", "att_zeta", "yaw_wn", "yaw_zeta", "max_body_rate",
                  "offboard_loss_timeout", "offboard_fresh", "speed_up",
                  "speed_down", "stats_interval"):
            set_(k, _num(k, getattr(self, k), lo=0.0, lo_open=True))
        for k in ("motor_tau", "failsafe_hold", "land_disarm_delay", "preflight_disarm",
                  "guid_timeout", "latency", "duration"):
            set_(k, _num(k, getattr(self, k), lo=0.0))
        set_("motor_f_max", _num("motor_f_max", self.motor_f_max, lo=0.0))
        set_("motor_thrust_model", _num("motor_thrust_model", self.motor_thrust_model, lo=0.0, hi=1.0))
        set_("motor_timeout", _num("motor_timeout", self.motor_timeout, lo=0.0, lo_open=True))
        set_("motor_node", _int("motor_node", self.motor_node, 0, 127))
        if self.motor_input and self.lockstep:
            raise ValueError("vehicle.motor_input runs in real time only; drop lockstep")
        set_("guid_options", _int("guid_options", self.guid_options, 0, 2**31 - 1))
        noise = _vec("noise", self.noise, 2)
        if min(noise) < 0:
            raise ValueError(f"vehicle.noise must be >= 0, got {noise}")
        set_("noise", noise)
        for k in ("height_error", "horizontal_error"):
            v = getattr(self, k)
            if isinstance(v, str) and v != "auto":
                raise ValueError(f"vehicle.{k} must be \"auto\" or [std m, correlation time s], "
                                 f"got {v!r}")
            if v != "auto":
                he = _vec(k, v, 2)
                if min(he) < 0 or (he[0] == 0) != (he[1] == 0):
                    raise ValueError(f"vehicle.{k} must be \"auto\" or [std m, correlation time "
                                     f"s], both > 0 or both 0, got {he}")
                set_(k, he)
        if self.estimate_bands not in ESTIMATE_BANDS_CHOICES:
            raise ValueError(f"vehicle.estimate_bands must be one of {list(ESTIMATE_BANDS_CHOICES)}, "
                             f"got {self.estimate_bands!r}")
        if self.airframe_drag not in AIRFRAME_DRAG_CHOICES:
            raise ValueError(f"vehicle.airframe_drag must be one of {list(AIRFRAME_DRAG_CHOICES)}, "
                             f"got {self.airframe_drag!r}")
        if self.motor_input and self.airframe_drag == "ardupilot-sitl":
            raise ValueError("vehicle.airframe_drag \"ardupilot-sitl\" goes with the ardupilot "
                             "inner loop, not with motor_input")
        set_("wind", _vec("wind", self.wind, 3))
        for k in ("loss_in", "loss_out"):
            set_(k, _num(k, getattr(self, k), lo=0.0, hi=1.0))
        set_("seed", _int("seed", self.seed, 0, 2**63 - 1))
        if not isinstance(self.rates, dict):
            raise ValueError("[vehicle.rates] must be a table of message name = Hz")
        rates = {}
        for k, v in self.rates.items():
            if k not in STREAM_NAMES:
                raise ValueError(f"unknown stream {k!r} in [vehicle.rates]; known: {list(STREAM_NAMES)}")
            rates[k] = _num(f"rates.{k}", v, lo=0.0, hi=self.plant_rate)
        set_("rates", rates)
        if not isinstance(self.limits, Limits):
            raise ValueError("vehicle.limits must be a gs_core.config.Limits")
        if not isinstance(self.params, Params):
            raise ValueError("vehicle.params must be a gs_core.params.Params")

    @property
    def inner(self) -> str:
        """The inner loop in force: ``inner_loop`` with "auto" resolved to the autopilot's (to
        none, "ideal", with motor input: the controller then flies the motors itself)."""
        if self.inner_loop == "auto":
            return "ideal" if self.motor_input else self.autopilot
        return self.inner_loop

    def _error_in_force(self, value, part: str) -> tuple[float, float]:
        if value == "auto":
            return ESTIMATE_ERRORS.get(self.inner, {}).get(part, (0.0, 0.0))
        return value

    @property
    def height_error_in_force(self) -> tuple[float, float]:
        """The estimator height error in force, (std m, correlation time s): ``height_error``
        with "auto" resolved by the inner loop in force (``ESTIMATE_ERRORS``: px4
        ``PX4_HEIGHT_ERROR``, ardupilot ``ARDUPILOT_HEIGHT_ERROR``; ideal: none, (0, 0))."""
        return self._error_in_force(self.height_error, "height")

    @property
    def horizontal_error_in_force(self) -> tuple[float, float]:
        """The same for ``horizontal_error`` (px4 ``PX4_HORIZONTAL_ERROR``, ardupilot
        ``ARDUPILOT_HORIZONTAL_ERROR``)."""
        return self._error_in_force(self.horizontal_error, "horizontal")

    @property
    def estimate_bands_in_force(self) -> dict | None:
        """The estimate errors' faster part in force (``sim.vehicle.dynamics.BandError``'s
        bands by axis group): ``estimate_bands`` with "auto" resolved by the inner loop in force
        (px4: ``PX4_ESTIMATE_BANDS``, ardupilot: ``ARDUPILOT_ESTIMATE_BANDS``, ideal: None)."""
        v = self.estimate_bands
        if v == "auto":
            v = self.inner
        return ESTIMATE_ERRORS.get(v, {}).get("bands")

    @property
    def airframe_drag_in_force(self) -> str:
        """The airframe drag in force: ``airframe_drag`` with "auto" resolved by the inner loop
        in force (ardupilot: "ardupilot-sitl", ArduPilot SITL's frame drag; the others:
        "none")."""
        v = self.airframe_drag
        if v == "auto":
            v = "ardupilot-sitl" if self.inner == "ardupilot" else "none"
        return v

    @property
    def hover(self) -> float:
        """The hover thrust in force: the configured one or the personality's default."""
        if self.hover_thrust is not None:
            return self.hover_thrust
        return 0.39 if self.autopilot == "ardupilot" else 0.5

    @property
    def descent_speed(self) -> float:
        """The landing speed in force: configured, or PX4 MPC_LAND_SPEED 0.7 m/s, ArduPilot
        LAND_SPEED 0.5 m/s."""
        if self.land_speed is not None:
            return self.land_speed
        return 0.5 if self.autopilot == "ardupilot" else 0.7

    @property
    def bundle(self) -> bool:
        """Whether UDP links bundle the messages of one instant ("auto": in lockstep)."""
        return self.lockstep if self.bundle_datagrams == "auto" else bool(self.bundle_datagrams)

    @property
    def period_steps(self) -> int:
        return int(round(self.lockstep_period * self.plant_rate))

    def replace(self, **changes) -> "VehicleConfig":
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, d: dict, *, source: str | Path | None = None) -> "VehicleConfig":
        """From the ``[vehicle]`` table (a dict); sub-tables rates, limits, params. ``source``
        (the file) is named in error messages."""
        kw = dict(check_table(d, cls, "vehicle", source=source))
        if "limits" in kw:
            kw["limits"] = from_table(Limits, kw["limits"], "vehicle.limits", source=source,
                                      base=dataclasses.asdict(vehicle_limits()))
        if "params" in kw:
            kw["params"] = from_table(Params, kw["params"], "vehicle.params", source=source)
        for k in ("home", "noise", "height_error", "horizontal_error", "wind", "gcs_sysids"):
            if k in kw and isinstance(kw[k], list):
                kw[k] = tuple(kw[k])
        return build(cls, kw, source=source)


def load_config(path: str | Path | None) -> VehicleConfig:
    """Read the ``[vehicle]`` table of a TOML file (other tables are ignored, except that a
    top-level ``[params]`` gives the physical parameters unless ``[vehicle.params]`` does)."""
    if path is None:
        return VehicleConfig()
    d = load_toml(path)
    veh = d.get("vehicle", {})
    if isinstance(veh, dict) and "params" not in veh and isinstance(d.get("params"), dict):
        veh = {**veh, "params": d["params"]}
    return VehicleConfig.from_dict(veh, source=path)
