"""Offline closed-loop simulation: a :class:`gs_core.Controller` flies a reference
trajectory against the nonlinear :class:`sim.plant.Plant`.

One control step k (period dt = ``controller.dt``, t_k = k dt)::

    y_k = plant.measure_output() or measure_state()      (noise, wrapped yaw)
    r_k = trajectory.output(t_k)  (4,)   or, with feedforward, trajectory.full(t_k, params) (16,)
    u_k = controller.step(y_k, r_k)
    plant.advance(u_k, dt)        (ZOH over a whole number of plant steps)

Default initial state: on the reference the controller is given, so that every run starts
with zero tracking error (see ``start`` of :func:`simulate`).

Samples recorded at t_k (arrays of the same length n): the true state ``x`` (before u_k is
applied), the controller's a-priori estimate ``x_hat`` of x(t_k) (its prediction from the
previous step, i.e. before y_k is incorporated; at k = 0 the initial estimate), the output
reference ``r`` (4,), the input ``u`` (after the controller's saturation), the active
``sector`` and ``psi_star``, and which inputs were ``saturated``.

Divergence never raises and never yields NaN: the run stops early with ``diverged=True`` and
a ``reason`` when (checked on the state at every t_k and at the end)

- the true state or the estimate is non-finite,
- the tilt (angle between body z and world z, cos = cos(theta) cos(phi)) reaches 90 deg,
- the position error to the reference exceeds 100 m, or the position estimate is more than
  100 m off the true position,
- the controller refuses a step (``ValueError``: non-finite input or observer prediction).

Only finite samples are recorded.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from gs_core.model import C_OUT, IPHI, IPSI, ITHETA, NU, NX, NY

from gs_core.angles import wrap_pi as wrap_angle
from gs_core.loop import ControlLoop, LoopBounds

from .plant import Plant

__all__ = ["SimResult", "simulate", "MAX_TILT", "MAX_POS_ERR", "initial_state"]

#: tilt at which a run counts as diverged, rad (the vehicle is upside down beyond it)
MAX_TILT = math.pi / 2
#: position error to the reference (and estimate error) at which a run counts as diverged, m
MAX_POS_ERR = 100.0


@dataclass
class SimResult:
    """Recorded closed-loop run (all arrays finite, length n = number of control steps run).

    Attributes
    ----------
    t : (n,) s
    x : (n, 12) true state at t_k (yaw unwrapped)
    x_hat : (n, 12) a-priori estimate of x(t_k) (yaw shifted by whole turns next to x's)
    r : (n, 4) output reference (x, y, z, psi)
    u : (n, 4) input applied over [t_k, t_k + dt)
    sector : (n,) int, active sector / table entry
    psi_star : (n,) linearisation yaw of the active design
    saturated : (n, 4) bool
    switches : int
    diverged : bool
    reason : str, why the run stopped early ("" when it did not)
    t_end : float, time reached (the requested duration unless diverged)
    profile_model : bool, the controller's table was designed for a vehicle profile (its u2, u3
        are the commanded pitch and roll; otherwise the command is the observer's next-step
        attitude, as the bridge sends it)
    """

    t: np.ndarray
    x: np.ndarray
    x_hat: np.ndarray
    r: np.ndarray
    u: np.ndarray
    sector: np.ndarray
    psi_star: np.ndarray
    saturated: np.ndarray
    switches: int
    diverged: bool
    reason: str
    t_end: float
    duration: float
    dt: float
    plant_rate: float
    feedback: str
    scheduler: str
    control: str
    psi_tol: float | None
    n_sectors: int
    feedforward: bool
    scenario: str | None
    wall_s: float
    schedule_warning: str = ""
    start: str = ""
    x_hat0_error: np.ndarray | None = None
    wind: np.ndarray | None = None
    output_noise: np.ndarray | None = None
    state_noise: np.ndarray | None = None
    profile_model: bool = False
    extra: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.t.shape[0])

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second (> 1: faster than real time)."""
        return self.t_end / self.wall_s if self.wall_s > 0 else math.inf


def _scheduler_tol(controller) -> float | None:
    s = controller.scheduler
    if s.name.startswith("switch"):
        return float(s.psi_tol)
    if s.name in ("sector", "interp"):
        return float(controller.table.sector_width)
    return None


def initial_state(trajectory, params, drag_quadratic: float = 0.0) -> np.ndarray:
    """The default initial state: the full reference x_ref(0) of the trajectory's flatness
    feedforward (position, velocity, attitude, rates at t = 0; with a profile's quadratic drag,
    1/m); C^T r(0) if the trajectory has no ``full``."""
    full = _full_of(trajectory, drag_quadratic)
    if full is not None:
        try:
            x0 = np.asarray(full(0.0, params), dtype=float)[:NX]
        except NotImplementedError:
            x0 = None
        if x0 is not None and x0.shape == (NX,) and np.all(np.isfinite(x0)):
            return x0.copy()
    return C_OUT.T @ np.asarray(trajectory.output(0.0), dtype=float)


