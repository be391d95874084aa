"""The C step behind the :class:`gs_core.controller.Controller` interface: :class:`CController`.

The same configuration, validation and start-up checks as the numpy core (it *is* a
``Controller``: the constructor is the core's), with the step, the reset and the state held in
the compiled C step (``gs_cstep/c/gs_step.c``, the source ``gsq export`` ships). The table is
passed to it as data: the K, L, psi* arrays of every sector and the metadata, in a
``gs_table_t`` built here from the :class:`gs_core.table.GainTable`. :func:`table_fields`
computes that struct's values, for this backend and for ``gsq export``, whose gs_table.h
initialises the same struct with the same numbers (thesis and profile tables alike).

What the C step supports (:func:`unsupported` tells why not otherwise): the thesis model (4.4)
and the profile model of a vehicle-profile table, its quadratic drag included (its state predictor over a transport delay of
at most ``GS_MAX_DELAY`` steps, the attitude measurement, preview), output or state feedback,
the ``sector`` or ``fixed`` scheduler, P or PI, the full reference (16,), the box limits and
the tilt limit. The ``switch``, ``interp`` and ``exact`` schedulers run on the numpy core only.

State read back from C (``x_hat``, ``sigma``, ``u``, ``saturated``, ``sector``, ``psi_star``,
``switches``, ``initialised``, ``steps``, ``measurements``) has the core's types and shapes;
arrays are new copies, as the core's are new arrays after every step.
"""
from __future__ import annotations

import math

import numpy as np

from gs_core.controller import Controller
from gs_core.schedule import FixedScheduler, Scheduler, SectorScheduler

_F64 = np.dtype(np.float64)  # a builtin dtype is one object: "is" compares it
_R_SHAPES = ((4,), (16,))     # r: (x, y, z, psi) or the full reference

__all__ = ["CController", "unsupported", "table_fields", "SUPPORTED_SCHEDULERS", "TABLE_FIELDS",
           "ARRAY_FIELDS", "ENUM_FIELDS", "MAX_DELAY"]

#: schedulers the C step implements
SUPPORTED_SCHEDULERS = ("sector", "fixed")
#: the C step's GS_MAX_DELAY: the longest transport delay of a profile table, steps
MAX_DELAY = 64


def unsupported(table, feedback: str = "output", scheduler="sector") -> str:
    """Why the C step cannot run this configuration ("" when it can).

    Parameters
    ----------
    table : GainTable
    feedback : {"output", "state"}
    scheduler : str or Scheduler
    """
    if table.model_kind not in ("thesis", "profile"):
        return f"the C step implements the thesis and profile models, not {table.model_kind!r}"
    if table.model_kind == "profile" and table.model.n_delay > MAX_DELAY:
        return (f"the C step holds a transport delay of at most {MAX_DELAY} steps; this table's "
                f"vehicle profile {table.profile.name!r} needs {table.model.n_delay}")
    if feedback not in ("output", "state"):
        return f"unknown feedback {feedback!r}"
    name = scheduler.name if isinstance(scheduler, Scheduler) else scheduler
    if isinstance(scheduler, Scheduler) and type(scheduler) not in (SectorScheduler, FixedScheduler):
        return f"the C step implements the sector and fixed schedulers, not {type(scheduler).__name__}"
    if name not in SUPPORTED_SCHEDULERS:
        return (f"the C step implements the {' and '.join(SUPPORTED_SCHEDULERS)} schedulers, "
                f"not {name!r}")
    return ""


#: gs_table_t's fields in the order of gs_step.h (the exported header initialises it in this order)
TABLE_FIELDS = ("n_sectors", "nk", "dt", "g", "drag", "u_lo", "u_hi", "sector_width", "keep",
                "psi_star", "K", "L", "K_fixed", "L_fixed", "hash", "scheduler", "ny", "psi_fixed",
                "max_tilt", "brake", "model", "coef", "n_delay", "hold", "preview", "max_yaw_offset",
                "drag_quadratic")
