"""mavwire: what both ends of the MAVLink wire share, the bridge and the simulated vehicle.

Modules, one job each:

- :mod:`~mavwire.frames`: the one frame conversion, MAVLink NED/FRD <-> the model's ENU/FLU.
- :mod:`~mavwire.modes`: the autopilots' mode numbers (PX4 custom_mode, ArduCopter modes) and
  the HEARTBEAT types that are no vehicle.
- :mod:`~mavwire.signing`: MAVLink 2 signing keys and set-up, with the timestamp guard.
- :mod:`~mavwire.tlog`: the ``.tlog`` writer.
- :mod:`~mavwire.parser`: :func:`~mavwire.parser.reset_parser`, a datagram link's parser reset.
- :mod:`~mavwire.can_bus`: CAN buses and the DroneCAN framing of motor commands (HIL).

``mavbridge`` and ``sim`` both depend on this package and never on each other; it depends
on :mod:`gs_core.angles` only (the project's one angle wrap), so that a convention error
cannot hide in code that only one end uses. Its conventions are checked against MAVLink's
and the autopilots' own definitions by known-value tests (``tests/mavwire``,
``tests/sim/vehicle/test_conventions.py``), not against its own functions.

MAVLink 2 is selected here, once, whatever was imported before. pymavlink's ``mavutil`` reads
``MAVLINK20`` when it is first imported (``set_dialect`` at import, ``pymavlink/mavutil.py``)
and picks the ``dialects.v10`` modules when it is unset. Importing ``sim.vehicle.link``
(which imports ``mavutil`` before its project imports) or ``dronecan`` (whose MAVLink CAN
driver imports ``mavutil``) before this package used to leave ``mavutil.mavlink`` at MAVLink 1,
so connections opened without a dialect, and ``MAVLink`` objects made from
``mavutil.mavlink``, framed MAVLink 1 (magic 0xFE). Importing this package therefore sets
``MAVLINK20`` and, when ``mavutil`` is already loaded with a MAVLink 1 dialect, selects that
dialect again under MAVLink 2. It does not import pymavlink itself (``frames`` needs numpy
only). Checked in fresh processes, byte 0 on the wire: ``tests/mavwire/test_mavlink2.py``.
"""
import os
import sys

__all__ = ["select_mavlink2"]


def select_mavlink2() -> None:
    """Make pymavlink frame MAVLink 2, whether or not ``mavutil`` is already imported."""
    os.environ["MAVLINK20"] = "1"
    mavutil = sys.modules.get("pymavlink.mavutil")
    if mavutil is not None and getattr(mavutil.mavlink, "WIRE_PROTOCOL_VERSION", "2.0") != "2.0":
        mavutil.set_dialect(mavutil.current_dialect)


select_mavlink2()
