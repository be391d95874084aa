"""The fixed-step gain-scheduled controller: ``step(y, r) -> u``.

Data flow of one step (k), all in the model frame (ENU/FLU, SI, rad)::

    y (measurement, optional) --unwrap yaw--> correct x^ = x^- + L (y - C x^-)  (2.4), §5.4
    psi = x^_psi --scheduler--> K, L (active sector)                                   (6.1)
    e = x^ - x_ref (shortest-way yaw error)
    P : u = u_ref - K e                                                          §5.1, §5.2
    PI: u = u_ref - K1 e - K2 sigma               (2.18) with sigma_ss = 0; output fb (5.8)
    u_sat = clip(u, limits); sigma += dt (y - r) unless that drives a saturated input further
    x^- <- RK4 of f(x^, u_sat) over dt  (the observer predicts between measurements)

The reference r is either (x, y, z, psi) (the thesis' x_ref = C^T r, u_ref = u_ss of §5.1) or a
full reference (16,) = (x_ref (12,), u_ref (4,)) such as the flatness feedforward of
:mod:`gs_core.reference`.

For a table designed with a vehicle profile (the profile model of :mod:`gs_core.profile_model`,
``table.model_kind == "profile"``) the same step runs with

- y = (x, y, z, theta, phi, psi) (6,) for output feedback (the attitude of ATTITUDE);
- u = (u1 m/s^2, theta_sp, phi_sp, psi_sp rad): the attitude setpoint to send, psi_sp absolute
  (in the turns of the yaw reference), u_ss = (g, 0, 0, psi_ref);
- the transport delay: every channel is equalised to n_delay steps (a channel with a shorter
  delay is held back in the core), the observer predicts with the input the vehicle applies
  now (computed n_delay steps ago), and the control law acts on the estimate predicted over the
  n_delay buffered inputs (a state predictor, docs/design.md); the reference is propagated over
  the same horizon with its own input (for a hover reference C^T r it is unchanged);
- the tilt limit: (theta_sp, phi_sp) scaled back to |.| <= limits.max_tilt, psi_sp within
  limits.max_yaw_offset of the reference.

For the thesis model the tilt limit brakes u2, u3 so that the pitch and roll stay within
limits.max_tilt: the measured ones (state feedback) or, with the observer, the attitude the
commanded accelerations integrate to, pulled toward the estimate with a 2 s time constant
(docs/design.md, "Tilt limit").

The step is pure: no I/O, no clock, no randomness; the same sequence of inputs gives
bit-identical outputs. Invalid inputs raise ``ValueError`` before any state is changed.
"""
from __future__ import annotations

import math

import numpy as np

from .angles import wrap_pi as _wrap
from .config import Limits
from .model import IPHI, IPHID, IPSI, ITHETA, ITHETAD, IX, IY, IZ, NU, NX, NY
from .schedule import Scheduler, make_scheduler
from .table import GainTable

__all__ = ["Controller"]

#: time constant with which the tilt limit's commanded attitude follows the estimate, s
_ATT_TAU = 2.0

