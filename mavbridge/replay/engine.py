"""Offline replay: the core stepped over logged samples exactly as the bridge's loop would.

:class:`ReplayEngine` is pure (no I/O, no clock): samples in, control steps out. The bridge
can drive the same engine with the samples it receives, and ``gsq replay`` drives it with the
samples of a log (:mod:`mavbridge.logs`).

The timing rule
---------------
All times are integer microseconds on the log's clock.

1. **Grid.** The core steps at its fixed ``dt`` on the grid ``g_k = t_a + k dt``, k = 0, 1, ...
   anchored at ``t_a``: the first position sample's time, or ``anchor_us`` if given (then the
   newest position sample at or before ``t_a`` is the first step's, as when the bridge starts
   its controller at ``t_a`` from the latest sample; older ones are superseded, and those more
   than ``stale_timeout`` before ``t_a`` are dropped, counted "before the anchor"). The reference is evaluated at ``g_k - t_a`` (a CSV reference's t = 0 is the
   anchor); the default reference holds the first used sample's position and yaw.
2. **What a step sees.** The step at ``g_k`` sees every sample with ``t <= g_k``. If position
   samples arrived in ``(g_{k-1}, g_k]``, it corrects with the newest of them (earlier ones in
   the same period are *superseded*, counted), paired with the newest yaw at or before ``g_k``:
   ``y = (x, y, z, psi)``. Otherwise it predicts (``y = None``).
3. **Stale timeout.** If at ``g_k`` no position sample arrived for more than ``stale_timeout``
   (``g_k - t_last > stale_timeout``, the bridge's failsafe condition) the controller stops:
   no setpoints, a *gap* is counted, the controller is ``reset()``. The next position sample
   restarts it at the first grid instant at or after its arrival (the grid is not re-anchored);
   that step initialises the observer from the measurement.
4. **No yaw yet.** A position sample that would be used before any yaw arrived is dropped
   (counted); the controller waits for the next one.
5. **Refused step.** A step the core refuses (``ValueError``: a diverged estimate) is counted,
   the controller is reset and restarts with the next position sample, as after a gap.
6. **End.** Every grid instant before the last sample (of either stream) runs, and then the
   step that uses the last position sample, if it is still pending. (Yaw samples after the
   last position keep the clock going: the controller predicts until the stale timeout.)

Each step's setpoint is the bridge's mapping (:func:`mavbridge.setpoint.attitude_setpoint`)
computed for all steps at once by :func:`attitude_setpoints` (same formulas and frames
functions on arrays; equal to the per-step mapping to ~1e-16, tested).
"""
from __future__ import annotations

import math
from collections import Counter

import numpy as np

from gs_core.loop import ControlLoop, LoopBounds
from mavwire import frames

from ..setpoint import TYPE_MASK_ALL, TYPE_MASK_NO_RATES, SetpointMapping
from .setpoints import attitude_setpoints, euler_of
from .steps import Steps

__all__ = ["ReplayEngine", "replay"]


class _Buffer:
    __slots__ = ("t", "new", "idx", "meas", "mt", "ref", "u", "sector", "switches", "sigma", "xh")

    def __init__(self) -> None:
        for s in self.__slots__:
            setattr(self, s, [])


