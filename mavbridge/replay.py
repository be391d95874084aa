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
import struct
from collections import Counter
from dataclasses import dataclass, fields

import numpy as np

from gs_core.loop import ControlLoop, LoopBounds
from mavwire import frames

from .setpoint import TYPE_MASK_ALL, TYPE_MASK_NO_RATES, SetpointMapping

__all__ = ["ReplayEngine", "Steps", "attitude_setpoints", "compare_targets", "replay",
           "CSV_COLUMNS", "format_csv_rows", "encode_setpoints", "OutputWriter", "write_csv",
           "write_setpoint_tlog"]

_TS = struct.Struct(">Q")  # the tlog record stamp (mavwire.tlog)


# --------------------------------------------------------------------------- setpoints
def attitude_setpoints(u: np.ndarray, x_next: np.ndarray, mapping: SetpointMapping):
    """:func:`mavbridge.setpoint.attitude_setpoint` for N steps at once.

    Parameters
    ----------
    u : ndarray, (N, 4)
        The core's saturated inputs.
    x_next : ndarray, (N, 12)
        The observer's predictions for the next step (``Controller.x_hat`` after each step).
    mapping : SetpointMapping

    Returns
    -------
    q : ndarray, (N, 4)
        Unit quaternions [w, x, y, z] FRD -> NED.
    rates : ndarray, (N, 3)
        Body rates FRD, rad/s (zeros when ``mapping.send_rates`` is off).
    thrust : ndarray, (N,)
        Normalised thrust.
    type_mask : int
    """
    u = np.asarray(u, dtype=float).reshape(-1, 4)
    x = np.asarray(x_next, dtype=float).reshape(-1, 12)
    n = u.shape[0]
    mask = TYPE_MASK_ALL if mapping.send_rates else TYPE_MASK_NO_RATES
    if n == 0:
        return np.zeros((0, 4)), np.zeros((0, 3)), np.zeros(0), mask
    tilt = mapping.max_tilt
    theta = np.minimum(np.maximum(x[:, 3], -tilt), tilt)
    phi = np.minimum(np.maximum(x[:, 4], -tilt), tilt)
    psi = x[:, 5]
    q = np.asarray(frames.quat_ned_frd_from_model(theta, phi, psi), dtype=float).reshape(n, 4)
    if mapping.send_rates:
        p, qr, r = frames.body_rates_frd_from_model_euler_rates(theta, phi, psi, x[:, 9], x[:, 10], x[:, 11])
        m = mapping.max_rate
        rates = np.minimum(np.maximum(np.column_stack([p, qr, r]), -m), m)
    else:
        rates = np.zeros((n, 3))
    thrust = np.minimum(np.maximum(mapping.hover_thrust * u[:, 0] / mapping.g, mapping.thrust_min),
                        mapping.thrust_max)
    return q, rates, thrust, mask


def _euler_of(q: np.ndarray) -> np.ndarray:
    """MAVLink (roll, pitch, yaw) of quaternions (N, 4), as ``AttitudeSetpoint.euler``."""
    if q.shape[0] == 0:
        return np.zeros((0, 3))
    th, ph, ps = frames.model_euler_from_quat_ned_frd(q)
    r, p, y = frames.mavlink_euler_from_model(th, ph, ps)
    return np.column_stack([np.asarray(a, dtype=float).reshape(-1) for a in (r, p, y)])


# --------------------------------------------------------------------------- steps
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
                     rates=rates, thrust=thrust, euler=_euler_of(q), type_mask=mask)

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


# --------------------------------------------------------------------------- comparison
def compare_targets(steps: Steps, targets, max_age_us: int) -> tuple[np.ndarray, dict]:
    """Their attitude target at each step (the newest at or before it, if not older than
    ``max_age_us``) and the differences ours - theirs per axis.

    Returns
    -------
    theirs : ndarray, (N, 4)
        MAVLink roll, pitch, yaw (rad) and thrust; NaN where unknown.
    stats : dict
        Per axis (roll, pitch, yaw, thrust): ``n``, ``mean``, ``rms``, ``max_abs`` of
        ours - theirs (rad; yaw the shortest way; thrust normalised).
    """
    n = len(steps)
    theirs = np.full((n, 4), np.nan)
    if targets is None or len(targets) == 0 or n == 0:
        return theirs, {}
    j = np.searchsorted(targets.t_us, steps.t_us, side="right") - 1
    ok = j >= 0
    jj = np.maximum(j, 0)
    ok &= steps.t_us - targets.t_us[jj] <= max_age_us
    cols = (targets.roll, targets.pitch, targets.yaw, targets.thrust)
    for c, v in enumerate(cols):
        theirs[ok, c] = np.asarray(v, dtype=float)[jj[ok]]
    ours = np.column_stack([steps.euler, steps.thrust])
    out = {}
    for c, name in enumerate(("roll", "pitch", "yaw", "thrust")):
        m = np.isfinite(theirs[:, c])
        d = ours[m, c] - theirs[m, c]
        if name == "yaw" and d.size:
            d = np.asarray(frames.wrap_pi(d), dtype=float).reshape(-1)
        if d.size:
            out[name] = {"n": int(d.size), "mean": float(d.mean()), "rms": float(np.sqrt(np.mean(d * d))),
                         "max_abs": float(np.max(np.abs(d)))}
        else:
            out[name] = {"n": 0}
    return theirs, out


