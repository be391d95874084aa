"""Flight logs -> position and yaw sample streams (model frame) for replay.

One module per job: :mod:`.read` (:func:`read_log`, the format), :mod:`.tlog_scan` (the tlog
record scanner), :mod:`.tlog`, :mod:`.dataflash`, :mod:`.ulog` (the readers), :mod:`.records`
(what they return, named records), :mod:`.samples` (validation and stream conversions),
:mod:`.geodesy` (positions from a global fix), :mod:`.targets` (the autopilot's own position
target and flight state), :mod:`.quiet` (silencing third-party readers).

Three formats, detected from their first bytes (the file name's extension is only a fallback):

=========  ===========================  ========================================================
format     reader                       what is used
=========  ===========================  ========================================================
tlog       pymavlink (MAVLink decode)   position: LOCAL_POSITION_NED x, y, z (m, NED), else
           (``.tlog``: QGC, MAVProxy,   ODOMETRY x, y, z (frame_id LOCAL_NED or LOCAL_FRD) with
           ``gsq vehicle``, the         yaw from its q, else GLOBAL_POSITION_INT lat, lon (degE7)
           bridge)                      against the first fix and relative_alt (mm) as z;
                                        yaw: ATTITUDE.yaw (rad, NED); their targets:
                                        ATTITUDE_TARGET q, thrust (unless type_mask ignores them),
                                        else the SET_ATTITUDE_TARGET sent to the vehicle
dataflash  pymavlink DFReader           position: XKF1 PN, PE, PD (m, NED; lowest core C), else
           (ArduPilot ``.bin``)         NKF1 PN, PE, PD, else POS Lat, Lng (deg) against the
                                        first fix and RelHomeAlt (m) as z; yaw: ATT.Yaw (deg);
                                        their targets: ATT.DesRoll, DesPitch, DesYaw (deg), and
                                        CTUN.ThO (throttle out, 0..1) as their thrust
ulog       pyulog                       position: vehicle_local_position x, y, z (m, NED);
           (PX4 ``.ulg``)               xy_valid / z_valid = 0 kept as sample flags; yaw:
                                        vehicle_attitude q (FRD -> NED); their targets:
                                        vehicle_attitude_setpoint q_d and thrust (older logs) or
                                        -thrust_body[2] (newer)
=========  ===========================  ========================================================

Each reader also collects the autopilot's own position target and the flight state
(``LogData.position_targets``, ``LogData.flight_state``; see :mod:`mavbridge.logs.targets`).

Every frame conversion goes through :mod:`mavwire.frames` (NED -> ENU positions, MAVLink
Euler angles or quaternions -> the model yaw psi = pi/2 - yaw).

Time
----
All times are integer microseconds on one clock per log (``LogData.time_base``):

- tlog, ``time_base="record"``: the tlog record stamp, us since the Unix epoch: when
  the recorder received the packet, i.e. what a bridge on that link saw;
- tlog, ``time_base="vehicle"``: the messages' own ``time_boot_ms`` (``time_usec`` for
  ODOMETRY), the vehicle's clock (what the bridge's ``event`` timing steps on); what carries no
  time of the vehicle's (sent SET_ATTITUDE_TARGET, HEARTBEAT, position targets) at its record
  time mapped onto the vehicle's clock (:func:`mavbridge.logs.tlog.vehicle_clock`);
- tlog, ``time_base="auto"`` (default): ``"vehicle"`` when the vehicle's clock ran more than
  10 % faster or slower than the record clock (ArduCopter SITL with ``--speedup 5``: on record
  time every velocity would come out 5 times too large), else ``"record"``;
- .bin: ``TimeUS``; .ulg: ``timestamp`` (both us since boot).

``LogData.t0_us`` is the first record's time; ``t - t0_us`` is "seconds since log start".

Rejections
----------
Each stream (position, yaw, target) must be finite and move strictly forward in time; samples
that do not are dropped and counted by stream and reason in ``LogData.rejected``: non-finite
field, duplicate timestamp, non-monotonic timestamp (the earlier sample wins), duplicate
message (same ``time_boot_ms`` again, record time base), another system id (a tlog's vehicle
is the first non-GCS HEARTBEAT's system, else the first position message's; ``sysid=``
overrides), no GPS fix, non-unit quaternion, unsupported ODOMETRY frame. File damage is counted
under ``"file"``: corrupted records (bad CRC or lost framing; the reader skips to the next record
whose CRC checks), bytes skipped, a truncated last record, record stamps that jump by more than
a day (pymavlink's own plausibility rule).

A log with nothing usable raises ``ValueError`` naming what is missing; no other exception
escapes :func:`read_log` for a bad file.

Global positions (logs without a local position)
------------------------------------------------
north = (lat - lat0) M(lat0), east = (lon - lon0) N(lat0) cos((lat + lat0) / 2), with the WGS-84
meridional and prime-vertical radii at the first fix: the equirectangular approximation
ArduPilot uses for its own local offsets. Against an exact tangent-plane ENU the horizontal
error is about d^2 tan(lat) / (2 R): 1 mm at 100 m, 9 cm at 1 km, 2 m at 5 km at 47 deg latitude
(degE7 resolution adds 1.1 cm). z is the height above home (relative_alt / RelHomeAlt), not
the tangent plane (which falls away by d^2 / 2R, 8 cm at 1 km). ``LogData.position_source`` says
which source was used, and ``notes`` repeats it.
"""
from __future__ import annotations

from .geodesy import geodetic_to_local_enu
from .read import detect_format, read_log
from .records import (FLAG_GLOBAL, FLAG_XY_INVALID, FLAG_Z_INVALID, POSITION_SOURCES,
                      TARGET_SOURCES, TIME_BASES, AttitudeSamples, LogData, Measurement,
                      PositionSamples, Targets, YawSamples)

__all__ = ["AttitudeSamples", "read_log", "LogData", "PositionSamples", "YawSamples", "Targets",
           "Measurement", "detect_format", "geodetic_to_local_enu", "FLAG_GLOBAL",
           "FLAG_XY_INVALID", "FLAG_Z_INVALID", "POSITION_SOURCES", "TIME_BASES", "TARGET_SOURCES"]
