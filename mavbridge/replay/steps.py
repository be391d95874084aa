"""The control steps of a replay (:class:`Steps`, one row per step, named columns)."""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..setpoint import TYPE_MASK_ALL

__all__ = ["Steps"]


@dataclass
class Steps:
    """The control steps of a replay (one row per step), model frame unless named otherwise.

    Attributes
    ----------
    t_us : int64 (N,)       grid instant on the log's clock
    new_meas : bool (N,)    the step corrected with a new position sample
    sample : int64 (N,)     index of that position sample in the stream (-1: predicted)
    meas : (N, 4)           newest measurement (x, y, z, psi) at the step (the one used when new_meas)
    meas_t_us : int64 (N,)  time of the newest position sample
    ref : (N, 4)            reference (x, y, z, psi)
    u : (N, 4)              the core's saturated input
    sector, switches : int64 (N,)
    sigma : (N, 4)          integrator after the step
    x_hat : (N, 12)         the observer's prediction for the next step
    q : (N, 4)              setpoint quaternion FRD -> NED
    rates : (N, 3)          setpoint body rates FRD, rad/s
    thrust : (N,)           setpoint thrust 0..1
    euler : (N, 3)          MAVLink roll, pitch, yaw of q (rad)
    type_mask : int
    """

    t_us: np.ndarray
    new_meas: np.ndarray
    sample: np.ndarray
    meas: np.ndarray
    meas_t_us: np.ndarray
    ref: np.ndarray
    u: np.ndarray
    sector: np.ndarray
    switches: np.ndarray
    sigma: np.ndarray
    x_hat: np.ndarray
    q: np.ndarray
    rates: np.ndarray
    thrust: np.ndarray
    euler: np.ndarray
    type_mask: int = TYPE_MASK_ALL

    def __len__(self) -> int:
        return int(self.t_us.shape[0])

    @classmethod
    def concat(cls, parts: list["Steps"], type_mask: int = TYPE_MASK_ALL) -> "Steps":
        parts = [p for p in parts if len(p)]
        if not parts:
            return cls.empty(type_mask)
        kw = {f.name: np.concatenate([getattr(p, f.name) for p in parts])
              for f in fields(cls) if f.name != "type_mask"}
        return cls(**kw, type_mask=parts[0].type_mask)

    def select(self, index) -> "Steps":
        """The steps at ``index`` (a slice or an index array)."""
        kw = {f.name: getattr(self, f.name)[index] for f in fields(self) if f.name != "type_mask"}
        return Steps(**kw, type_mask=self.type_mask)

    @classmethod
    def empty(cls, type_mask: int = TYPE_MASK_ALL) -> "Steps":
        z = np.zeros
        return cls(z(0, np.int64), z(0, bool), z(0, np.int64), z((0, 4)), z(0, np.int64), z((0, 4)),
                   z((0, 4)), z(0, np.int64), z(0, np.int64), z((0, 4)), z((0, 12)), z((0, 4)),
                   z((0, 3)), z(0), z((0, 3)), type_mask)
