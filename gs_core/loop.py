"""The one control loop around :meth:`gs_core.controller.Controller.step`.

Every user of the core (the bridge ``gsq fly``, the firmware loop ``gsq hil``, the offline
closed loop ``gsq simulate`` and the replay engine ``gsq replay``) runs the controller through a
:class:`ControlLoop`, so what happens when a sample is late, missing, refused or implausible is
decided here, once::

    offer(y, t)   a new measurement, timestamped on the loop's clock (s); kept until the next tick
    tick(t, r)    one control period at loop time t with reference r:

        no estimate yet and no sample        -> "waiting"  (nothing stepped)
        a sample pending                     -> "step"     Controller.step(y, r)
        no sample, the last one is recent    -> "predict"  Controller.step(None, r)
        no sample for more than stale_timeout-> "stale"    the controller is reset
        Controller.step raised ValueError    -> "refused"  the controller is reset
        the estimate leaves the bounds       -> "diverged" (tracking error, estimated tilt)

The controller's state is committed only by a step that succeeds (``Controller.step`` is
transactional: a refusal changes nothing, not even the schedule); "stale" and "refused" then
reset it, so the next sample initialises a fresh estimate rather than correcting a void one.
What a caller does next is its own business: the bridge hands the vehicle to the autopilot, the
replay waits for the next sample, the offline run stops.

Timing (:meth:`ControlLoop.due`, :meth:`ControlLoop.slot`): the core has a fixed dt and its
ticks sit on a fixed grid of nominal times (slots) one dt apart. The tick of a slot runs as soon
as a new sample is there and the time is within half a period before the slot (step on arrival:
the lowest latency from measurement to command), or, without a sample, once the time is
``grace`` periods past the slot (predict). The next slot is one dt after the one that ran, so
the ticks keep the core's rate on average whatever the sample rate; a caller more than
``max_lag`` periods behind its grid is resynchronised (counted ``"resync"``). The clock is the
caller's (vehicle time, monotonic time, log time, simulated time): the loop never reads a clock
itself. ``grace``: 0 when the clock is the vehicle's own timestamps (a later timestamp means the
slot's time has come), about 0.5 on a wall clock (a sample may arrive a little late).

Pure: no I/O, no clock, no randomness.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from .model import IPHI, ITHETA, IX, IY, IZ

__all__ = ["LoopBounds", "Tick", "ControlLoop", "TICK_KINDS"]

#: times closer than this are equal, s (slots accumulate dt in floating point)
_EPS = 1e-9
#: what a tick can be (module docstring)
TICK_KINDS = ("waiting", "step", "predict", "stale", "refused", "diverged")


@dataclass(frozen=True)
class LoopBounds:
    """When the loop stops trusting itself.

    Attributes
    ----------
    stale_timeout : float
        Seconds of loop time without a new sample after which the estimate is void ("stale").
    max_track_error : float
        Largest distance between the estimated position and the reference position, m
        ("diverged" beyond it); ``inf`` = unchecked.
    max_tilt : float
        Largest estimated tilt (angle between body z and world z, cos = cos(theta) cos(phi)),
        rad ("diverged" beyond it); ``inf`` = unchecked.
    """

    stale_timeout: float = 0.5
    max_track_error: float = math.inf
    max_tilt: float = math.inf

    def __post_init__(self) -> None:
        for name in ("stale_timeout", "max_track_error", "max_tilt"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v) or v <= 0:
                raise ValueError(f"loop bound {name} must be a number > 0 (inf = unchecked), "
                                 f"got {v!r}")
            object.__setattr__(self, name, float(v))


@dataclass(frozen=True)
class Tick:
    """What one control period did.

    Attributes
    ----------
    kind : str
        One of :data:`TICK_KINDS`.
    u : ndarray (4,) or None
        The command of a "step", "predict" or "diverged" tick (the step ran; for "diverged" the
        caller should not fly it), else None.
    y : ndarray or None
        The measurement the step used ("step"), else None.
    t_meas : float
        Loop time of that measurement (nan without one).
    reason : str
        Why a tick was "stale", "refused", "diverged" or "waiting" ("" otherwise).
    """

    kind: str
    u: np.ndarray | None = None
    y: np.ndarray | None = None
    t_meas: float = math.nan
    reason: str = ""

    @property
    def ok(self) -> bool:
        """The command may be flown ("step" or "predict")."""
        return self.kind in ("step", "predict")


class ControlLoop:
    """Decides predict / step / stale / refused / diverged around one controller.

    Parameters
    ----------
    controller : gs_core.Controller
    bounds : LoopBounds, optional

    Attributes
    ----------
    counts : collections.Counter
        Ticks by kind, plus ``"dropped: ..."`` for samples refused by :meth:`offer`.
    t_last : float
        Loop time of the newest sample offered (``-inf`` before the first).
    next_t : float
        Nominal time of the next tick (``nan`` before the first tick).
    """

    def __init__(self, controller, bounds: LoopBounds | None = None, *, grace: float = 0.5,
                 max_lag: float = 5.0) -> None:
        if not (0.0 <= grace < 1.0) or not max_lag > 1.0:
            raise ValueError(f"grace must be in [0, 1) and max_lag > 1 periods, got {grace!r}, {max_lag!r}")
        self.ctl = controller
        self.dt = float(controller.dt)
        self.grace = float(grace)
        self.max_lag = float(max_lag)
        self.bounds = LoopBounds() if bounds is None else bounds
        self.counts: Counter = Counter()
        self.reset()

    def reset(self, x_hat0: np.ndarray | None = None) -> None:
        """Reset the controller (optionally to the estimate ``x_hat0``), drop any pending sample
        and restart the tick schedule."""
        self.ctl.reset(x_hat0)
        self._pending: tuple[np.ndarray, float] | None = None
        self.t_last = -math.inf
        self.next_t = math.nan

    # -- inputs --------------------------------------------------------------------
    def offer(self, y, t: float) -> bool:
        """A new measurement ``y`` (the controller's shape: (4,) output or (12,) state, model
        frame) taken at loop time ``t`` (s). A sample not newer than the last one is dropped
        (counted) and ``False`` returned; a newer one replaces a pending one."""
        if not math.isfinite(t):
            self.counts["dropped: non-finite time"] += 1
            return False
        if t <= self.t_last:
            self.counts["dropped: not newer than the last sample"] += 1
            return False
        if self._pending is not None:
            self.counts["superseded"] += 1
        self._pending = (np.array(y, dtype=float), float(t))
        self.t_last = float(t)
        return True

    @property
    def pending(self) -> bool:
        """A sample waits for the next tick."""
        return self._pending is not None

    def due(self, now: float) -> bool:
        """Should the caller tick at loop time ``now``? (module docstring: a pending sample
        and at most half a period before the slot, or ``grace`` periods past it)."""
        nt = self.next_t
        if math.isnan(nt):
            return self._pending is not None
        if self._pending is not None and now >= nt - 0.5 * self.dt - _EPS:
            return True
        return now >= nt + self.grace * self.dt - _EPS

    def slot(self, now: float) -> float:
        """The nominal time of the tick that runs at ``now`` (the caller evaluates its
        reference there)."""
        nt = self.next_t
        if math.isnan(nt) or now - nt > self.max_lag * self.dt:
            return self._pending[1] if (math.isnan(nt) and self._pending is not None) else now
        return nt

    # -- the tick --------------------------------------------------------------------
    def tick(self, t: float, r) -> Tick:
        """Run one control period at loop time ``t`` (the slot :meth:`slot` gives for ``t``)
        with reference ``r`` ((4,) or (16,), :meth:`Controller.step`), evaluated at that slot."""
        ctl = self.ctl
        pending = self._pending
        slot = self.slot(t)
        if not math.isnan(self.next_t) and slot != self.next_t:
            self.counts["resync"] += 1
        if pending is None:
            if not ctl.initialised:
                return self._count(Tick("waiting", reason="no measurement yet"))
            age = slot - self.t_last
            if age > self.bounds.stale_timeout:
                self.reset()
                return self._count(Tick("stale", reason=f"no new measurement for {age:.3f} s "
                                                        f"(stale_timeout {self.bounds.stale_timeout:g} s)"))
            y, t_meas = None, math.nan
        else:
            y, t_meas = pending
        self._pending = None
        self.next_t = slot + self.dt
        try:
            u = ctl.step(y, r)
        except ValueError as e:
            self.reset()
            return self._count(Tick("refused", y=y, t_meas=t_meas, reason=str(e)))
        why = self._check(r)
        if why:
            return self._count(Tick("diverged", u=u, y=y, t_meas=t_meas, reason=why))
        return self._count(Tick("step" if y is not None else "predict", u=u, y=y, t_meas=t_meas))

    def _count(self, tick: Tick) -> Tick:
        self.counts[tick.kind] += 1
        return tick

    def _check(self, r) -> str:
        b = self.bounds
        x = self.ctl.x_hat
        if math.isfinite(b.max_track_error):
            rl = np.asarray(r, dtype=float)
            e = math.dist((x[IX], x[IY], x[IZ]), (rl[0], rl[1], rl[2]))
            if e > b.max_track_error:
                return (f"estimated tracking error {e:.2f} m beyond {b.max_track_error:g} m")
        if math.isfinite(b.max_tilt):
            c = math.cos(x[ITHETA]) * math.cos(x[IPHI])
            tilt = math.acos(max(-1.0, min(1.0, c)))
            if tilt > b.max_tilt:
                return (f"estimated tilt {math.degrees(tilt):.0f} deg beyond "
                        f"{math.degrees(b.max_tilt):.0f} deg")
        return ""
