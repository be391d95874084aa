"""The vehicle's motor-command input (HIL, issue 7): DroneCAN RawCommand frames -> rotor forces
-> u, with a command timeout (the ESC failsafe).

In this mode (``gsq vehicle --motor-input CANSPEC``) the vehicle has no attitude loop of its own:
the firmware (``gsq hil``) mixes its u into four rotor commands and sends them on the CAN bus;
the vehicle turns the normalised commands back into forces with the same force model
(:meth:`gs_core.mixer.Mixer.force_of_throttle`) and the forces into u by (4.3)
(:meth:`gs_core.mixer.Mixer.u_of`). The airframe's first-order motor lag
(``motor_tau``) acts on that u, which is the same as a lag on each rotor force, because (4.3)
is linear.

Failsafe: when no valid command has arrived for ``timeout`` (0.1 s) the motors stop (u = 0),
as a DroneCAN ESC does when its command stream stops. The vehicle reports itself armed while
commands are fresh and not all zero.

Pure apart from the frames it is fed: times are passed in (simulated seconds), no clock.
"""
from __future__ import annotations

import math

from gs_core.mixer import Mixer
from gs_core.params import Params

__all__ = ["DirectInput", "MotorInput", "hil_mixer"]


def hil_mixer(params: Params, f_max: float | None = None, thrust_model: float = 1.0) -> Mixer:
    """The mixer both ends of the HIL loop use: per-rotor ``f_max`` (default m g, a
    thrust-to-weight ratio of 4) and the force model ``thrust_model`` (PX4's THR_MDL_FAC)."""
    fm = params.m * params.g if f_max is None else float(f_max)
    return Mixer(params, f_max=fm, thrust_model=thrust_model)


class DirectInput:
    """An "attitude loop" that passes u straight through: the airframe's loop in motor-input
    mode (:class:`sim.vehicle.dynamics.Airframe` calls ``loop(cmd, angles..., rates...)``;
    here ``cmd`` is u itself, (u1, u2, u3, u4))."""

    def __call__(self, cmd, *state):
        return cmd


class MotorInput:
    """The last motor command, as u, with its age (module docstring).

    Parameters
    ----------
    mixer : Mixer
        The force model and geometry the firmware mixes with (same ``f_full``/``thrust_model``).
    timeout : float
        Motors stop when the newest command is older than this, s.
    """

    def __init__(self, mixer: Mixer, timeout: float = 0.1) -> None:
        if not (math.isfinite(timeout) and timeout > 0):
            raise ValueError(f"motor timeout must be > 0, got {timeout!r}")
        self.mixer = mixer
        self.timeout = float(timeout)
        self.throttles: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
        self.forces: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
        self.u: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.t_last = -math.inf
        self.received = 0
        self.timeouts = 0
        self._was_active = False

    def accept(self, throttles, t: float) -> None:
        """A command (normalised throttles, ESC order = rotors 1..4) arrived at time ``t``."""
        c = tuple(float(v) for v in throttles)
        if len(c) < 4:
            raise ValueError(f"need 4 motor commands, got {len(c)}")
        c = c[:4]
        F = self.mixer.force_of_throttle(c)
        self.throttles = c
        self.forces = tuple(float(f) for f in F)
        self.u = tuple(float(v) for v in self.mixer.u_of(F))
        self.t_last = float(t)
        self.received += 1

    def fresh(self, t: float) -> bool:
        return t - self.t_last <= self.timeout

    def active(self, t: float) -> bool:
        """Fresh and not all zero: the motors turn (the vehicle reports itself armed)."""
        return self.fresh(t) and any(v > 0.0 for v in self.throttles)

    def command(self, t: float):
        """u to apply at time ``t``: the last command's, or None (motors off) when stale."""
        if self.fresh(t):
            self._was_active = True
            return self.u
        if self._was_active:
            self._was_active = False
            self.timeouts += 1
        return None
