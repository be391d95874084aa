"""Fault injection on the link, seeded: packet loss in either direction and added latency of
outgoing packets. (Measurement noise and wind act on the plant: :mod:`sim.vehicle.dynamics`.)

Each direction has its own generator, derived from the one seed, so changing the loss in one
direction does not change which packets are lost in the other. Loss is decided per incoming
datagram (or read chunk on stream links) and per outgoing packet. Latency holds every outgoing
packet for ``latency`` wall-clock seconds (order preserved); in lockstep it delays the tick
too, so a lockstep client simply waits longer.
"""
from __future__ import annotations

import random

__all__ = ["Faults"]


class Faults:
    """Seeded loss and latency (module docstring)."""

    def __init__(self, *, loss_in: float = 0.0, loss_out: float = 0.0, latency: float = 0.0,
                 seed: int = 0) -> None:
        for name, p in (("loss_in", loss_in), ("loss_out", loss_out)):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {p!r}")
        if not latency >= 0.0:
            raise ValueError(f"latency must be >= 0, got {latency!r}")
        self.loss_in = float(loss_in)
        self.loss_out = float(loss_out)
        self.latency = float(latency)
        self._rin = random.Random(f"gsq-vehicle-in-{seed}")
        self._rout = random.Random(f"gsq-vehicle-out-{seed}")

    def drop_in(self) -> bool:
        return self.loss_in > 0.0 and self._rin.random() < self.loss_in

    def drop_out(self) -> bool:
        return self.loss_out > 0.0 and self._rout.random() < self.loss_out