class Controller:
    """Gain-scheduled P / PI controller with state or observer-based output feedback.

    Parameters
    ----------
    table : GainTable
        Precomputed designs (``gs_core.design.build_table`` or ``GainTable.load``). Its
        ``dt``, control mode (P/PI), params and default limits are used.
    feedback : {"output", "state"}
        ``"output"``: y = (x, y, z, psi) (4,) (profile model: (x, y, z, theta, phi, psi) (6,))
        and the nonlinear observer of §5.4; ``"state"``: y is the full state (12,).
    scheduler : {"fixed", "switch", "sector", "interp", "exact"} or Scheduler
    limits : Limits, optional
        Input saturation; default: the table's.
    psi_tol : float, optional
        Switching tolerance of the ``switch`` scheduler (default: the table's design psi_tol).
    force : bool
        Accept a schedule whose worst yaw deviation exceeds the table's delta_crit.
    preview : bool
        Profile model: the caller passes the reference for t + ``delay`` (``preview_s``
        seconds ahead, e.g. ``trajectory.full(t + c.preview_s, params)``), and the core uses it
        as it is; default False: the core predicts the reference over the delay itself (exact
        for a hover reference, an extrapolation with the reference's input held otherwise).
    hysteresis : float, optional
        Of the ``sector`` scheduler, rad (default: the table's ``schedule.hysteresis``).

    Raises
    ------
    ValueError
        Unknown feedback/scheduler, or a schedule that can leave the frozen closed loop's
        region of stability (worst |psi - psi*| > delta_crit) without ``force``.
    """

    def __init__(self, table: GainTable, feedback: str = "output", scheduler: str | Scheduler = "sector",
                 limits: Limits | None = None, psi_tol: float | None = None, force: bool = False,
                 hysteresis: float | None = None, preview: bool = False) -> None:
        if feedback not in ("output", "state"):
            raise ValueError(f"feedback must be 'output' or 'state', got {feedback!r}")
        self.table = table
        self.feedback = feedback
        self.dt = table.dt
        self.model = table.model
        self.params = self.model.params  # profile model: with the profile's drag
        #: the profile's quadratic drag, 1/m (0 for the thesis model): pass it with the params
        #: to the flatness feedforward (``full_reference(s, ctl.params, ctl.drag_quadratic)``)
        self.drag_quadratic = float(getattr(self.model, "drag_quadratic", 0.0))
        self.profile_model = self.model.kind == "profile"
        self._C = self.model.C_meas
        self._ny = self._C.shape[0] if feedback == "output" else NX
        self._iy_psi = IPSI if self._ny in (NX, 6) else 3
        #: transport delay every channel is equalised to, steps of dt
        self.n_delay = int(self.model.n_delay)
        self._hold = [self.n_delay - n for n in self.model.delay_steps]
        if not isinstance(preview, bool):
            raise ValueError(f"preview must be True or False, got {preview!r}")
        self.preview = preview
        #: how far ahead the reference is expected with ``preview``, s
        self.preview_s = self.n_delay * self.dt
        self.pi = table.control == "pi"
        self.limits = table.limits if limits is None else limits
        if isinstance(scheduler, Scheduler):
            self.scheduler = scheduler
        else:
            kw = {"psi_tol": psi_tol} if scheduler == "switch" else \
                {"hysteresis": hysteresis} if scheduler == "sector" else {}
            self.scheduler = make_scheduler(scheduler, table, **kw)
        self.delta_crit = float(table.delta_crit[feedback])
        worst = self.scheduler.worst_deviation
        self.schedule_warning = ""
        if worst > self.delta_crit:
            msg = (f"scheduler {self.scheduler.name!r} allows a yaw deviation of up to "
                   f"{worst:.3f} rad from its design point, beyond delta_crit = {self.delta_crit:.3f} "
                   f"rad ({feedback} feedback): the frozen closed loop is unstable there")
            if math.isinf(worst):
                self.schedule_warning = msg + "; a fixed gain holds only near psi_fixed"
            elif not force:
                raise ValueError(msg + "; choose a smaller psi_tol or force it")
            else:
                self.schedule_warning = msg + " (forced)"
        self._u_ss = np.array([self.params.g, 0.0, 0.0, 0.0])
        self._u_ss_l = self._u_ss.tolist()
        self._lo_l = list(self.limits.lower)
        self._hi_l = list(self.limits.upper)
        self._tilt = float(self.limits.max_tilt)
        # thesis model: braking deceleration of the tilt limit, rad/s^2 (half the input limit,
        # so that the brake never needs the whole authority)
        self._brake = [0.5 * a for a in self.limits.u_ang_max[:2]]
        self._xi = np.zeros(NX + NY)  # work buffer of the control law
        self.reset()

    # -- state -------------------------------------------------------------------
    def reset(self, x_hat0: np.ndarray | None = None) -> None:
        """Return to the initial state; optionally start the observer at ``x_hat0`` (12,)
        instead of initialising it from the first measurement."""
        if x_hat0 is not None:
            x_hat0 = np.array(self._vector(x_hat0, ((NX,),), "x_hat0"))
        self.scheduler.reset()
        self.x_hat = np.zeros(NX) if x_hat0 is None else x_hat0.copy()
        self.initialised = x_hat0 is not None
        self.sigma = np.zeros(NY)
        self.u = self._u_ss.copy()
        self._ubuf = []  # profile model: the last n_delay + 1 computed inputs, oldest first
        self._rbuf = []  # preview: the last n_delay output references, oldest first
        # thesis model, output feedback: (theta, theta', phi, phi') the commanded angular
        # accelerations integrate to, from the initial estimate (the tilt limit's proxy of the
        # true attitude: the observer's attitude also moves with the position corrections)
        self._att = None if x_hat0 is None else [x_hat0[ITHETA], x_hat0[ITHETAD],
                                                 x_hat0[IPHI], x_hat0[IPHID]]
        if x_hat0 is not None:
            self._fill_buffer(x_hat0.tolist())
        self._saturated = [False] * NU
        self.steps = 0
        self.measurements = 0

    def _held_inputs(self, x) -> list:
        """An input history of n_delay + 1 setpoints that hold the attitude of x (profile model)."""
        return [[self.params.g, float(x[ITHETA]), float(x[IPHI]), float(x[IPSI])]
                for _ in range(self.n_delay + 1)]

    def _fill_buffer(self, x: list) -> None:
        """Start the input history at the setpoint that holds the attitude of x (profile model)."""
        if self.profile_model:
            self._ubuf = self._held_inputs(x)
            self.u = np.array(self._ubuf[0])

    @property
    def sector(self) -> int:
        return self.scheduler.sector

    @property
    def psi_star(self) -> float:
        return self.scheduler.psi_star

    @property
    def switches(self) -> int:
        return self.scheduler.switches

    # -- validation --------------------------------------------------------------
    @staticmethod
    def _vector(v, shapes: tuple, name: str) -> list:
        """``v`` as a list of floats with one of ``shapes``, all finite, else ``ValueError``
        (also for a complex or masked array, which a conversion to floats would silently cut
        to its real part or strip of its mask)."""
        if isinstance(v, np.ndarray) and (v.dtype.kind == "c" or isinstance(v, np.ma.MaskedArray)):
            raise ValueError(f"{name} must be an array of real numbers (not complex or masked), "
                             f"got {type(v).__name__} of {v.dtype}")
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be an array of numbers, got {v!r}") from None
        if a.shape not in shapes:
            raise ValueError(f"{name} must have shape {' or '.join(map(str, shapes))}, got {a.shape}")
        out = a.tolist()
        if not all(map(math.isfinite, out)):
            raise ValueError(f"{name} holds non-finite values: {out}")
        return out

    # -- the step ----------------------------------------------------------------
    def step(self, y: np.ndarray | None, r: np.ndarray) -> np.ndarray:
        """Advance the controller by one fixed step dt.

        Parameters
        ----------
        y : ndarray or None
            New measurement in the model frame: (x, y, z, psi) (4,) for output feedback
            ((x, y, z, theta, phi, psi) (6,) for a profile table), the full state (12,) for
            state feedback; yaw may be wrapped or unwrapped. ``None`` when no new measurement
            arrived this step (the observer predicts).
        r : ndarray, shape (4,) or (16,)
            Reference (x, y, z, psi) in m and rad (psi unwrapped, any number of turns),
            or a full reference (x_ref (12,), u_ref (4,)) of (4.4) (for a profile table the
            core converts u_ref into the attitude setpoint that realises it).

        Returns
        -------
        ndarray, shape (4,)
            Saturated input, a new array: u = (u1 m/s^2, u2, u3, u4 rad/s^2) for the thesis
            model; for a profile table the command to send now, (u1 m/s^2, theta_sp, phi_sp,
            psi_sp rad), each channel held back to the common delay.

        Raises
        ------
        ValueError
            Wrong shape, NaN/inf, or no measurement before the first step; the controller's
            state is left unchanged.
        """
        rl = self._vector(r, ((NY,), (NX + NU,)), "r")
        ny = self._ny
        if y is not None:
            yl = self._vector(y, ((ny,),), "y")
        elif not self.initialised:
            raise ValueError("the first step needs a measurement y to initialise the estimate")
        sched = self.scheduler
        model = self.model
        dt = self.dt
        iy = self._iy_psi

        # 1. measurement: unwrap yaw; initialise, replace (state feedback) or correct (2.4), §5.4
        if y is not None:
            if self.initialised:
                psi_prev = float(self.x_hat[IPSI])
                yl[iy] = psi_prev + _wrap(yl[iy] - psi_prev)
            if ny == NX:
                x_hat = np.array(yl)
            elif not self.initialised:
                x_hat = self._C.T @ np.array(yl)
            else:
                xl = self.x_hat.tolist()
                if ny == NY:  # (x, y, z, psi)
                    innov = np.array([yl[0] - xl[IX], yl[1] - xl[IY], yl[2] - xl[IZ],
                                      yl[3] - xl[IPSI]])
                else:  # (x, y, z, theta, phi, psi): the first six states
                    innov = np.array([a - b for a, b in zip(yl, xl[:6])])
                x_hat = self.x_hat + sched.L @ innov  # L of the design active since last step
            y_out = [yl[0], yl[1], yl[2], yl[iy]]
        else:
            x_hat = self.x_hat
            xl = x_hat.tolist()
            y_out = [xl[IX], xl[IY], xl[IZ], xl[IPSI]]
        ubuf = self._ubuf
        att = self._att
        if att is None:
            att = [float(x_hat[ITHETA]), float(x_hat[ITHETAD]),
                   float(x_hat[IPHI]), float(x_hat[IPHID])]
        if ny == NX:  # state feedback: the measured attitude
            att = [float(x_hat[ITHETA]), float(x_hat[ITHETAD]),
                   float(x_hat[IPHI]), float(x_hat[IPHID])]
        if self.profile_model and not ubuf:
            ubuf = self._held_inputs(x_hat)

        # 2. schedule on the (corrected) yaw; a refusal below restores the schedule
        psi = float(x_hat[IPSI])
        snap = sched.snapshot()
        sched.update(psi)
        K = sched.K

        # 3. profile model: predict the estimate over the delay with the inputs the vehicle will
        #    apply meanwhile (computed n_delay .. 1 steps ago); the first step is the observer's
        #    own prediction to the next sample
        x_next = None
        x_ctl = x_hat
        if self.profile_model:
            xs = x_hat.tolist()
            for j in range(1, self.n_delay + 1):
                xs = model.step_lists(xs, ubuf[j], dt)
                if j == 1:
                    x_next = xs
            x_ctl = np.array(xs) if self.n_delay else x_hat

        # 4. control law: xi = (x_ctl - x_ref, sigma), u = u_ref - K xi
        xi = self._xi
        psi_c = float(x_ctl[IPSI])
        if len(rl) == NY:
            r_out = rl
            u_ref = model.u_ss(rl[3])
            np.copyto(xi[:NX], x_ctl)
            xi[IX] -= rl[0]
            xi[IY] -= rl[1]
            xi[IZ] -= rl[2]
            xi[IPSI] = _wrap(psi_c - rl[3])  # shortest-way yaw error, any number of turns
        else:
            r_out = [rl[0], rl[1], rl[2], rl[IPSI]]
            x_ref = rl[:NX]
            u_ref = model.u_ref(x_ref, rl[NX:])
            if self.n_delay and not self.preview:  # the reference over the same horizon
                for _ in range(self.n_delay):
                    x_ref = model.step_lists(x_ref, u_ref, dt)
                u_ref = model.u_ref(x_ref, rl[NX:])
            np.subtract(x_ctl, x_ref, out=xi[:NX])
            xi[IPSI] = _wrap(psi_c - x_ref[IPSI])
        sigma = self.sigma
        if self.pi:
            xi[NX:] = sigma
            Kxi = (K @ xi).tolist()
        else:
            Kxi = (K @ xi[:NX]).tolist()
        u_raw = [a - b for a, b in zip(u_ref, Kxi)]
        u = self._saturate(u_raw, u_ref, att)
        if not all(map(math.isfinite, u)):
            sched.restore(snap)
            raise ValueError("controller produced a non-finite input (diverged estimate?); state unchanged")
        saturated = [v != w for v, w in zip(u, u_raw)]

        # 5. integrator sigma' = y - r (5.2) with anti-windup by conditional integration: the
        #    step is skipped when it would drive a saturated input further into its limit
        rbuf = self._rbuf
        if self.preview and self.n_delay:
            # the integrator compares the measurement with the reference for now: the one
            # given n_delay steps ago (before that, the first one)
            rbuf = (rbuf or [r_out] * self.n_delay) + [r_out]
            r_out, rbuf = rbuf[0], rbuf[1:]
        if self.pi:
            d_sigma = [dt * (y_out[0] - r_out[0]), dt * (y_out[1] - r_out[1]),
                       dt * (y_out[2] - r_out[2]), dt * _wrap(y_out[3] - r_out[3])]
            integrate = True
            if any(saturated):
                du = (-(K[:, NX:] @ np.array(d_sigma))).tolist()
                integrate = not any(s and (v - w) * d > 0.0
                                    for s, v, w, d in zip(saturated, u_raw, u, du))
            if integrate:
                sigma = sigma + np.array(d_sigma)

        # 6. predict the estimate to the next step (RK4 of the nonlinear model, ZOH of the input
        #    the vehicle applies during this step) and what to send now
        if self.profile_model:
            if x_next is None:  # no delay: the input applied is this step's
                x_next = model.step_lists(x_hat.tolist(), u, dt)
            x_next = np.array(x_next)
            ubuf = ubuf[1:] + [u]
            # channel i is held back so that every channel reaches the vehicle n_delay late
            u_send = [ubuf[self.n_delay - h][i] for i, h in enumerate(self._hold)]
            u_arr = np.array(u_send)
        else:
            u_arr = np.array(u)
            x_next = np.array(model.step_lists(x_hat.tolist(), u, dt))
            # the commanded attitude: integrate u2, u3 and pull it toward the estimate with the
            # time constant _ATT_TAU (short term the commands, long term the observer)
            d = self.params.drag
            a_th, a_ph = u[1] - d[3] * att[1], u[2] - d[4] * att[3]
            xn = x_next.tolist()
            k = dt / _ATT_TAU
            att = [att[0] + dt * (att[1] + 0.5 * dt * a_th), att[1] + dt * a_th,
                   att[2] + dt * (att[3] + 0.5 * dt * a_ph), att[3] + dt * a_ph]
            att[0] += k * (xn[ITHETA] - att[0])
            att[1] += k * (xn[ITHETAD] - att[1])
            att[2] += k * (xn[IPHI] - att[2])
            att[3] += k * (xn[IPHID] - att[3])
        if not all(map(math.isfinite, x_next.tolist())):
            sched.restore(snap)
            raise ValueError("observer prediction is non-finite (diverged); state unchanged")

        # commit
        self.x_hat = x_next
        self.sigma = sigma
        self.u = u_arr
        self._ubuf = ubuf
        self._rbuf = rbuf
        self._att = att
        self._saturated = saturated
        self.initialised = True
        self.steps += 1
        if y is not None:
            self.measurements += 1
        return u_arr.copy()

    def _saturate(self, u_raw: list, u_ref: list, att: list) -> list:
        """The input limits (module docstring): u1 and the box of §6.4; the tilt limit
        (thesis model: braking on ``att`` = (theta, theta', phi, phi'))."""
        lo, hi = self._lo_l, self._hi_l
        u1 = min(max(u_raw[0], lo[0]), hi[0])
        tilt = self._tilt
        if self.profile_model:
            th, ph = u_raw[1], u_raw[2]
            n = math.hypot(th, ph)
            if n > tilt:  # |(theta, phi)| bounds the tilt: acos(cos th cos ph) <= hypot(th, ph)
                th, ph = th * (tilt / n), ph * (tilt / n)
            m = self.limits.max_yaw_offset
            ps = min(max(u_raw[3], u_ref[3] - m), u_ref[3] + m)
            return [u1, th, ph, ps]
        if tilt == math.inf:  # no tilt limit: the box of §6.4 alone
            return [u1] + [min(max(v, l), h) for v, l, h in zip(u_raw[1:], lo[1:], hi[1:])]
        u = [u1]
        # braking curve: the rate toward the limit may not exceed sqrt(2 a (tilt - angle)),
        # a = half the input limit, evaluated one step ahead
        dt = self.dt
        sqrt = math.sqrt
        for i in (0, 1):
            a2 = 2.0 * self._brake[i]
            ang, rate = att[2 * i], att[2 * i + 1]
            ahead = ang + rate * dt
            l, h = lo[1 + i], hi[1 + i]
            m = tilt - ahead  # room to the upper limit
            w = sqrt(a2 * m) if m > 0.0 else -sqrt(-a2 * m)
            b = (w - rate) / dt
            if b < h:
                h = b if b > l else l
            m = tilt + ahead  # room to the lower limit
            w = -sqrt(a2 * m) if m > 0.0 else sqrt(-a2 * m)
            b = (w - rate) / dt
            if b > l:
                l = b if b < h else h
            v = u_raw[1 + i]
            u.append(h if v > h else l if v < l else v)
        u.append(min(max(u_raw[3], lo[3]), hi[3]))
        return u

    @property
    def saturated(self) -> np.ndarray:
        """Which inputs the last step clipped, shape (4,) bool."""
        return np.array(self._saturated)