def _full_of(trajectory, drag_quadratic: float):
    """``trajectory.full`` (None without one); with a quadratic drag (1/m) the callable passes it
    on (a trajectory's ``full(t, params)`` is called as before when it is 0)."""
    full = getattr(trajectory, "full", None)
    if full is None or not drag_quadratic:
        return full
    return lambda t, p: full(t, p, drag_quadratic)


def _check(x: np.ndarray, r4, x_hat: np.ndarray | None) -> str:
    """'' if fine, else the reason the run diverged."""
    if not np.all(np.isfinite(x)):
        return "state became non-finite"
    c = math.cos(x[ITHETA]) * math.cos(x[IPHI])
    if c <= math.cos(MAX_TILT) + 1e-12 or abs(x[ITHETA]) >= math.pi or abs(x[IPHI]) >= math.pi:
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, c))))
        return (f"tilt {tilt:.0f} deg (theta {math.degrees(x[ITHETA]):.0f}, "
                f"phi {math.degrees(x[IPHI]):.0f} deg) beyond {math.degrees(MAX_TILT):.0f} deg")
    e = math.dist(x[:3], r4[:3])
    if e > MAX_POS_ERR:
        return f"position error {e:.0f} m beyond {MAX_POS_ERR:.0f} m"
    if x_hat is not None:
        if not np.all(np.isfinite(x_hat)):
            return "state estimate became non-finite"
        eh = math.dist(x[:3], x_hat[:3])
        if eh > MAX_POS_ERR:
            return f"position estimate {eh:.0f} m off the true position (observer diverged)"
    return ""


def run_length_and_start(trajectory, duration, dt: float, start: str, feedforward: bool):
    """(duration s, number of control steps, start) of a closed-loop run, checked: the
    duration defaults to the trajectory's; ``start`` "auto" is "reference" with feed-forward,
    else "hover". Shared by :func:`simulate` and :func:`sim.batch.simulate_batch`."""
    if duration is None:
        duration = getattr(trajectory, "duration", None)
        if duration is None:
            raise ValueError("no duration given and the trajectory has none")
    duration = float(duration)
    if not math.isfinite(duration) or duration <= 0:
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    n_steps = int(math.floor(duration / dt + 1e-9))
    if n_steps < 1:
        raise ValueError(f"duration {duration} s is shorter than one control step ({dt} s)")
    if start not in ("auto", "reference", "hover"):
        raise ValueError(f"start must be 'auto', 'reference' or 'hover', got {start!r}")
    if start == "auto":
        start = "reference" if feedforward else "hover"
    return duration, n_steps, start


