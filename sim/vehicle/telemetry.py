"""Telemetry out: a snapshot of the vehicle at one simulated instant, and the MAVLink
messages built from it. Every frame conversion goes through :mod:`mavwire.frames`.

Contents (all times are simulated time since start):

ATTITUDE
    roll, pitch, yaw (NED/FRD, ZYX, yaw in (-pi, pi]), body rates FRD; time_boot_ms.
ATTITUDE_QUATERNION
    q = [w, x, y, z] rotating FRD to NED, the same body rates.
LOCAL_POSITION_NED
    position and velocity in NED, origin = home (the model's ENU origin); time_boot_ms.
ODOMETRY
    frame_id MAV_FRAME_LOCAL_NED, child_frame_id MAV_FRAME_BODY_FRD; position NED, q;
    velocity in the child frame (body FRD), as the MAVLink spec and PX4 do; body rates FRD;
    covariances unknown (NaN); estimator_type MAV_ESTIMATOR_TYPE_AUTOPILOT; time_usec.
GLOBAL_POSITION_INT
    home + local offset on a flat earth (R = 6 378 137 m); alt AMSL and relative, mm; NED
    velocity cm/s; hdg = yaw in cdeg 0..35999.
HIL_STATE_QUATERNION
    the truth, as PX4 SIH sends it on request (off by default, SET_MESSAGE_INTERVAL 115): the
    true attitude quaternion and body rates, the true position as lat, lon (1e-7 deg) and alt
    AMSL (mm) on the same flat earth, the true NED velocity (cm/s), time_usec; no estimate
    error, no noise. ``python -m tools.estimate_error`` compares it with LOCAL_POSITION_NED.
HOME_POSITION, EXTENDED_SYS_STATE (landed state), SYS_STATUS (errors_comm = rejected packets),
ATTITUDE_TARGET (the attitude loop's current reference and normalised thrust),
HEARTBEAT, AUTOPILOT_VERSION, STATUSTEXT.

Noise (``--noise POS,YAW``) is drawn once per snapshot and applies to position (x, y, z) and
yaw in every message of that snapshot.
"""
from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from gs_core.model import IPHI, IPHID, IPSI, IPSID, ITHETA, ITHETAD, IVEL
from mavwire import frames

__all__ = ["Snapshot", "Telemetry", "R_EARTH"]

M = mavlink
R_EARTH = 6378137.0
_NAN21 = [float("nan")] * 21
_ENC = mavlink.MAVLink(None)  # message constructor only; links pack with their own encoder


class Snapshot:
    """The vehicle at one step: true state ``x`` (model frame, list of 12) and measured
    ``meas`` = (x, y, z, psi) with noise. Derived MAVLink quantities are computed lazily."""

    __slots__ = ("step", "t", "x", "meas", "_c")

    def __init__(self, step: int, t: float, x, meas) -> None:
        self.step = step
        self.t = t
        self.x = list(x)
        self.meas = list(meas)
        self._c: dict = {}

    @property
    def time_boot_ms(self) -> int:
        return int(self.t * 1000.0 + 0.5) & 0xFFFFFFFF

    @property
    def time_usec(self) -> int:
        return int(self.t * 1e6 + 0.5)

    def euler(self) -> tuple[float, float, float]:
        """MAVLink (roll, pitch, yaw)."""
        c = self._c.get("euler")
        if c is None:
            r, p, y = frames.mavlink_euler_from_model(self.x[ITHETA], self.x[IPHI], self.meas[3])
            c = self._c["euler"] = (float(r), float(p), float(y))
        return c

    def rates(self) -> tuple[float, float, float]:
        """FRD body rates (p, q, r)."""
        c = self._c.get("rates")
        if c is None:
            x = self.x
            p, q, r = frames.body_rates_frd_from_model_euler_rates(
                x[ITHETA], x[IPHI], x[IPSI], x[ITHETAD], x[IPHID], x[IPSID])
            c = self._c["rates"] = (float(p), float(q), float(r))
        return c

    def quat(self) -> list[float]:
        c = self._c.get("q")
        if c is None:
            c = self._c["q"] = frames.quat_ned_frd_from_model(self.x[ITHETA], self.x[IPHI], self.meas[3]).tolist()
        return c

    def pos_ned(self) -> list[float]:
        c = self._c.get("pos")
        if c is None:
            c = self._c["pos"] = frames.enu_to_ned(self.meas[:3]).tolist()
        return c

    def vel_ned(self) -> list[float]:
        c = self._c.get("vel")
        if c is None:
            c = self._c["vel"] = frames.enu_to_ned(self.x[IVEL]).tolist()
        return c

    def vel_frd(self) -> list[float]:
        c = self._c.get("vfrd")
        if c is None:
            R = frames.R_ned_frd_from_quat(np.array(self.quat()))
            c = self._c["vfrd"] = (R.T @ np.array(self.vel_ned())).tolist()
        return c