#: the fields that point to arrays of doubles
ARRAY_FIELDS = ("psi_star", "K", "L", "K_fixed", "L_fixed")
#: the fields whose values are C enum constants (given by name)
ENUM_FIELDS = ("scheduler", "model")


def table_fields(ctl: Controller) -> dict:
    """The value of every ``gs_table_t`` field for a configured controller: the one computation
    behind the runtime backend (:class:`CController` fills the struct with it) and the firmware
    export (``gsq export`` writes it into gs_table.h and gs_table.json).

    Parameters
    ----------
    ctl : gs_core.controller.Controller
        Its table, feedback, scheduler (``sector`` or ``fixed``, the core's scheduler object),
        limits and ``preview``; a configuration :func:`unsupported` accepts.

    Returns
    -------
    dict
        Keyed by field name in :data:`TABLE_FIELDS` order: ints, floats and lists of them; the
        :data:`ARRAY_FIELDS` as C-contiguous float64 arrays (new copies, in the struct's
        row-major layout), ``hash`` as a str, the :data:`ENUM_FIELDS` as the names of their C
        constants (``"GS_SCHED_SECTOR"``, ``"GS_MODEL_PROFILE"``, ...). The profile fields are
        zero for a thesis-model table (as a zero-initialised struct has them).
    """
    tab, lim, sched = ctl.table, ctl.limits, ctl.scheduler
    if sched.name not in SUPPORTED_SCHEDULERS:
        raise ValueError(f"the C step implements the {' and '.join(SUPPORTED_SCHEDULERS)} "
                         f"schedulers, not {sched.name!r}")

    def arr(a):
        return np.ascontiguousarray(a, dtype=np.float64).copy()

    prof = bool(ctl.profile_model)
    f = {
        "n_sectors": int(tab.n_sectors),
        "nk": int(tab.K.shape[2]),
        "dt": float(ctl.dt),
        "g": float(ctl.params.g),                    # the model's params (profile: its drag too)
        "drag": [float(v) for v in ctl.params.drag],
        "u_lo": [float(v) for v in lim.lower],
        "u_hi": [float(v) for v in lim.upper],
        "sector_width": float(tab.sector_width),
        # SectorScheduler: 0.5 sector_width + hysteresis; the fixed gain is kept everywhere
        "keep": float(sched.worst_deviation) if sched.name == "sector" else math.inf,
        "psi_star": arr(tab.psi_star),
        "K": arr(tab.K),
        "L": arr(tab.L),
        "K_fixed": arr(tab.K_fixed),
        "L_fixed": arr(tab.L_fixed),
        "hash": tab.content_hash,
        "scheduler": "GS_SCHED_SECTOR" if sched.name == "sector" else "GS_SCHED_FIXED",
        "ny": 12 if ctl.feedback == "state" else int(ctl.model.C_meas.shape[0]),
        "psi_fixed": float(tab.meta.get("psi_fixed", 0.0)),
        "max_tilt": float(lim.max_tilt),
        "brake": [0.5 * float(a) for a in lim.u_ang_max[:2]],  # = Controller._brake
        "model": "GS_MODEL_PROFILE" if prof else "GS_MODEL_THESIS",
        "coef": [float(v) for v in ctl.model.coef] if prof else [0.0] * 6,
        "n_delay": int(ctl.n_delay) if prof else 0,
        "hold": [int(h) for h in ctl._hold] if prof else [0] * 4,  # = Controller's hold-back
        "preview": int(ctl.preview) if prof else 0,
        "max_yaw_offset": float(lim.max_yaw_offset) if prof else 0.0,
        "drag_quadratic": float(ctl.model.drag_quadratic) if prof else 0.0,
    }
    assert tuple(f) == TABLE_FIELDS
    return f


