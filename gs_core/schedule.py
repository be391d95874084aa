"""Gain schedulers: how the controller picks K and L from a table as the yaw evolves.

All schedulers share one interface (:class:`Scheduler`): ``update(psi)`` with the current
(unwrapped) yaw sets ``K``, ``L``, ``sector``, ``psi_star`` and counts ``switches``.
They are numpy-only and allocate nothing per step beyond what numpy's small-array
arithmetic needs.

=========  ====================================================================  ==============
name       rule                                                                  worst |psi-psi*|
=========  ====================================================================  ==============
fixed      one design at psi* = psi_fixed (thesis §5.1)                           unbounded
switch     re-linearise when |psi - psi*| > psi_tol, psi* = psi at the switch    psi_tol
           (thesis §5.2), taken from a fine table
sector     the sector design of (6.1): psi* = (k - 1/2) psi_tol, with a small   psi_tol / 2 + h
           hysteresis h against chattering at the boundaries
interp     linear interpolation between the two neighbouring sector centres      psi_tol / 2
           (§6.2), continuous in psi
exact      K(psi) = K(psi_f) T(psi - psi_f), L(psi) = T^-1 L(psi_f) T_y           0
           (docs/design.md §The yaw rotation T(psi); needs k1 == k2, wx == wy,
           x/y-symmetric noise)
=========  ====================================================================  ==============
"""
from __future__ import annotations

import math

import numpy as np

from .table import GainTable

__all__ = ["Scheduler", "FixedScheduler", "SwitchScheduler", "SectorScheduler",
           "InterpScheduler", "ExactScheduler", "OnlineSwitchScheduler", "make_scheduler", "TWO_PI"]

TWO_PI = 2.0 * math.pi


class Scheduler:
    """Base class: the active gains and what the schedule has done so far.

    Attributes
    ----------
    K : ndarray, shape (4, 12) or (4, 16)
        Active state-feedback gain ([K1 K2] for PI).
    L : ndarray, shape (12, 4)
        Active observer gain.
    sector : int
        Index of the active (or nearest) table entry.
    psi_star : float
        Linearisation yaw of the active design (unwrapped, rad); for the continuous
        schedulers the yaw the gains are evaluated at.
    switches : int
        Number of changes of ``sector`` after the first selection.
    """

    name = "base"
    #: largest |psi - psi*| the schedule allows, rad
    worst_deviation = math.inf

    def __init__(self, table: GainTable) -> None:
        self.table = table
        self.reset()

    def reset(self) -> None:
        self.K = self.table.K_fixed
        self.L = self.table.L_fixed
        self.sector = -1
        self.psi_star = float("nan")
        self.switches = 0

    def _select(self, k: int) -> None:
        if self.sector >= 0 and k != self.sector:
            self.switches += 1
        self.sector = k

    def update(self, psi: float) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def snapshot(self) -> dict:
        """The schedule's state, for :meth:`restore` (a refused controller step undoes its
        :meth:`update`, so a refusal changes nothing)."""
        return vars(self).copy()

    def restore(self, snap: dict) -> None:
        """Return to a :meth:`snapshot`."""
        self.__dict__.update(snap)


class _ContinuousScheduler(Scheduler):
    """A schedule whose gains are a function of the last yaw alone, evaluated into buffers
    that :meth:`update` overwrites: :meth:`restore` re-evaluates them at the restored yaw."""

    def restore(self, snap: dict) -> None:
        super().restore(snap)
        if self.sector >= 0:
            self.update(self.psi_star)


class FixedScheduler(Scheduler):
    """One design for all yaw angles (§5.1)."""

    name = "fixed"
    worst_deviation = math.inf

    def update(self, psi: float) -> None:
        self.sector = 0
        self.psi_star = float(self.table.meta.get("psi_fixed", 0.0))