# --------------------------------------------------------------------------- engine
class ReplayEngine:
    """Step a :class:`gs_core.controller.Controller` over position and yaw samples by the
    timing rule of this module.

    Parameters
    ----------
    controller : Controller
        Output feedback; ``reset()`` is called now and after every gap.
    reference : None, "hold", array_like (4,) or (16,), or callable
        ``None``/``"hold"``: hold the first used sample's position and yaw; an array: a
        constant reference; a callable ``f(t) -> r`` with t in s since the anchor (e.g.
        ``CsvTrajectory(path).output``).
    stale_timeout : float
        Seconds without a position sample after which the controller stops (default 0.5,
        the bridge's ``stale_timeout``).
    mapping : SetpointMapping, optional
        Default: ``SetpointMapping(g=controller.params.g)``.
    anchor_us : int, optional
        Grid anchor; default the first position sample's time.

    Use :meth:`add_yaw` / :meth:`add_position` in time order and :meth:`finish` (push style,
    as the bridge receives messages), or :meth:`feed` with whole arrays.
    """

    def __init__(self, controller, reference=None, *, stale_timeout: float = 0.5,
                 mapping: SetpointMapping | None = None, anchor_us: int | None = None) -> None:
        if getattr(controller, "feedback", "output") != "output":
            raise ValueError("replay needs an output-feedback controller (position and yaw samples)")
        dt_us = round(controller.dt * 1e6)
        if dt_us <= 0 or abs(dt_us * 1e-6 - controller.dt) > 1e-12:
            raise ValueError(f"the table's dt ({controller.dt} s) must be a whole number of microseconds")
        if not (isinstance(stale_timeout, (int, float)) and math.isfinite(stale_timeout) and stale_timeout > 0):
            raise ValueError(f"stale timeout must be a finite number > 0 s, got {stale_timeout!r}")
        self.ctl = controller
        # the one control loop (gs_core.loop) steps the controller; the grid and the stale
        # timeout of this module (integer microseconds, rules above) decide when
        self.loop = ControlLoop(controller, LoopBounds(stale_timeout=math.inf))
        self.dt_us = int(dt_us)
        self.stale_us = int(round(stale_timeout * 1e6))
        self.mapping = mapping if mapping is not None else SetpointMapping(g=controller.params.g)
        self._hold = None
        self._ref_fn = None
        self._ref_const = None
        if reference is None or (isinstance(reference, str) and reference == "hold"):
            pass
        elif callable(reference):
            self._ref_fn = reference
        else:
            r = np.asarray(reference, dtype=float)
            if r.shape not in ((4,), (16,)) or not np.all(np.isfinite(r)):
                raise ValueError(f"reference must be finite with shape (4,) or (16,), got {r.shape}")
            self._ref_const = r
            self._const_row = self._row(r)
        self._hold_row = None
        self.anchor_us = anchor_us
        self._k = 0                # next grid index
        self._pending = None       # (index, t, [x, y, z]) not yet used
        self._t_last = None        # newest position sample time
        self._meas_pos = None      # newest position [x, y, z]
        self._yaw = None           # newest yaw
        self._t_yaw = None
        self._live = False
        self._gap_from = None      # newest position time when the controller went stale
        self._buf = _Buffer()
        #: counters (see :meth:`stats`)
        self.positions_in = 0
        self.yaws_in = 0
        self.used = 0
        self.superseded = 0
        self.dropped: Counter = Counter()
        self.gaps: list[tuple[int, int]] = []
        self.refused: Counter = Counter()
        self.max_yaw_age_us = 0
        self.stale_yaw_steps = 0
        self.steps = 0
        controller.reset()

    # -- inputs --------------------------------------------------------------------
    def add_yaw(self, t_us: int, psi: float) -> None:
        """A yaw sample (model psi, rad) at ``t_us``."""
        self.yaws_in += 1
        if not math.isfinite(psi):
            self.dropped["yaw: non-finite"] += 1
            return
        if self._t_yaw is not None and t_us <= self._t_yaw:
            self.dropped["yaw: not after the previous one"] += 1
            return
        if self.anchor_us is not None:
            self._advance(t_us)
        self._yaw = psi
        self._t_yaw = t_us

    def add_position(self, t_us: int, xyz) -> None:
        """A position sample (world ENU, m) at ``t_us``."""
        i = self.positions_in
        self.positions_in += 1
        x, y, z = xyz
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            self.dropped["position: non-finite"] += 1
            return
        if self._t_last is not None and t_us <= self._t_last:
            self.dropped["position: not after the previous one"] += 1
            return
        if self.anchor_us is None:
            self.anchor_us = t_us
            self._k = 0
        elif t_us < self.anchor_us - self.stale_us:
            self.dropped["position: before the anchor"] += 1
            return
        self._advance(t_us)
        if self._gap_from is not None:
            self.gaps.append((self._gap_from, t_us))
            self._gap_from = None
        if self._pending is not None:
            self.superseded += 1
        self._pending = (i, t_us, [x, y, z])
        self._t_last = t_us

    def feed(self, pos_t_us, pos, yaw_t_us, psi, *, position_index0: int | None = None) -> Steps:
        """Feed whole streams (each sorted by time), merged in time order (a yaw before a
        position at the same time), and return the steps they completed. May be called again
        with the streams' continuation; call :meth:`finish` at the end."""
        pt = np.asarray(pos_t_us, dtype=np.int64)
        yt = np.asarray(yaw_t_us, dtype=np.int64)
        pl = np.asarray(pos, dtype=float).reshape(-1, 3).tolist()
        yl = np.asarray(psi, dtype=float).reshape(-1).tolist()
        if position_index0 is not None:
            self.positions_in = position_index0
        # merge: yaw first at equal times (the step at g sees both anyway)
        order = np.argsort(np.concatenate([yt * 2, pt * 2 + 1]), kind="stable").tolist()
        ny = len(yl)
        ptl, ytl = pt.tolist(), yt.tolist()
        add_yaw, add_pos = self.add_yaw, self.add_position
        for j in order:
            if j < ny:
                add_yaw(ytl[j], yl[j])
            else:
                add_pos(ptl[j - ny], pl[j - ny])
        return self.take()

    def finish(self) -> Steps:
        """Run the step that uses the last pending position sample; return the remaining steps."""
        if self._pending is not None and self.anchor_us is not None:
            g = self.anchor_us + self._k * self.dt_us
            self._advance(g + 1)
        return self.take()

    # -- the loop ------------------------------------------------------------------
    def _advance(self, t_new: int) -> None:
        """Run every grid instant before ``t_new``."""
        a, dt, stale = self.anchor_us, self.dt_us, self.stale_us
        while True:
            g = a + self._k * dt
            if g >= t_new:
                return
            if self._pending is not None:
                self._step(g, self._pending)
                self._k += 1
                continue
            if self._live and g - self._t_last <= stale:
                self._step(g, None)
                self._k += 1
                continue
            if self._live:  # the bridge's failsafe: telemetry stale
                self._live = False
                self._gap_from = self._t_last
                self.loop.reset()
            # nothing to do until t_new: jump there (huge gaps cost nothing)
            self._k = max(self._k, -(-(t_new - a) // dt))
            return

    @staticmethod
    def _row(r) -> tuple:
        rl = r.tolist() if hasattr(r, "tolist") else list(r)
        return (rl[0], rl[1], rl[2], rl[3] if len(rl) == 4 else rl[5])

    def _step(self, g: int, sample) -> None:
        ctl = self.ctl
        if sample is not None:
            self._pending = None
            i, t_s, xyz = sample
            self._meas_pos = xyz
            if self._yaw is None:
                self.dropped["position: no yaw yet"] += 1
                return
            psi = self._yaw
            y = [xyz[0], xyz[1], xyz[2], psi]
            if self._hold is None and self._ref_fn is None and self._ref_const is None:
                self._hold = np.array(y)
                self._hold_row = self._row(self._hold)
            age = g - self._t_yaw
            if age > self.max_yaw_age_us:
                self.max_yaw_age_us = age
            if age > self.stale_us:
                self.stale_yaw_steps += 1
        else:
            y = None
            i = -1
        if not self._live and y is None:
            return
        if self._ref_fn is not None:
            r = self._ref_fn((g - self.anchor_us) * 1e-6)
            row = self._row(r)
        elif self._ref_const is not None:
            r, row = self._ref_const, self._const_row
        else:
            r, row = self._hold, self._hold_row
        loop = self.loop
        if y is not None:
            loop.offer(y, sample[1] * 1e-6)
        loop.next_t = g * 1e-6  # this module's grid (integer us) decides the slot and staleness
        tick = loop.tick(g * 1e-6, r)
        if tick.kind == "refused":
            self.refused[tick.reason.split(";")[0]] += 1
            self._live = False
            return
        if not tick.ok:  # "waiting": nothing to correct yet
            return
        u = tick.u
        if y is not None:
            self.used += 1
        self._live = True
        self.steps += 1
        b = self._buf
        b.t.append(g)
        b.new.append(y is not None)
        b.idx.append(i)
        mp = self._meas_pos
        b.meas.append((mp[0], mp[1], mp[2], self._yaw))
        b.mt.append(self._t_last if y is None else sample[1])
        b.ref.append(row)
        b.u.append(u)
        b.sector.append(ctl.sector)
        b.switches.append(ctl.switches)
        b.sigma.append(ctl.sigma)
        b.xh.append(ctl.x_hat)

    # -- outputs -------------------------------------------------------------------
    def take(self) -> Steps:
        """The steps run since the last call, with their setpoints."""
        b = self._buf
        n = len(b.t)
        mask = TYPE_MASK_ALL if self.mapping.send_rates else TYPE_MASK_NO_RATES
        if n == 0:
            return Steps.empty(mask)
        self._buf = _Buffer()
        u = np.array(b.u, dtype=float).reshape(n, 4)
        xh = np.array(b.xh, dtype=float).reshape(n, 12)
        q, rates, thrust, mask = attitude_setpoints(u, xh, self.mapping)
        return Steps(t_us=np.array(b.t, dtype=np.int64), new_meas=np.array(b.new, dtype=bool),
                     sample=np.array(b.idx, dtype=np.int64), meas=np.array(b.meas, dtype=float),
                     meas_t_us=np.array(b.mt, dtype=np.int64), ref=np.array(b.ref, dtype=float),
                     u=u, sector=np.array(b.sector, dtype=np.int64),
                     switches=np.array(b.switches, dtype=np.int64),
                     sigma=np.array(b.sigma, dtype=float).reshape(n, 4), x_hat=xh, q=q,
                     rates=rates, thrust=thrust, euler=euler_of(q), type_mask=mask)

    def stats(self) -> dict:
        """Counters of the replay so far (JSON-serialisable)."""
        gaps = [(b - a) * 1e-6 for a, b in self.gaps]
        open_gap = self._gap_from is not None
        return {
            "position_samples_in": self.positions_in, "yaw_samples_in": self.yaws_in,
            "samples_used": self.used, "samples_superseded": self.superseded,
            "samples_dropped": dict(sorted(self.dropped.items())),
            "steps": self.steps,
            "gaps": len(self.gaps), "gap_total_s": float(sum(gaps)),
            "gap_longest_s": float(max(gaps)) if gaps else 0.0,
            "stale_at_end": open_gap,
            "resets": len(self.gaps) + int(open_gap) + sum(self.refused.values()),
            "refused_steps": dict(sorted(self.refused.items())),
            "max_yaw_age_s": self.max_yaw_age_us * 1e-6,
            "steps_with_stale_yaw": self.stale_yaw_steps,
        }


def replay(controller, position, yaw, reference=None, *, stale_timeout: float = 0.5,
           mapping: SetpointMapping | None = None, anchor_us: int | None = None,
           progress=None, chunk: int = 20000, on_chunk=None) -> tuple[Steps, dict]:
    """Replay whole streams (``mavbridge.logs.PositionSamples`` / ``YawSamples`` or anything
    with ``t_us`` and ``pos`` / ``psi``). Returns (steps, stats); ``stats["anchor_us"]`` is
    the grid anchor.

    ``progress(n)`` is called with the number of position samples done after each chunk,
    ``on_chunk(steps, anchor_us)`` with the steps of each chunk as they complete (e.g. an
    :class:`OutputWriter`).
    """
    eng = ReplayEngine(controller, reference, stale_timeout=stale_timeout, mapping=mapping,
                       anchor_us=anchor_us)
    pt, pp = np.asarray(position.t_us, dtype=np.int64), np.asarray(position.pos, dtype=float)
    yt, yp = np.asarray(yaw.t_us, dtype=np.int64), np.asarray(yaw.psi, dtype=float)
    parts = []
    j0 = 0
    for i0 in range(0, len(pt), chunk):
        i1 = min(i0 + chunk, len(pt))
        # every yaw up to the chunk's last position (the rest comes with the next chunk)
        j1 = len(yt) if i1 == len(pt) else int(np.searchsorted(yt, pt[i1 - 1], side="right"))
        parts.append(eng.feed(pt[i0:i1], pp[i0:i1], yt[j0:j1], yp[j0:j1], position_index0=i0))
        j0 = j1
        if on_chunk is not None and len(parts[-1]):
            on_chunk(parts[-1], eng.anchor_us)
        if progress is not None:
            progress(i1)
    parts.append(eng.finish())
    if on_chunk is not None and len(parts[-1]):
        on_chunk(parts[-1], eng.anchor_us)
    stats = eng.stats()
    stats["anchor_us"] = eng.anchor_us
    return Steps.concat(parts, TYPE_MASK_ALL if eng.mapping.send_rates else TYPE_MASK_NO_RATES), stats
