"""Realistic inner loops: what ArduCopter and PX4 do to an attitude setpoint.

The ideal loop (:class:`sim.vehicle.attitude.AttitudeLoop`, ``--inner-loop ideal``) is a PD
with rate feed-forward at wn 25 rad/s and a linear thrust map: a 10 deg step is reached in
about 0.1 s. The real stacks in ``../shared/autopilots`` are far slower (their README): the
attitude reaches a commanded step 0.28-0.32 s late on ArduCopter and 155-205 ms late on PX4.
The two loops here reproduce the mechanisms behind those numbers, per model Euler axis
(pitch theta, roll phi, yaw psi; the cascade runs on Euler angles and Euler rates, a
small-angle simplification of the stacks' quaternion/body-rate controllers), at the plant
rate, with the airframe's 20 ms motor lag after them.

``ardupilot`` (ArduCopter 4.x ``AC_AttitudeControl::input_quaternion`` with
``ATC_RATE_FF_ENAB`` 1)
    1. the setpoint reaches the controller ``delay`` (30 ms) late;
    2. the *desired* attitude is the last message's; between messages it is extrapolated with
       the message's rates (``attitude_desired_quat.rotate(ang_vel * dt)``): the body rates of a
       setpoint do nothing else;
    3. input shaping: the *target* rate moves towards ``sqrt_controller(desired - target,
       1 / ATC_INPUT_TC, ATC_ACCEL_MAX)`` at most by ``ATC_ACCEL_MAX`` per second and
       integrates to the target attitude (the README's observation that the rates "only
       extrapolate the target": they are not added to the shaper's rate, so a ramp is
       followed ``ATC_INPUT_TC`` late) (``ATC_INPUT_TC`` 0.15 s, accel 110000 cdeg/s^2 roll
       and pitch, 27000 yaw);
    4. angle P (``ATC_ANG_*_P`` 4.5) plus ``rate_ff`` (0.3) times the target rate as
       feed-forward gives the rate command (ArduCopter feeds the whole target rate forward;
       0.3 lumps what lags behind it in SITL, filters and motors, and was tuned so that the
       response matches the one ``gsq identify`` measured on ArduCopter SITL: wn 6.3 rad/s,
       zeta 0.92, delay 45 ms); a PI rate loop (``rate_kp`` 1/s, ``rate_ki`` 1/s^2, the rate filter as a
       first-order lag ``rate_tau``) gives the angular acceleration (yaw: a weak rate loop,
       5 /s, tuned to ArduCopter SITL's underdamped yaw, wn 5.0 rad/s, zeta 0.49);
    5. thrust (raw, GUID_OPTIONS 8): ``u1 = g thrust / 0.39`` (MOT_THST_HOVER of the SITL
       quad) divided by ``cos(tilt of the shaped target)`` (angle boost, clipped at 0.1) and
       multiplied by ArduCopter's inverted factor ``clip(10 cos(tilt), 0, 1)``;
    6. spool-up: after arming the thrust is scaled by a ramp from 0 to 1 over ``spool_time``
       (2 s) from the first command, so a take-off at thrust 0.5 leaves the ground about 1.6 s
       after the first setpoint.
``px4`` (PX4 ``mc_att_control`` / ``mc_rate_control`` with the SIH airframe)
    1. the setpoint reaches the controller ``delay`` (40 ms) late;
    2. rate setpoint = ``att_p`` (5.0 roll/pitch, 2.8 yaw; PX4's MC_ROLL_P is 6.5, the lower
       value lumps SIH's actuator lag, tuned to the response ``gsq identify`` measured on PX4
       SIH: wn 9.9 rad/s, zeta 0.94, delay 53 ms) times the angle error, plus the
       setpoint's rates as feed-forward (PX4 writes them into its rate setpoint), limited to
       ``MC_*RATE_MAX`` (220 deg/s roll/pitch, 200 yaw);
    3. a PI rate loop (as above) gives the angular acceleration (yaw: 3 /s, tuned to PX4
       SIH's slow, underdamped yaw, wn 3.1 rad/s, zeta 0.40);
    4. thrust (raw): ``u1 = g thrust / 0.49``, SIH's true hover (MPC_THR_HOVER stays 0.5);
       SIH's linear drag is added to the airframe's translational drag *per unit mass*:
       ``SIH_KDV`` 1 N s/m on SIH's ``SIH_MASS`` 1 kg is 1.0 1/s, i.e. ``m SIH_KDV / SIH_MASS``
       (2 N s/m on the 2 kg model; :data:`SIH_DRAG`, applied by
       :class:`sim.vehicle.core.Vehicle`). Until December 2026 the 1 N s/m was added to the 2 kg
       model as it was (0.5 1/s): half SIH's drag, and the built-in vehicle was easier to fly
       than SIH (docs/autopilots.md, "Why SIH was harder").

Both refuse to disarm in the air until the land detector has seen the vehicle on the ground
for ``land_detect`` s (:attr:`InnerLoop.land_detect`, used by the commander: COMMAND_ACK
FAILED / TEMPORARILY_REJECTED and the STATUSTEXT "Disarming denied: not landed").

The lumped parameters were tuned so that a 10 deg roll or pitch step reaches half the step as
late as the README measured (ArduCopter 0.28-0.32 s, PX4 155-205 ms; :func:`step_lag`);
docs/vehicle.md gives the measured timings
and the commands. Interface: the airframe's loop protocol, ``loop(cmd, theta, phi, psi,
theta_dot, phi_dot, psi_dot) -> (u1, u2, u3, u4)`` once per plant step of ``h`` s, and
``motors_off()`` while disarmed. Stateful (shaper, integrators, delay line); no I/O.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from gs_core.angles import wrap_pi

from .attitude import AttitudeCommand, AttitudeLoop

__all__ = ["INNER_LOOPS", "InnerLoop", "ArduCopterLoop", "PX4Loop", "make_inner_loop",
           "SIH_KDV", "SIH_MASS", "SIH_DRAG", "step_lag"]

#: names accepted by ``gsq vehicle --inner-loop``
INNER_LOOPS = ("ideal", "ardupilot", "px4")
#: PX4 SIH linear drag coefficient, N s/m (SIH_KDV default)
SIH_KDV = 1.0
#: PX4 SIH vehicle mass, kg (SIH_MASS default)
SIH_MASS = 1.0
#: SIH's linear drag per unit mass, 1/s: what its airframe's velocity decays with
SIH_DRAG = SIH_KDV / SIH_MASS


def sqrt_controller(error: float, p: float, accel: float, dt: float) -> float:
    """ArduPilot's ``sqrt_controller``: a rate that brings ``error`` (rad) to zero, linear
    (``p * error``) near zero and limited by the deceleration ``accel`` (rad/s^2) far away,
    never overshooting within ``dt``."""
    lin = accel / (p * p)
    if error > lin:
        r = math.sqrt(2.0 * accel * (error - 0.5 * lin))
    elif error < -lin:
        r = -math.sqrt(2.0 * accel * (-error - 0.5 * lin))
    else:
        r = p * error
    lim = abs(error) / dt
    return min(max(r, -lim), lim)


@dataclass(frozen=True)
class _RateLoop:
    kp: float     # 1/s: angular acceleration per rate error
    ki: float     # 1/s^2
    tau: float    # s: first-order filter of the rate command
    i_max: float  # rad/s: integrator limit (as rate error integral * ki / kp)


class InnerLoop:
    """Common parts: setpoint delay line, rate PI loops, raw-thrust map (module docstring).

    Parameters
    ----------
    h : float
        Plant step, s.
    g : float
        Gravity, m/s^2.
    drag : (d4, d5, d6)
        The model's rotational drag (``Params.drag[3:]``), 1/s, cancelled as the ideal loop
        does (a rate loop's integrator would remove it anyway).
    hover : float
        True hover thrust of the airframe the loop pretends to be (0..1).
    delay : float
        Transport delay of the setpoint, s.
    rate : (3,) _RateLoop
        Rate loops of pitch, roll, yaw.
    land_detect : float
        Time on the ground before the land detector says landed, s.
    """

    name = "base"

    def __init__(self, h: float, g: float, drag, *, hover: float, delay: float,
                 rate: tuple[_RateLoop, _RateLoop, _RateLoop], land_detect: float) -> None:
        if not (h > 0 and math.isfinite(h)):
            raise ValueError(f"inner loop: plant step must be > 0, got {h!r}")
        if not 0 < hover < 1:
            raise ValueError(f"inner loop: hover thrust must be in (0, 1), got {hover!r}")
        if delay < 0 or not math.isfinite(delay):
            raise ValueError(f"inner loop: delay must be >= 0, got {delay!r}")
        self.h = float(h)
        self.g = float(g)
        self.drag = tuple(float(d) for d in drag)
        self.hover = float(hover)
        self.delay = float(delay)
        self.land_detect = float(land_detect)
        self.rate = rate
        self._n_delay = int(round(delay / h))
        self._alpha = [1.0 - math.exp(-h / r.tau) if r.tau > 0 else 1.0 for r in rate]
        self.motors_off()

    def motors_off(self) -> None:
        """Disarmed: clear the delay line, integrators and filters."""
        self._line: deque = deque()
        self._wf = [0.0, 0.0, 0.0]   # filtered rate command
        self._i = [0.0, 0.0, 0.0]    # rate error integral
        self._reset()

    def _reset(self) -> None:  # personality state
        pass

    def _delayed(self, cmd: AttitudeCommand) -> AttitudeCommand:
        n = self._n_delay
        if n == 0:
            return cmd
        line = self._line
        line.append(cmd)
        if len(line) <= n:
            return line[0]
        return line.popleft()

    def _rate_loop(self, i: int, w_cmd: float, w: float) -> float:
        """Angular acceleration (rad/s^2) of axis ``i`` for the rate command ``w_cmd``."""
        r = self.rate[i]
        wf = self._wf[i] + self._alpha[i] * (w_cmd - self._wf[i])
        self._wf[i] = wf
        e = wf - w
        if r.ki > 0:
            ii = self._i[i] + e * self.h
            lim = r.i_max * r.kp / r.ki
            self._i[i] = ii = min(max(ii, -lim), lim)
            return r.kp * e + r.ki * ii + self.drag[i] * w
        return r.kp * e + self.drag[i] * w

    def _raw_u1(self, cmd: AttitudeCommand) -> float:
        if cmd.thrust is None:
            return cmd.u1
        return self.g * cmd.thrust / self.hover


class ArduCopterLoop(InnerLoop):
    """ArduCopter-like inner loop (module docstring, ``ardupilot``)."""

    name = "ardupilot"

    def __init__(self, h: float, g: float = 9.8, drag=(0.0, 0.0, 0.0), *,
                 input_tc: float = 0.15, ang_p=(4.5, 4.5, 4.5),
                 accel_max=(math.radians(1100.0), math.radians(1100.0), math.radians(270.0)),
                 rate_kp=(25.0, 25.0, 5.0), rate_ki=(10.0, 10.0, 5.0), rate_tau=0.01,
                 hover: float = 0.39, delay: float = 0.03, spool_time: float = 2.0,
                 land_detect: float = 1.0, rate_ff: float = 0.3) -> None:
        if not input_tc > 0:
            raise ValueError(f"ardupilot inner loop: ATC_INPUT_TC must be > 0, got {input_tc!r}")
        if spool_time < 0:
            raise ValueError(f"ardupilot inner loop: spool_time must be >= 0, got {spool_time!r}")
        self.input_tc = float(input_tc)
        self.ang_p = tuple(float(v) for v in ang_p)
        self.accel_max = tuple(float(v) for v in accel_max)
        self.spool_time = float(spool_time)
        self.rate_ff = float(rate_ff)
        rate = tuple(_RateLoop(kp, ki, rate_tau, 0.5) for kp, ki in zip(rate_kp, rate_ki))
        super().__init__(h, g, drag, hover=hover, delay=delay, rate=rate,
                         land_detect=land_detect)

    def _reset(self) -> None:
        self._stamp = None
        self._des = None                  # desired attitude (extrapolated message)
        self._tgt = None                  # shaped target attitude
        self._tgt_rate = [0.0, 0.0, 0.0]  # shaped target rate
        self._spool = 0.0

    @property
    def desired(self) -> tuple[float, float, float] | None:
        """The desired attitude (the last message, extrapolated), rad, or None."""
        return None if self._des is None else tuple(self._des)

    @property
    def target(self) -> tuple[float, float, float] | None:
        """The shaped attitude target (theta, phi, psi), rad, or None before the first command."""
        return None if self._tgt is None else tuple(self._tgt)

    def __call__(self, cmd: AttitudeCommand, theta: float, phi: float, psi: float,
                 theta_dot: float, phi_dot: float, psi_dot: float):
        h = self.h
        c = self._delayed(cmd)
        ang = (theta, phi, psi)
        w = (theta_dot, phi_dot, psi_dot)
        r = (c.theta_dot, c.phi_dot, c.psi_dot)
        if self._tgt is None:              # first command after arming: start from the attitude
            self._tgt = list(ang)
            self._des = [c.theta, c.phi, c.psi]
            self._stamp = c.stamp
        elif c.stamp != self._stamp or c.thrust is None:
            # a new message (or the autopilot's own guidance, recomputed every update)
            self._stamp = c.stamp
            self._des = [c.theta, c.phi, c.psi]
        else:                              # between messages: extrapolate with its rates
            d = self._des
            d[0] += r[0] * h
            d[1] += r[1] * h
            d[2] += r[2] * h
        des, tgt, tr = self._des, self._tgt, self._tgt_rate
        p_in = 1.0 / self.input_tc
        u = [0.0, 0.0, 0.0]
        for i in range(3):
            err = des[i] - tgt[i]
            if i == 2:
                err = wrap_pi(err)
            am = self.accel_max[i]
            want = sqrt_controller(err, p_in, am, h)
            dv = am * h
            tr[i] += min(max(want - tr[i], -dv), dv)
            tgt[i] += tr[i] * h
            e_ang = tgt[i] - ang[i]
            if i == 2:
                e_ang = wrap_pi(e_ang)
            u[i] = self._rate_loop(i, self.rate_ff * tr[i] + self.ang_p[i] * e_ang, w[i])
        u1 = self._raw_u1(c)
        if c.thrust is not None:           # angle boost (raw thrust only, as GUIDED_NOGPS)
            cos_t = math.cos(tgt[0]) * math.cos(tgt[1])
            inv = min(max(10.0 * math.cos(theta) * math.cos(phi), 0.0), 1.0)
            u1 = u1 * inv / min(max(cos_t, 0.1), 1.0)
        if self._spool < 1.0:
            self._spool = 1.0 if self.spool_time == 0 else min(1.0, self._spool + h / self.spool_time)
            u1 *= self._spool
        return u1, u[0], u[1], u[2]


class PX4Loop(InnerLoop):
    """PX4-like inner loop (module docstring, ``px4``)."""

    name = "px4"

    def __init__(self, h: float, g: float = 9.8, drag=(0.0, 0.0, 0.0), *,
                 att_p=(5.0, 5.0, 2.8),
                 rate_max=(math.radians(220.0), math.radians(220.0), math.radians(200.0)),
                 rate_kp=(30.0, 30.0, 3.0), rate_ki=(20.0, 20.0, 3.0), rate_tau=0.01,
                 hover: float = 0.49, delay: float = 0.04, land_detect: float = 1.0) -> None:
        self.att_p = tuple(float(v) for v in att_p)
        self.rate_max = tuple(float(v) for v in rate_max)
        rate = tuple(_RateLoop(kp, ki, rate_tau, 0.5) for kp, ki in zip(rate_kp, rate_ki))
        super().__init__(h, g, drag, hover=hover, delay=delay, rate=rate,
                         land_detect=land_detect)

    def __call__(self, cmd: AttitudeCommand, theta: float, phi: float, psi: float,
                 theta_dot: float, phi_dot: float, psi_dot: float):
        c = self._delayed(cmd)
        e = (c.theta - theta, c.phi - phi, wrap_pi(c.psi - psi))
        ff = (c.theta_dot, c.phi_dot, c.psi_dot)
        w = (theta_dot, phi_dot, psi_dot)
        u = [0.0, 0.0, 0.0]
        for i in range(3):
            m = self.rate_max[i]
            w_sp = min(max(self.att_p[i] * e[i] + ff[i], -m), m)
            u[i] = self._rate_loop(i, w_sp, w[i])
        return self._raw_u1(c), u[0], u[1], u[2]


def make_inner_loop(name: str, h: float, g: float, drag, *, ideal_gains=None):
    """The loop called ``name`` (:data:`INNER_LOOPS`) for plant step ``h`` s.

    ``ideal_gains`` = (wn, zeta, yaw_wn, yaw_zeta) of the ideal loop (the SIM_ATT_* params).
    """
    if name == "ideal":
        gains = ideal_gains if ideal_gains is not None else ()
        return AttitudeLoop(*gains, drag=drag)
    if name == "ardupilot":
        return ArduCopterLoop(h, g, drag)
    if name == "px4":
        return PX4Loop(h, g, drag)
    raise ValueError(f"unknown inner loop {name!r}; use one of {', '.join(INNER_LOOPS)}")


def step_lag(t, y, step: float, t0: float = 0.0, frac: float = 0.5) -> float:
    """Time after ``t0`` at which ``y`` first reaches ``frac`` of ``step`` (linear
    interpolation between samples), s; NaN if it never does.

    The "lag" of docs/vehicle.md is the half-step time (``frac`` 0.5): the README's
    0.28-0.32 s for ArduCopter SITL is its half-step time as ``gsq identify`` measured it.
    """
    level = frac * step
    prev_t = prev_y = None
    for ti, yi in zip(t, y):
        if ti < t0:
            continue
        if (yi - level) * math.copysign(1.0, step) >= 0:
            if prev_t is None:
                return ti - t0
            return prev_t + (level - prev_y) / (yi - prev_y) * (ti - prev_t) - t0
        prev_t, prev_y = ti, yi
    return math.nan