class SectorScheduler(Scheduler):
    """The precomputed sector designs of (6.1), with a small hysteresis.

    (6.1) puts a sector boundary at psi = 0, the most common heading: with yaw noise a plain
    sector rule chatters there (measured: 115 switches on the constant-yaw circle, 305 with 2 cm /
    0.01 rad noise). The active sector is therefore kept until psi is more than ``hysteresis``
    (rad) beyond its boundary; the worst deviation grows to psi_tol / 2 + hysteresis.
    ``hysteresis=0`` is the thesis' rule exactly.
    """

    name = "sector"

    def __init__(self, table: GainTable, hysteresis: float | None = None) -> None:
        h = float(table.meta.get("schedule", {}).get("hysteresis", 0.0) if hysteresis is None else hysteresis)
        if not (math.isfinite(h) and 0.0 <= h < 0.5 * table.sector_width):
            raise ValueError(f"sector: hysteresis must be in [0, psi_tol / 2), got {h}")
        self.hysteresis = h
        self.worst_deviation = 0.5 * table.sector_width + h
        super().__init__(table)
        self._width = table.sector_width
        self._last = table.n_sectors - 1
        self._keep = 0.5 * table.sector_width + h

    def update(self, psi: float) -> None:
        if self.sector >= 0 and abs(psi - self.psi_star) <= self._keep:
            return  # still inside the active sector (plus the hysteresis band)
        k = min(int((psi % TWO_PI) // self._width), self._last)  # (6.1)
        t = self.table
        self._select(k)
        self.K = t.K[k]
        self.L = t.L[k]
        c = float(t.psi_star[k])
        self.psi_star = c + TWO_PI * round((psi - c) / TWO_PI)


class SwitchScheduler(Scheduler):
    """The thesis' rule of §5.2: switch when |psi - psi*| > psi_tol, re-linearising at the
    current yaw. The design at the current yaw is the entry of a fine table (its sector
    width is the resolution, e.g. 1 degree) whose centre is nearest to psi."""

    name = "switch"

    def __init__(self, table: GainTable, psi_tol: float | None = None) -> None:
        tol = float(table.meta["design"]["psi_tol"] if psi_tol is None else psi_tol)
        if not (math.isfinite(tol) and tol > 0):
            raise ValueError(f"switch: psi_tol must be > 0, got {tol}")
        if table.sector_width > tol:
            raise ValueError(
                f"switch: the table's resolution ({table.sector_width:.4g} rad) is coarser than "
                f"psi_tol ({tol:.4g} rad); build a fine table (schedule.switch_resolution)")
        self.psi_tol = tol
        self.worst_deviation = tol + 0.5 * table.sector_width
        super().__init__(table)

    def update(self, psi: float) -> None:
        if self.sector >= 0 and abs(psi - self.psi_star) <= self.psi_tol:
            return
        t = self.table
        k = t.sector_of(psi)
        if self.sector >= 0:
            self.switches += 1  # a re-linearisation, even if it lands on the same grid entry
        self.sector = k
        self.K = t.K[k]
        self.L = t.L[k]
        c = float(t.psi_star[k])
        self.psi_star = c + TWO_PI * round((psi - c) / TWO_PI)


class InterpScheduler(_ContinuousScheduler):
    """Linear interpolation of K and L between neighbouring sector centres (§6.2)."""

    name = "interp"

    def __init__(self, table: GainTable) -> None:
        self.worst_deviation = 0.5 * table.sector_width
        self._K = np.empty(table.K.shape[1:])
        self._L = np.empty(table.L.shape[1:])
        super().__init__(table)

    def update(self, psi: float) -> None:
        t = self.table
        n = t.n_sectors
        s = (psi % TWO_PI) / t.sector_width - 0.5
        i0 = math.floor(s)
        a = s - i0
        i, j = i0 % n, (i0 + 1) % n
        np.multiply(t.K[i], 1.0 - a, out=self._K)
        self._K += a * t.K[j]
        np.multiply(t.L[i], 1.0 - a, out=self._L)
        self._L += a * t.L[j]
        self.K, self.L = self._K, self._L
        self.sector = i if a < 0.5 else j  # nearest design, for display; gains never jump
        self.psi_star = psi


class ExactScheduler(_ContinuousScheduler):
    """The exact continuous schedule K(psi) = K(psi_f) T(psi - psi_f).

    See docs/design.md §The yaw rotation T(psi).

    T rotates the horizontal position, velocity (and integrator) errors into the frame of
    the design yaw; the observer gain transforms as L(psi) = T^-1 L(psi_f) T_y where T_y
    rotates the (x, y) outputs. Both are trigonometric polynomials in d = psi - psi_f (degree 1
    for K, 2 for L), so the coefficient matrices are computed once and a step costs a few
    multiply-adds.
    """

    name = "exact"
    worst_deviation = 0.0

    #: column pairs of K that T mixes (position, velocity, integrator of x/y)
    _PAIRS = ((0, 1), (6, 7), (12, 13))

    def __init__(self, table: GainTable) -> None:
        sym = table.meta.get("yaw_symmetric")
        if not sym:
            raise ValueError(
                "exact scheduler: the table's design is not yaw-symmetric (needs k1 == k2, wx == wy "
                "and x/y-symmetric observer noise); use 'interp' or 'sector'")
        self._psi_f = float(table.meta.get("psi_fixed", 0.0))
        K0, L0 = table.K_fixed, table.L_fixed
        pairs = [p for p in self._PAIRS if p[1] < K0.shape[1]]
        # K(d) = Kc + cos d Ka + sin d Kb: columns (i, j) of K0 @ T(d) are
        # (c K0_i - s K0_j, s K0_i + c K0_j)
        self._Kc, self._Ka, self._Kb = K0.copy(), np.zeros_like(K0), np.zeros_like(K0)
        for i, j in pairs:
            self._Kc[:, [i, j]] = 0.0
            self._Ka[:, i], self._Ka[:, j] = K0[:, i], K0[:, j]
            self._Kb[:, i], self._Kb[:, j] = -K0[:, j], K0[:, i]
        # L(d) = T(d)^-1 L0 T_y(d): fit the five coefficients of the degree-2 trig polynomial
        ds = np.linspace(0.0, 2.0 * math.pi, 5, endpoint=False)
        basis = np.array([[1.0, math.cos(d), math.sin(d), math.cos(2 * d), math.sin(2 * d)] for d in ds])
        samples = np.array([self._rotate_L(L0, d).ravel() for d in ds])
        coef = np.linalg.solve(basis, samples)
        self._Lcoef = [c.reshape(L0.shape) for c in coef]
        self._K = np.array(K0)
        self._L = np.array(L0)
        super().__init__(table)

    @staticmethod
    def _rotate_L(L0: np.ndarray, d: float) -> np.ndarray:
        """T(d)^-1 L0 T_y(d), directly (rows (0,1), (6,7) by +d; columns (0,1) by -d)."""
        c, s = math.cos(d), math.sin(d)
        M = L0.copy()
        M[:, 0], M[:, 1] = c * L0[:, 0] - s * L0[:, 1], s * L0[:, 0] + c * L0[:, 1]
        L = M.copy()
        for i, j in ((0, 1), (6, 7)):
            L[i], L[j] = c * M[i] - s * M[j], s * M[i] + c * M[j]
        return L

    def update(self, psi: float) -> None:
        d = psi - self._psi_f
        c, s = math.cos(d), math.sin(d)
        K, L = self._K, self._L
        np.multiply(self._Ka, c, out=K)
        K += self._Kc
        K += s * self._Kb
        L0, L1, L2, L3, L4 = self._Lcoef
        np.multiply(L1, c, out=L)
        L += L0
        L += s * L2
        L += math.cos(2 * d) * L3
        L += math.sin(2 * d) * L4
        self.K, self.L = K, L
        self.sector = self.table.sector_of(psi)  # for display; the schedule is continuous
        self.psi_star = psi


class OnlineSwitchScheduler(Scheduler):
    """The thesis' switching rule exactly as it ran: at every switch, solve the Riccati
    equation at the current yaw (``switch`` with ``online``). For comparison and benchmarks;
    it needs scipy/python-control at run time (the design module, imported on first use, so
    this module stays numpy-only for the other schedulers)."""

    name = "switch-online"

    def __init__(self, table: GainTable, psi_tol: float | None = None) -> None:
        self.cfg = table.config
        self.psi_tol = float(self.cfg.design.psi_tol if psi_tol is None else psi_tol)
        self.worst_deviation = self.psi_tol
        super().__init__(table)

    def update(self, psi: float) -> None:
        if self.sector >= 0 and abs(psi - self.psi_star) <= self.psi_tol:
            return
        if self.sector >= 0:
            self.switches += 1
        from .design import design_point  # offline design: scipy, python-control

        pd = design_point(psi, self.cfg)
        self.K, self.L = pd.K, pd.L
        self.sector = self.table.sector_of(psi)
        self.psi_star = float(psi)


_SCHEDULERS = {c.name: c for c in (FixedScheduler, SwitchScheduler, SectorScheduler,
                                   InterpScheduler, ExactScheduler)}


def make_scheduler(name: str, table: GainTable, **kw) -> Scheduler:
    """Build a scheduler by name (``fixed|switch|sector|interp|exact``)."""
    try:
        cls = _SCHEDULERS[name]
    except KeyError:
        raise ValueError(f"unknown scheduler {name!r}; choose one of {sorted(_SCHEDULERS)}") from None
    return cls(table, **kw)