# --------------------------------------------------------------------------- files
#: CSV columns: the bridge's flight-log names (mavbridge.flightlog) where they exist
CSV_COLUMNS = tuple(["t", "t_log", "new_meas", "meas_x", "meas_y", "meas_z", "meas_psi", "meas_time",
                "ref_x", "ref_y", "ref_z", "ref_psi", "u1", "u2", "u3", "u4", "sector", "switches",
                "sigma_x", "sigma_y", "sigma_z", "sigma_psi"]
               + [f"xhat_{i}" for i in range(12)]
               + ["q_w", "q_x", "q_y", "q_z", "rate_p", "rate_q", "rate_r", "thrust", "type_mask",
                  "roll", "pitch", "yaw", "their_roll", "their_pitch", "their_yaw", "their_thrust"])


def format_csv_rows(steps: Steps, t0_us: int, anchor_us: int, theirs: np.ndarray | None = None) -> str:
    """The CSV rows (no header) of ``steps``, one line each, ending in a newline.

    Deterministic text: floats as ``repr`` (shortest round-trip), unknown values (no target
    of theirs) empty. ``t`` is seconds since ``anchor_us`` (the reference's time), ``t_log``
    and ``meas_time`` seconds since ``t0_us`` (the log's start).
    """
    n = len(steps)
    if n == 0:
        return ""
    if theirs is None:
        theirs = np.full((n, 4), np.nan)
    R = repr
    tm = str(int(steps.type_mask))
    cache: dict = {}  # repeated groups (the measurement between samples, a held reference)

    def group(vals) -> str:
        key = tuple(vals)
        g = cache.get(key)
        if g is None:
            if len(cache) > 4096:
                cache.clear()
            g = cache[key] = ",".join([R(v) if v == v else "" for v in vals])
        return g

    t = ((steps.t_us - anchor_us) * 1e-6).tolist()
    tl = ((steps.t_us - t0_us) * 1e-6).tolist()
    meas = np.column_stack([steps.meas, (steps.meas_t_us - t0_us) * 1e-6]).tolist()
    ints = np.column_stack([steps.sector, steps.switches]).tolist()
    nm = steps.new_meas.tolist()
    ref = steps.ref.tolist()
    u = steps.u.tolist()
    body = np.column_stack([steps.sigma, steps.x_hat, steps.q, steps.rates, steps.thrust]).tolist()
    eul = steps.euler.tolist()
    known = np.isfinite(theirs).any(axis=1).tolist()
    thl = theirs.tolist()
    lines = []
    app = lines.append
    for k in range(n):
        app(f"{R(t[k])},{R(tl[k])},{1 if nm[k] else 0},{group(meas[k])},{group(ref[k])},"
            f"{','.join(map(R, u[k]))},{ints[k][0]},{ints[k][1]},"
            f"{','.join(map(R, body[k]))},{tm},{','.join(map(R, eul[k]))},"
            f"{group(thl[k]) if known[k] else ',,,'}")
    app("")
    return "\n".join(lines)


