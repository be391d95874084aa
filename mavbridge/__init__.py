"""mavbridge: fly the gain-scheduled core on a MAVLink vehicle (pymavlink for every byte).

Modules: :mod:`setpoint` (u -> SET_ATTITUDE_TARGET), :mod:`link` (connection, heartbeats,
target lock, signing, tlog), :mod:`telemetry` (messages -> measurements), :mod:`profiles`
(PX4 / ArduPilot / none handshakes), :mod:`handover`, :mod:`bridge` (the fixed-rate loop),
:mod:`logs` and :mod:`replay`. What it shares with the simulated vehicle (the frame
conversion, mode numbers, signing, tlog, CAN framing) lives in :mod:`mavwire`.

MAVLink 2 is selected by :mod:`mavwire` (imported here first, before any pymavlink import of
the bridge's modules).
"""
import mavwire  # noqa: F401  (selects MAVLink 2)
