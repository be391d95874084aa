"""mavbridge: fly the gain-scheduled core on a MAVLink vehicle (pymavlink for every byte).

Modules: :mod:`frames` (the one frame conversion), :mod:`setpoint` (u -> SET_ATTITUDE_TARGET),
:mod:`link` (connection, heartbeats, target lock, signing, tlog), :mod:`telemetry`
(messages -> measurements), :mod:`profiles` (PX4 / ArduPilot / none handshakes),
:mod:`failsafe`, :mod:`bridge` (the fixed-rate loop), :mod:`logs` and :mod:`replay`.

MAVLink 2 is selected here (pymavlink reads ``MAVLINK20`` when ``mavutil`` is first imported).
"""
import os

os.environ.setdefault("MAVLINK20", "1")