def encode_setpoints(steps: Steps, k0: int = 0, *, epoch_offset_us: int = 0, boot_origin_us: int = 0,
                     target_system: int = 1, target_component: int = 1, source_system: int = 1,
                     source_component: int = 191) -> bytes:
    """tlog records (8-byte big-endian us stamp + packet, as :class:`mavwire.tlog.TlogWriter`)
    of SET_ATTITUDE_TARGET for ``steps`` (pymavlink, MAVLink 2). ``k0`` is the index of the
    first step (the packet sequence number is the step index mod 256).

    Stamps: ``t_us + epoch_offset_us``; ``time_boot_ms``: ``(t_us - boot_origin_us) // 1000``.
    Our ids default to the bridge's (system 1, MAV_COMP_ID_ONBOARD_COMPUTER 191).
    """
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    mav = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
    msg_t = mavlink.MAVLink_set_attitude_target_message
    pack_ts = _TS.pack
    tl = steps.t_us.tolist()
    ql = steps.q.tolist()
    rl = steps.rates.tolist()
    th = steps.thrust.tolist()
    mask = int(steps.type_mask)
    out = []
    for k in range(len(tl)):
        ms = max(0, (tl[k] - boot_origin_us) // 1000) & 0xFFFFFFFF
        msg = msg_t(ms, target_system, target_component, mask, ql[k], rl[k][0], rl[k][1], rl[k][2], th[k])
        mav.seq = (k0 + k) & 0xFF
        out.append(pack_ts(tl[k] + epoch_offset_us))
        out.append(bytes(msg.pack(mav)))
    return b"".join(out)


def _format_chunk(args) -> tuple[str, bytes]:
    steps, theirs, t0_us, anchor_us, k0, tlog_kw = args
    text = format_csv_rows(steps, t0_us, anchor_us, theirs)
    data = encode_setpoints(steps, k0, **tlog_kw) if tlog_kw is not None else b""
    return text, data


class OutputWriter:
    """Writes the replay's CSV (and optionally its SET_ATTITUDE_TARGET tlog) chunk by chunk.

    With ``parallel=True`` (and a fork-capable OS) the text and packets are formatted in one
    worker process while the caller goes on replaying; the files are the same bytes either
    way (same functions, written in order).

    Parameters
    ----------
    csv_path : path
    tlog_path : path, optional
    t0_us : int
        The log's start (``t_log`` and ``meas_time`` count from it).
    tlog : dict, optional
        Keyword arguments of :func:`encode_setpoints` (ids, stamps).
    parallel : bool
    """

    def __init__(self, csv_path, tlog_path=None, *, t0_us: int, tlog: dict | None = None,
                 parallel: bool = False) -> None:
        self._csv = open(csv_path, "w", encoding="ascii", newline="\n")
        self._csv.write(",".join(CSV_COLUMNS) + "\n")
        self._tlog = open(tlog_path, "wb") if tlog_path else None
        self._tlog_kw = (dict(tlog or {}) if tlog_path else None)
        self.t0_us = t0_us
        self.rows = 0
        self._pending: list = []
        self._pool = None
        if parallel:
            try:
                import multiprocessing
                from concurrent.futures import ProcessPoolExecutor

                ctx = multiprocessing.get_context("fork")
                self._pool = ProcessPoolExecutor(max_workers=1, mp_context=ctx)
            except (ImportError, ValueError, OSError):  # pragma: no cover - no fork: serial
                self._pool = None

    def add(self, steps: Steps, anchor_us: int, theirs: np.ndarray | None = None) -> None:
        job = (steps, theirs, self.t0_us, anchor_us, self.rows, self._tlog_kw)
        self.rows += len(steps)
        if self._pool is None:
            self._write(*_format_chunk(job))
            return
        self._pending.append(self._pool.submit(_format_chunk, job))
        while self._pending and (self._pending[0].done() or len(self._pending) > 3):
            self._write(*self._pending.pop(0).result())

    def _write(self, text: str, data: bytes) -> None:
        self._csv.write(text)
        if self._tlog is not None:
            self._tlog.write(data)

    def close(self) -> None:
        try:
            while self._pending:
                self._write(*self._pending.pop(0).result())
        finally:
            if self._pool is not None:
                self._pool.shutdown(wait=True, cancel_futures=True)
                self._pool = None
            self._csv.close()
            if self._tlog is not None:
                self._tlog.close()

    def __enter__(self) -> "OutputWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_csv(path, steps: Steps, t0_us: int, theirs: np.ndarray | None = None,
              anchor_us: int | None = None, chunk: int = 20000) -> None:
    """Write :data:`CSV_COLUMNS`, one row per step (see :func:`format_csv_rows`); ``anchor_us``
    defaults to the first step's time."""
    n = len(steps)
    anchor = anchor_us if anchor_us is not None else (int(steps.t_us[0]) if n else 0)
    with OutputWriter(path, t0_us=t0_us) as w:
        for i0 in range(0, n, chunk):
            sl = slice(i0, min(n, i0 + chunk))
            w.add(steps.select(sl), anchor, None if theirs is None else theirs[sl])


def write_setpoint_tlog(path, steps: Steps, **kw) -> int:
    """Write the steps' setpoints as SET_ATTITUDE_TARGET records (:func:`encode_setpoints`
    keywords); returns the record count."""
    with open(path, "wb") as fh:
        fh.write(encode_setpoints(steps, 0, **kw))
    return len(steps)
