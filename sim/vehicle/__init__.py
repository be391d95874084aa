"""The built-in simulated vehicle: a quadcopter that speaks MAVLink (``gsq vehicle``).

Modules, one job each:

- :mod:`~sim.vehicle.config`: :class:`VehicleConfig`, the ``[vehicle]`` TOML table.
- :mod:`~sim.vehicle.attitude`: the PD attitude loop with rate feed-forward.
- :mod:`~sim.vehicle.dynamics`: :class:`Airframe` = :class:`sim.plant.Plant` + attitude loop +
  motor limits and lag + ground.
- :mod:`~sim.vehicle.guidance`: hold / land / climb-rate outer loops.
- :mod:`~sim.vehicle.personality`: PX4 and ArduCopter wire identities and rules.
- :mod:`~sim.vehicle.commander`: arming, modes, setpoint freshness, failsafes.
- :mod:`~sim.vehicle.setpoints`: SET_ATTITUDE_TARGET checks and conversion (via frames).
- :mod:`~sim.vehicle.params_store`: live tunables and the parameter protocol.
- :mod:`~sim.vehicle.streams`: stream intervals (SET/GET_MESSAGE_INTERVAL).
- :mod:`~sim.vehicle.telemetry`: MAVLink messages from a state snapshot (via frames).
- :mod:`~sim.vehicle.faults`: seeded loss and latency.
- :mod:`~sim.vehicle.stats`: counters.
- :mod:`~sim.vehicle.link`: one endpoint: parse/classify, peers, send, tlog, signing.
- :mod:`~sim.vehicle.core`: :class:`Vehicle`, everything above without I/O.
- :mod:`~sim.vehicle.server`: :class:`VehicleServer`, the clock and the message handlers.

Only the pure parts are imported here; the server needs pymavlink.
"""
from .attitude import AttitudeCommand, AttitudeLoop
from .config import VehicleConfig, load_config
from .dynamics import Airframe

__all__ = ["AttitudeCommand", "AttitudeLoop", "Airframe", "VehicleConfig", "load_config"]