class _CScheduler(Scheduler):
    """The schedule of a :class:`CController`: its configuration (``name``, ``hysteresis``,
    ``worst_deviation``) and a view of the C step's scheduler state."""

    def __init__(self, py: Scheduler, ctl: "CController") -> None:  # noqa: D107
        self.table = py.table
        self.name = py.name
        self.worst_deviation = py.worst_deviation
        if isinstance(py, SectorScheduler):
            self.hysteresis = py.hysteresis
        self._ctl = ctl

    def reset(self) -> None:
        raise TypeError("the C step's schedule is reset with the controller (CController.reset)")

    def update(self, psi: float) -> None:
        raise TypeError("the C step updates its schedule inside CController.step")

    def snapshot(self) -> dict:
        raise TypeError("the C step restores its schedule itself when it refuses a step")

    restore = snapshot

    @property
    def sector(self) -> int:
        return int(self._ctl._c.sector)

    @property
    def psi_star(self) -> float:
        return float(self._ctl._c.psi_star)

    @property
    def switches(self) -> int:
        return int(self._ctl._c.switches)

    @property
    def K(self) -> np.ndarray:
        c = self._ctl
        k = c._c.sector
        return (c.table.K_fixed if k < 0 or self.name == "fixed" else c.table.K[k]).copy()

    @property
    def L(self) -> np.ndarray:
        c = self._ctl
        k = c._c.sector
        return (c.table.L_fixed if k < 0 or self.name == "fixed" else c.table.L[k]).copy()


