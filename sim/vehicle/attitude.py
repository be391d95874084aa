"""The autopilot's attitude loop: what stands between an attitude setpoint and the model's
angular accelerations.

Frame: the model's (ENU/FLU, ZYX) Euler angles ``(theta, phi, psi)`` and their rates; the
conversion from MAVLink's quaternion and FRD body rates happens once per setpoint, through
:mod:`mavwire.frames` (see :mod:`sim.vehicle.setpoints`).

Law, per axis (pitch theta, roll phi, yaw psi), at the plant rate::

    u_i = wn^2 e + 2 zeta wn (rate_ref - rate) + d_i rate,      e = ref - angle

(the yaw error is the shortest way, ``wrap_pi(psi_ref - psi)``; ``d_i`` is the model's own
rotational drag (4.4), cancelled so the loop is a pure double integrator). ``rate_ref`` is the
setpoint's body-rate feed-forward converted to Euler rates (zero when the setpoint ignores
rates). With the default wn = 25 rad/s, zeta = 0.8 for roll/pitch and a 20 ms motor lag, a 10 deg
step settles to 1 deg in about 0.11 s with under 0.5 deg overshoot (tests/sim/vehicle).

The thrust channel is open loop: u1 is whatever the command says (m/s^2, thrust / mass).

Pure: floats in, floats out, no state besides the gains.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from gs_core.angles import wrap_pi

__all__ = ["AttitudeCommand", "AttitudeLoop", "LEVEL"]


@dataclass(frozen=True)
class AttitudeCommand:
    """What the attitude loop tracks, in the model frame.

    Attributes
    ----------
    theta, phi, psi : float
        Reference pitch, roll, yaw (rad, model ENU/FLU ZYX).
    theta_dot, phi_dot, psi_dot : float
        Euler-rate feed-forward (rad/s).
    u1 : float
        Thrust / mass, m/s^2 (before the motor limits).
    thrust : float or None
        The setpoint's normalised thrust (0..1) when it is flown as raw thrust (PX4 OFFBOARD,
        ArduCopter GUID_OPTIONS 8), else None. The ideal loop ignores it and flies ``u1``; the
        realistic inner loops (:mod:`sim.vehicle.inner_loop`) map it with their own true hover
        thrust and angle boost.
    stamp : int
        Count of the setpoints accepted so far (0: none); a realistic inner loop sees a new
        message when it changes (ArduCopter extrapolates the target between messages).
    """

    theta: float = 0.0
    phi: float = 0.0
    psi: float = 0.0
    theta_dot: float = 0.0
    phi_dot: float = 0.0
    psi_dot: float = 0.0
    u1: float = 0.0
    thrust: float | None = None
    stamp: int = 0


LEVEL = AttitudeCommand()


class AttitudeLoop:
    """PD attitude loop with rate feed-forward and drag cancellation (module docstring).

    Parameters
    ----------
    wn, zeta : float
        Natural frequency (rad/s) and damping of the roll and pitch axes.
    yaw_wn, yaw_zeta : float
        The same for yaw.
    drag : (d4, d5, d6)
        The model's rotational drag coefficients (``Params.drag[3:]``), 1/s.
    """

    def __init__(self, wn: float = 25.0, zeta: float = 0.8, yaw_wn: float = 12.0,
                 yaw_zeta: float = 0.9, drag: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        for name, v in (("wn", wn), ("zeta", zeta), ("yaw_wn", yaw_wn), ("yaw_zeta", yaw_zeta)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"attitude loop: {name} must be a finite number > 0, got {v!r}")
        self.kp = float(wn) ** 2
        self.kd = 2.0 * float(zeta) * float(wn)
        self.kp_yaw = float(yaw_wn) ** 2
        self.kd_yaw = 2.0 * float(yaw_zeta) * float(yaw_wn)
        self.drag = tuple(float(d) for d in drag)

    def motors_off(self) -> None:
        """The motors stopped (disarmed): nothing to reset in this stateless loop."""

    def __call__(self, cmd: AttitudeCommand, theta: float, phi: float, psi: float,
                 theta_dot: float, phi_dot: float, psi_dot: float) -> tuple[float, float, float, float]:
        """u = (u1, u2, u3, u4) for the current attitude and Euler rates (before limits)."""
        kp, kd = self.kp, self.kd
        d4, d5, d6 = self.drag
        u2 = kp * (cmd.theta - theta) + kd * (cmd.theta_dot - theta_dot) + d4 * theta_dot
        u3 = kp * (cmd.phi - phi) + kd * (cmd.phi_dot - phi_dot) + d5 * phi_dot
        u4 = (self.kp_yaw * wrap_pi(cmd.psi - psi) + self.kd_yaw * (cmd.psi_dot - psi_dot)
              + d6 * psi_dot)
        return cmd.u1, u2, u3, u4
