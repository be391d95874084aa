"""Airframe drag beyond the model's linear k1..k3: ArduPilot SITL's multicopter frame drag.

ArduCopter SITL (``../shared/autopilots``, ArduPilot master 64a9c78, 2026-03) does not have a
linear drag: its multicopter frame (``libraries/SITL/SIM_Frame.cpp``, ``Frame::init`` and
``Frame::calculate_forces``; per rotor ``libraries/SITL/SIM_Motor.cpp``,
``Motor::calculate_forces``; the constants are the default ``Frame::Model`` of
``SIM_Frame.h``) applies two forces in *body* axes, from the body-frame air velocity ``v_b``:

* momentum drag of every rotor, along each body axis, ``mdrag_coef sqrt(rho A / n) v_b
  sqrt(T_i)`` for rotor thrust ``T_i`` (N; x and y use the rotor's axial thrust, z the same
  for untilted rotors): summed over ``n`` rotors with ``T_i = T / n`` it is ``mdrag_coef
  sqrt(rho A T) v_b``, linear in the velocity and growing with the square root of the thrust;
* bluff-body drag ``areaCd rho v_b |v_b| / 2`` on each body axis separately, quadratic.

``Frame::init`` splits a reference test (the frame flies level at ``refSpd`` m/s tilted
``refAngle`` deg, so the drag is ``m g tan(refAngle)``) between the two: the momentum drag at
that point, ``cos(refAngle) mdrag_coef refSpd cos(refAngle) sqrt(rho_ref A m g / cos(refAngle))``,
and ``areaCd`` takes the rest at ``refSpd``; if the momentum drag alone exceeds it,
``mdrag_coef`` is scaled down and ``areaCd`` is 0.

Defaults (``SIM_Frame.h``'s default model, the ``--model quad`` of the SITL): mass 3.0 kg,
``refSpd`` 15.08 m/s, ``refAngle`` 45 deg, ``refAlt`` 593 m, ``disc_area`` 0.385 m^2 (four
0.35 m rotors), ``mdrag_coef`` 0.2, 4 motors; the air density is the ISA troposphere's
(ArduPilot's ``get_air_density_for_alt_amsl``) at ``refAlt`` for the split and at ``alt_amsl``
(default 584 m, the SITL's default home, CMAC) in flight. That gives ``areaCd`` 0.174 m^2 and,
per unit mass at hover thrust, 0.241 v + 0.0336 v|v| m/s^2: measured on ArduCopter SITL's truth
(SIM_STATE body accelerations against body velocities, circle flights at 0.8-3.1 m/s), 0.242 v
+ 0.033-0.034 v|v| (docs/vehicle.md).

Here the forces act *per unit mass* of the SITL's frame: the acceleration is
``mdrag_coef sqrt(rho A u1 / m) v_b + areaCd rho v_b |v_b| / (2 m)`` with ``u1`` the thrust per
unit mass (m/s^2) of the simulated airframe, so the 2 kg model decelerates as the 3 kg SITL
frame does (as SIH's drag is applied per unit mass, :data:`sim.vehicle.inner_loop.SIH_DRAG`).
Not modelled: the rotor velocity from the body rates (``gyro x position``; its forces cancel
over a symmetric frame), the drag's torques, the SITL's accelerometer noise and wind.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["SitlFrameDrag", "air_density", "GRAVITY_MSS"]

#: ArduPilot's GRAVITY_MSS, m/s^2 (the reference test's weight)
GRAVITY_MSS = 9.80665


def air_density(alt_amsl: float) -> float:
    """ISA troposphere air density at ``alt_amsl`` m, kg/m^3: 1.225 (T / 288.15)^4.2559 with
    T = 288.15 - 0.0065 alt (ArduPilot's ``get_air_density_for_alt_amsl`` below 11 km)."""
    t = 288.15 - 0.0065 * float(alt_amsl)
    return 1.225 * (t / 288.15) ** 4.2559


@dataclass(frozen=True)
class SitlFrameDrag:
    """ArduPilot SITL's multicopter frame drag (module docstring), as an acceleration law.

    Call it with the world-ENU velocity, the ZYX Euler angles of the model (pitch theta, roll
    phi, yaw psi) and the thrust per unit mass ``u1``: it returns the drag acceleration in world
    ENU, m/s^2.
    """

    mass: float = 3.0
    ref_speed: float = 15.08
    ref_angle_deg: float = 45.0
    ref_alt: float = 593.0
    disc_area: float = 0.385
    mdrag_coef: float = 0.2
    num_motors: int = 4
    alt_amsl: float = 584.0
    #: the split of the reference drag (computed): areaCd m^2 and the effective mdrag_coef
    area_cd: float = field(init=False)
    mdrag: float = field(init=False)

    def __post_init__(self) -> None:
        for k in ("mass", "ref_speed", "disc_area"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"SITL frame drag: {k} must be > 0, got {v!r}")
        if not (0.0 < self.ref_angle_deg < 90.0):
            raise ValueError(f"SITL frame drag: ref_angle_deg must be in (0, 90), got {self.ref_angle_deg!r}")
        if not (math.isfinite(self.mdrag_coef) and self.mdrag_coef >= 0):
            raise ValueError(f"SITL frame drag: mdrag_coef must be >= 0, got {self.mdrag_coef!r}")
        if int(self.num_motors) < 1:
            raise ValueError(f"SITL frame drag: num_motors must be >= 1, got {self.num_motors!r}")
        ang = math.radians(self.ref_angle_deg)
        weight = self.mass * GRAVITY_MSS
        drag_force = weight * math.tan(ang)
        cos_t = math.cos(ang)
        rho = air_density(self.ref_alt)
        mom = cos_t * self.mdrag_coef * self.ref_speed * cos_t * math.sqrt(weight / cos_t * rho * self.disc_area)
        if mom > drag_force:
            mdrag, area_cd = self.mdrag_coef * drag_force / mom, 0.0
        else:
            mdrag = self.mdrag_coef
            area_cd = (drag_force - mom) / (0.5 * rho * self.ref_speed ** 2)
        object.__setattr__(self, "mdrag", mdrag)
        object.__setattr__(self, "area_cd", area_cd)
        rho_f = air_density(self.alt_amsl)
        object.__setattr__(self, "_rho", rho_f)
        # per unit mass: momentum k sqrt(u1) v_b, quadratic q v_b |v_b|
        object.__setattr__(self, "_k", mdrag * math.sqrt(rho_f * self.disc_area / self.mass))
        object.__setattr__(self, "_q", area_cd * 0.5 * rho_f / self.mass)

    def linear(self, u1: float) -> float:
        """The momentum drag per unit mass and velocity at thrust ``u1`` m/s^2, 1/s."""
        return self._k * math.sqrt(max(u1, 0.0))

    @property
    def quadratic(self) -> float:
        """The bluff-body drag per unit mass, ``areaCd rho / (2 m)``, 1/m."""
        return self._q

    def body(self, vb, u1: float) -> tuple[float, float, float]:
        """The drag acceleration for the body-frame velocity ``vb`` (3,), body axes, m/s^2."""
        k = self.linear(u1)
        q = self._q
        return tuple(-(k * v + q * v * abs(v)) for v in vb)

    def __call__(self, vx: float, vy: float, vz: float, theta: float, phi: float, psi: float,
                 u1: float) -> tuple[float, float, float]:
        """The drag acceleration in world ENU, m/s^2 (body axes: R = Rz(psi) Ry(theta)
        Rx(phi), the rotation whose third column is the thrust direction of
        :func:`gs_core.model.f`)."""
        cth, sth = math.cos(theta), math.sin(theta)
        cph, sph = math.cos(phi), math.sin(phi)
        cps, sps = math.cos(psi), math.sin(psi)
        # columns of R: body x, y, z in world
        r11, r21, r31 = cps * cth, sps * cth, -sth
        r12, r22, r32 = cps * sth * sph - sps * cph, sps * sth * sph + cps * cph, cth * sph
        r13, r23, r33 = cps * sth * cph + sps * sph, sps * sth * cph - cps * sph, cth * cph
        bx = r11 * vx + r21 * vy + r31 * vz
        by = r12 * vx + r22 * vy + r32 * vz
        bz = r13 * vx + r23 * vy + r33 * vz
        dx, dy, dz = self.body((bx, by, bz), u1)
        return (r11 * dx + r12 * dy + r13 * dz,
                r21 * dx + r22 * dy + r23 * dz,
                r31 * dx + r32 * dy + r33 * dz)