class CController(Controller):
    """:class:`gs_core.controller.Controller` with the step computed by the compiled C step.

    Parameters are those of :class:`~gs_core.controller.Controller` (``preview``: as there,
    for a profile table; the thesis model has no delay).

    Raises
    ------
    ValueError
        Whatever the core's constructor raises, and a configuration the C step does not
        implement (:func:`unsupported`).
    ImportError
        The compiled module is not there (:func:`gs_cstep.available` says why).
    """

    def __init__(self, table, feedback: str = "output", scheduler="sector", limits=None,
                 psi_tol=None, force: bool = False, hysteresis=None, preview: bool = False) -> None:
        why = unsupported(table, feedback, scheduler)
        if why:
            raise ValueError(why)
        from . import _module_problem

        problem = _module_problem()  # not built, no cffi, or built from other sources
        if problem:
            raise ImportError(f"C step backend unavailable: {problem}")
        from . import _cstep

        self._ffi, self._lib = _cstep.ffi, _cstep.lib
        self._c = None
        self._ny_c = 12 if feedback == "state" else (6 if table.model_kind == "profile" else 4)
        super().__init__(table, feedback=feedback, scheduler=scheduler, limits=limits,
                         psi_tol=psi_tol, force=force, hysteresis=hysteresis, preview=preview)
        self._build_table()
        self.scheduler = _CScheduler(self.scheduler, self)
        self.backend = "c"
        self.reset()

    # -- the table as data -----------------------------------------------------------------
    def _build_table(self) -> None:
        ffi, lib = self._ffi, self._lib
        keep = []  # the arrays the struct points into live as long as the controller
        t = ffi.new("gs_table_t *")
        for name, v in table_fields(self).items():
            if name in ARRAY_FIELDS:  # new arrays, kept alive with the controller
                keep.append(v)
                v = ffi.cast("const double *", ffi.from_buffer("double[]", v))
            elif name == "hash":
                v = ffi.new("char[]", v.encode())
                keep.append(v)
            elif name in ENUM_FIELDS:
                v = getattr(lib, v)
            setattr(t, name, v)
        self._table_c, self._keep = t, keep
        self._c = ffi.new("gs_ctl_t *")
        # the step's arguments and result, each one array with its C pointer made once (a
        # pointer per call cost about as much as the C step itself: docs/backend.md)
        self._y_in, self._r4_in, self._r16_in, self._u_out = (
            np.empty(self._ny_c), np.empty(4), np.empty(16), np.empty(4))
        self._y_p, self._r4_p, self._r16_p, self._u_p = (
            ffi.from_buffer("double[]", a)
            for a in (self._y_in, self._r4_in, self._r16_in, self._u_out))

    # -- state -------------------------------------------------------------------------------
    def reset(self, x_hat0: np.ndarray | None = None) -> None:
        """Return to the initial state; optionally start the observer at ``x_hat0`` (12,)."""
        if self._c is None:  # the core's constructor calls reset before the table is built
            return
        if x_hat0 is None:
            self._lib.gs_reset(self._c, self._table_c)
        else:
            x0 = self._vector(x_hat0, ((12,),), "x_hat0")
            self._lib.gs_reset_at(self._c, self._table_c, x0)

    def _arr(self, name: str, n: int, dtype=float) -> np.ndarray:
        return np.array(self._ffi.unpack(getattr(self._c, name), n), dtype=dtype)

    x_hat = property(lambda self: self._arr("x_hat", 12),
                     doc="Estimate for the next step, x^- (12,), model frame, SI, rad.")
    sigma = property(lambda self: self._arr("sigma", 4), doc="Integrator (4,), m s and rad s.")
    u = property(lambda self: self._arr("u", 4), doc="Last saturated input (4,).")
    saturated = property(lambda self: self._arr("saturated", 4, bool),
                         doc="Which inputs the last step clipped, (4,) bool.")
    initialised = property(lambda self: bool(self._c.initialised))
    steps = property(lambda self: int(self._c.steps))
    measurements = property(lambda self: int(self._c.measurements))
    sector = property(lambda self: int(self._c.sector))
    psi_star = property(lambda self: float(self._c.psi_star))
    switches = property(lambda self: int(self._c.switches))

    # -- the step -----------------------------------------------------------------------------
    def step(self, y, r) -> np.ndarray:
        """:meth:`gs_core.controller.Controller.step`, computed by the C step: same
        arguments, result, errors and transactional refusal (a ``ValueError`` leaves the state,
        the schedule included, unchanged)."""
        # y and r copied into the controller's own arrays: a float64 ndarray of the right
        # shape as it is, anything else through _take (the core's checks and errors, in the
        # core's order)
        if type(r) is np.ndarray and r.dtype is _F64 and r.shape in _R_SHAPES:
            ra = r
        else:
            ra = self._take(r, _R_SHAPES, "r")
        if ra.shape[0] == 4:
            self._r4_in[...] = ra
            rp = self._r4_p
        else:
            self._r16_in[...] = ra
            rp = self._r16_p
        if y is None:
            yp = self._ffi.NULL
        else:
            ny = self._ny_c
            if not (type(y) is np.ndarray and y.dtype is _F64 and y.shape == (ny,)):
                y = self._take(y, ((ny,),), "y", first=(r, _R_SHAPES, "r"))
            self._y_in[...] = y
            yp = self._y_p
        rc = self._lib.gs_step(self._c, yp, rp, ra.shape[0], self._u_p)
        if rc:
            self._raise(rc, y, r)
        return self._u_out.copy()

    def _take(self, v, shapes: tuple, name: str, first=None) -> np.ndarray:
        """``v`` (not a float64 array of one of ``shapes``) checked as the core checks it,
        :meth:`Controller._vector` (its errors; ``first``: the arguments of a vector the core
        checks before ``v``, so that one's error comes first, as in the core), as a new float64
        array."""
        if first is not None:
            self._vector(*first)
        return np.array(self._vector(v, shapes, name))

    def _raise(self, rc: int, y, r):
        lib = self._lib
        if rc == lib.GS_E_NONFINITE:
            self._vector(r, ((4,), (16,)), "r")
            self._vector(y, ((self._ny_c,),), "y")
        if rc == lib.GS_E_NOINIT:
            raise ValueError("the first step needs a measurement y to initialise the estimate")
        if rc == lib.GS_E_DIVERGED:
            raise ValueError("controller produced a non-finite input (diverged estimate?); state unchanged")
        if rc == lib.GS_E_DIVERGED_PRED:
            raise ValueError("observer prediction is non-finite (diverged); state unchanged")
        raise ValueError(f"the C step failed with code {rc}")  # pragma: no cover - GS_E_ARG
