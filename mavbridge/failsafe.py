"""The bridge's failsafe: level attitude and a slow descent, then disarm on the ground.

Entered on stale or non-finite telemetry (or when the core refuses its input). It does not
integrate and does not need telemetry: the vertical velocity is dead-reckoned from the thrust it
commands (a hovering vehicle with thrust = hover_thrust holds its vertical speed), starting from
the core's last estimate, and regulated to ``-descent_rate``. The attitude setpoint is level at
the last known yaw. Touchdown is detected by the first of: the vehicle's EXTENDED_SYS_STATE
saying ON_GROUND, fresh position telemetry at the ground and at rest for 0.5 s, or the
dead-reckoned height 1 m below the ground (the vehicle has had 2 s to settle).
"""
from __future__ import annotations

import math

import numpy as np

from .setpoint import AttitudeSetpoint, SetpointMapping, attitude_setpoint

__all__ = ["Failsafe"]


class Failsafe:
    """Open-loop descent controller.

    Parameters
    ----------
    reason : str
        Why it was entered (logged and sent as STATUSTEXT).
    x_hat : ndarray, shape (12,)
        The core's last estimate (model frame).
    ground_z : float
        Height of the ground (ENU z of the take-off point), m.
    mapping : SetpointMapping
    dt : float
        Control period, s.
    descent_rate : float
        m/s (> 0).
    gain : float
        Velocity loop gain, 1/s; the commanded vertical acceleration is limited to +-2 m/s^2.
    """

    def __init__(self, reason: str, x_hat: np.ndarray, ground_z: float, mapping: SetpointMapping,
                 dt: float, descent_rate: float = 0.5, gain: float = 2.0) -> None:
        self.reason = reason
        self.z = float(x_hat[2]) if math.isfinite(float(x_hat[2])) else ground_z + 10.0
        vz = float(x_hat[8])
        self.vz = vz if math.isfinite(vz) else 0.0
        self.psi = float(x_hat[5]) if math.isfinite(float(x_hat[5])) else 0.0
        self.ground_z = ground_z
        self.mapping, self.dt = mapping, dt
        self.descent_rate, self.gain = descent_rate, gain
        self.t = 0.0
        self._at_rest = 0.0
        self.touchdown = ""

    def step(self, fresh_pos: np.ndarray | None, fresh_vel: np.ndarray | None,
             on_ground_reported: bool) -> AttitudeSetpoint:
        """One control period: the setpoint to send; sets ``touchdown`` when landed."""
        if fresh_pos is not None and fresh_vel is not None:  # telemetry is back: trust it
            self.z, self.vz = float(fresh_pos[2]), float(fresh_vel[2])
            near = self.z - self.ground_z < 0.05 and abs(self.vz) < 0.15
            self._at_rest = self._at_rest + self.dt if near else 0.0
        g = self.mapping.g
        a = min(max(self.gain * (-self.descent_rate - self.vz), -2.0), 2.0)
        if not self.touchdown:
            if on_ground_reported:
                self.touchdown = "vehicle reports on ground"
            elif self._at_rest >= 0.5:
                self.touchdown = "telemetry at rest on the ground"
            elif self.z < self.ground_z - 1.0:
                self.touchdown = "dead-reckoned height 1 m below ground"
        self.t += self.dt
        self.vz += a * self.dt
        self.z += self.vz * self.dt
        x = np.zeros(12)
        x[5] = self.psi
        u1 = 0.0 if self.touchdown else g + a
        return attitude_setpoint(np.array([u1, 0.0, 0.0, 0.0]), x, self.mapping)