def simulate(controller, trajectory, *, duration: float | None = None, plant: Plant | None = None,
             feedforward: bool = False, x0=None, start: str = "auto", x_hat0=None,
             x_hat0_error=None, progress=None) -> SimResult:
    """Run ``controller`` against ``plant`` along ``trajectory``.

    Parameters
    ----------
    controller : gs_core.Controller
        Reset here (with the initial estimate); its ``dt`` is the control period, its
        ``feedback`` decides whether the plant's output (4,) or full state (12,) is measured.
    trajectory
        Any object with ``output(t) -> (4,)`` (and ``full(t, params) -> (16,)`` for
        feedforward and the default initial state; optional ``duration`` and ``name``), e.g.
        a :mod:`gs_core.reference` trajectory.
    duration : float, optional
        Simulated time, s (default ``trajectory.duration``). floor(duration / dt) steps run.
    plant : Plant, optional
        Default: ``Plant(controller.params)`` at 1 kHz, no limits, noise or wind. It is
        reset to ``x0`` (and re-seeded) here; the control period must be a whole number of
        its steps (``ValueError`` otherwise).
    feedforward : bool
        Give the controller the full reference (x_ref, u_ref) of the flatness feedforward
        instead of (x, y, z, psi) with x_ss = C^T r.
    x0 : array (12,), optional
        Initial true state; default chosen by ``start``.
    start : {"auto", "reference", "hover"}
        Default initial state when ``x0`` is not given: ``"reference"`` = on the full
        reference x_ref(0) of the flatness feedforward (position, velocity, attitude, rates;
        :func:`initial_state`); ``"hover"`` = hovering at the reference position and yaw,
        C^T r(0), at rest; ``"auto"`` (default) = the reference the controller is given:
        ``"reference"`` with ``feedforward``, ``"hover"`` without (the controller then
        regulates to x_ss = C^T r, and starting it with the reference's velocity, e.g. 5 m/s
        on the Lissajous curve, is a large initial error). Both start with zero tracking
        error as the controller defines it.
    x_hat0 : array (12,), optional
        Initial estimate; default: the controller initialises it from the first measurement.
    x_hat0_error : array (12,), optional
        Initial estimate error: x_hat0 = x0 + x_hat0_error (ignored if ``x_hat0`` is given).
    progress : callable, optional
        Wraps the step iterable (e.g. ``tqdm.tqdm``).

    Returns
    -------
    SimResult
    """
    params = controller.params
    dq = float(getattr(controller, "drag_quadratic", 0.0))
    if plant is None:
        plant = Plant(params)
    dt = float(controller.dt)
    plant.steps_for(dt)  # refuse a control period that is not a whole number of plant steps
    duration, n_steps, start = run_length_and_start(trajectory, duration, dt, start, feedforward)
    if x0 is not None:
        start = "given"
        x0 = np.array(x0, dtype=float)
    elif start == "reference":
        x0 = initial_state(trajectory, params, dq)
    else:
        x0 = C_OUT.T @ np.asarray(trajectory.output(0.0), dtype=float)
    if x0.shape != (NX,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"x0 must be 12 finite numbers, got {x0.tolist()}")
    err = None
    if x_hat0 is None and x_hat0_error is not None:
        err = np.array(x_hat0_error, dtype=float)
        if err.shape != (NX,) or not np.all(np.isfinite(err)):
            raise ValueError(f"x_hat0_error must be 12 finite numbers, got {err.tolist()}")
        x_hat0 = x0 + err
    plant.reset(x0)
    # the one control loop (gs_core.loop): here every period has its sample, so each tick is a
    # step; a refusal ends the run (the loop's other bounds stay off: the truth is checked below)
    loop = ControlLoop(controller, LoopBounds(stale_timeout=math.inf))
    loop.reset(None if x_hat0 is None else np.asarray(x_hat0, dtype=float))
    feedback = controller.feedback
    output_fb = feedback == "output"
    # measured outputs of the controller's design model: (x, y, z, psi) for (4.4), with the
    # attitude for the profile model
    c_meas = getattr(getattr(controller, "model", None), "C_meas", C_OUT)

    T = np.empty(n_steps)
    X = np.empty((n_steps, NX))
    XH = np.empty((n_steps, NX))
    R = np.empty((n_steps, NY))
    U = np.empty((n_steps, NU))
    SEC = np.empty(n_steps, dtype=int)
    PSI = np.empty(n_steps)
    SAT = np.zeros((n_steps, NU), dtype=bool)

    out = trajectory.output
    full = _full_of(trajectory, dq) if feedforward else None
    x_prior = None if x_hat0 is None else np.array(x_hat0, dtype=float)
    n = 0
    reason = ""
    it = range(n_steps) if progress is None else progress(range(n_steps))
    wall0 = time.perf_counter()
    try:
        for k in it:
            t = k * dt
            x = plant.x
            r4 = np.asarray(out(t), dtype=float)
            reason = _check(x, r4, x_prior if output_fb else None)
            if reason:
                break
            y = plant.measure(feedback)
            r = np.asarray(full(t, params), dtype=float) if full is not None else r4
            loop.offer(y, t)
            tick = loop.tick(t, r)
            if not tick.ok:
                reason = f"controller refused the step: {tick.reason}"
                break
            u = tick.u
            if x_prior is None:  # the controller initialised its estimate from y
                x_prior = (c_meas.T @ y) if output_fb else np.array(y)
            xh = x_prior.copy()
            xh[IPSI] = x[IPSI] + wrap_angle(float(xh[IPSI] - x[IPSI]))
            T[n] = t
            X[n] = x
            XH[n] = xh
            R[n] = r4
            U[n] = u
            SEC[n] = controller.sector
            PSI[n] = controller.psi_star
            SAT[n] = controller.saturated
            n += 1
            x_prior = controller.x_hat.copy()
            plant.advance(u, dt)
        else:
            t = n_steps * dt
            reason = _check(plant.x, np.asarray(out(t), dtype=float),
                            x_prior if output_fb else None)
    finally:
        close = getattr(it, "close", None)
        if close is not None:
            close()
    wall = time.perf_counter() - wall0
    diverged = bool(reason)
    t_end = n * dt  # the state at t_end is the last one checked
    cfg_noise = (plant.output_noise.copy(), plant.state_noise.copy())
    psi_star = PSI[:n].copy()
    psi_star[~np.isfinite(psi_star)] = 0.0
    return SimResult(
        t=T[:n].copy(), x=X[:n].copy(), x_hat=XH[:n].copy(), r=R[:n].copy(), u=U[:n].copy(),
        sector=SEC[:n].copy(), psi_star=psi_star, saturated=SAT[:n].copy(),
        switches=int(controller.switches), diverged=diverged, reason=reason, t_end=float(t_end),
        duration=duration, dt=dt, plant_rate=plant.rate, feedback=feedback,
        scheduler=controller.scheduler.name, control=controller.table.control,
        psi_tol=_scheduler_tol(controller), n_sectors=int(controller.table.n_sectors),
        feedforward=bool(feedforward), scenario=getattr(trajectory, "name", None),
        wall_s=wall, schedule_warning=controller.schedule_warning, start=start,
        x_hat0_error=err, wind=None if plant.wind is None else plant.wind.copy(),
        output_noise=cfg_noise[0], state_noise=cfg_noise[1],
        profile_model=bool(getattr(controller, "profile_model", False)),
    )