class Telemetry:
    """Builds messages from snapshots and the vehicle's state.

    Parameters
    ----------
    vehicle
        The :class:`sim.vehicle.server.Vehicle` (personality, commander, airframe, tunables,
        home, stats).
    """

    def __init__(self, vehicle) -> None:
        self.v = vehicle
        lat, lon, alt = vehicle.cfg.home
        self.lat0, self.lon0, self.alt0 = lat, lon, alt
        self._coslat = math.cos(math.radians(lat))
        self.uid = 0x5153_4700_0000_0000 | vehicle.cfg.sysid

    def build(self, name: str, s: Snapshot):
        return getattr(self, "_" + name.lower())(s)

    # -- streams ---------------------------------------------------------------
    def _attitude(self, s: Snapshot):
        r, p, y = s.euler()
        pr, qr, rr = s.rates()
        return _ENC.attitude_encode(s.time_boot_ms, r, p, y, pr, qr, rr)

    def _attitude_quaternion(self, s: Snapshot):
        q = s.quat()
        pr, qr, rr = s.rates()
        return _ENC.attitude_quaternion_encode(s.time_boot_ms, q[0], q[1], q[2], q[3], pr, qr, rr,
                                               [0.0, 0.0, 0.0, 0.0])

    def _local_position_ned(self, s: Snapshot):
        p, v = s.pos_ned(), s.vel_ned()
        return _ENC.local_position_ned_encode(s.time_boot_ms, p[0], p[1], p[2], v[0], v[1], v[2])

    def _odometry(self, s: Snapshot):
        p, vb = s.pos_ned(), s.vel_frd()
        pr, qr, rr = s.rates()
        return _ENC.odometry_encode(s.time_usec, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD,
                                    p[0], p[1], p[2], s.quat(), vb[0], vb[1], vb[2], pr, qr, rr,
                                    _NAN21, _NAN21, 0, M.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100)

    def _global_position_int(self, s: Snapshot):
        n, e, d = s.pos_ned()
        vn, ve, vd = s.vel_ned()
        lat, lon = self._lat_lon(n, e)
        yaw = s.euler()[2]
        hdg = int(round(math.degrees(yaw))) % 360 * 100
        return _ENC.global_position_int_encode(
            s.time_boot_ms, int(round(lat * 1e7)), int(round(lon * 1e7)),
            int(round((self.alt0 - d) * 1000)), int(round(-d * 1000)),
            _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), hdg)

    def _hil_state_quaternion(self, s: Snapshot):
        x = s.x  # the true state (the body rates are the truth's already)
        q = frames.quat_ned_frd_from_model(x[ITHETA], x[IPHI], x[IPSI]).tolist()
        pr, qr, rr = s.rates()
        n, e, d = frames.enu_to_ned(x[:3]).tolist()
        vn, ve, vd = s.vel_ned()
        lat, lon = self._lat_lon(n, e)
        return _ENC.hil_state_quaternion_encode(
            s.time_usec, q, pr, qr, rr, int(round(lat * 1e7)), int(round(lon * 1e7)),
            int(round((self.alt0 - d) * 1000)), _i16(vn * 100), _i16(ve * 100), _i16(vd * 100),
            0, 0, 0, 0, 0)

    def _lat_lon(self, n: float, e: float) -> tuple[float, float]:
        """Home plus a local NED offset (m) on the flat earth, degrees."""
        return (self.lat0 + math.degrees(n / R_EARTH),
                self.lon0 + math.degrees(e / (R_EARTH * self._coslat)))

    def _home_position(self, s: Snapshot):
        return _ENC.home_position_encode(int(round(self.lat0 * 1e7)), int(round(self.lon0 * 1e7)),
                                         int(round(self.alt0 * 1000)), 0.0, 0.0, 0.0,
                                         [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, s.time_usec)

    def _extended_sys_state(self, s: Snapshot):
        v = self.v
        if v.commander.land_detected(v.airframe.on_ground):  # the land detector, not the truth
            landed = M.MAV_LANDED_STATE_ON_GROUND
        elif v.commander.mode.behaviour == "land":
            landed = M.MAV_LANDED_STATE_LANDING
        else:
            landed = M.MAV_LANDED_STATE_IN_AIR
        return _ENC.extended_sys_state_encode(M.MAV_VTOL_STATE_MC, landed)

    def _sys_status(self, s: Snapshot):
        sensors = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                   | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                   | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                   | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS
                   | M.MAV_SYS_STATUS_SENSOR_BATTERY)
        errors = min(self.v.stats.rejected_total, 65535)
        # no geofence, but its health bit set: "healthy" (ground stations warn otherwise)
        health = sensors | M.MAV_SYS_STATUS_GEOFENCE
        return _ENC.sys_status_encode(sensors, sensors, health, 100, 16000, -1, 100, 0, errors,
                                      0, 0, 0, 0)

    def _attitude_target(self, s: Snapshot):
        v = self.v
        cmd = v.commander.command
        if cmd is None:
            q, rates, thrust, mask = [1.0, 0.0, 0.0, 0.0], (0.0, 0.0, 0.0), 0.0, 0
        else:
            q = frames.quat_ned_frd_from_model(cmd.theta, cmd.phi, cmd.psi).tolist()
            rates = tuple(float(r) for r in frames.body_rates_frd_from_model_euler_rates(
                cmd.theta, cmd.phi, cmd.psi, cmd.theta_dot, cmd.phi_dot, cmd.psi_dot))
            thrust = min(max(v.tunables.hover * cmd.u1 / v.params.g, 0.0), 1.0)
            tgt = v.commander.target
            mask = tgt.type_mask if tgt is not None and v.commander.mode.behaviour == "setpoint" else 0
        return _ENC.attitude_target_encode(s.time_boot_ms, mask, q, rates[0], rates[1], rates[2],
                                           thrust)

    # -- on demand -------------------------------------------------------------
    def heartbeat(self):
        v = self.v
        c = v.commander
        return _ENC.heartbeat_encode(M.MAV_TYPE_QUADROTOR, v.personality.autopilot,
                                     v.personality.base_mode(c.mode, c.armed),
                                     c.mode.custom_mode, c.system_status, 3)

    def autopilot_version(self):
        p = self.v.personality
        return _ENC.autopilot_version_encode(
            p.capabilities, p.flight_sw_version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
            0x1209, 0x5153, self.uid, [0] * 18)

    def message_interval(self, msg_id: int, interval_us: int):
        return _ENC.message_interval_encode(msg_id, interval_us)

    @staticmethod
    def statustext(severity: int, text: str, ident: int = 0, chunk: int = 0):
        return _ENC.statustext_encode(severity, text.encode("ascii", "replace")[:50], ident, chunk)

    @staticmethod
    def command_ack(command: int, result: int, target_system: int = 0, target_component: int = 0,
                    result_param2: int = 0):
        return _ENC.command_ack_encode(command, result, 0, int(result_param2), target_system,
                                       target_component)

    @staticmethod
    def param_value(name: str, value: float, ptype: int, count: int, index: int):
        return _ENC.param_value_encode(name.encode("ascii"), value, ptype, count, index)


def _i16(v: float) -> int:
    return max(-32768, min(32767, int(round(v))))
