"""Reference trajectories r(t) of the thesis' scenarios (chapter 5); their feedforward comes from
the flatness map of :mod:`gs_core.flatness`.

Frame and units (docs/design.md §Conventions): world ENU (x east, y north, z up), SI units, radians. The yaw psi
is unwrapped (continuous; the helix turns 0 -> 12 pi).

A :class:`Trajectory` gives, at time t,

* :meth:`Trajectory.flat`: the flat outputs (x, y, z, psi) and their derivatives
  (:class:`FlatSample`);
* :meth:`Trajectory.output`: the thesis' reference r(t) = (x, y, z, psi) of §5.1, for which the
  controller uses x_ref = C^T r, u_ref = u_ss (4.7), (4.12);
* :meth:`Trajectory.full`: the full reference (x_ref (12,), u_ref (4,)) from the flatness map
  :func:`full_reference`, which makes (x_ref(t), u_ref(t)) an exact solution of the nonlinear
  model (4.4) (with the consistent gravity term, see :mod:`gs_core.model`).

Time outside [0, duration] is clamped: before t = 0 every trajectory returns its t = 0 sample,
after ``duration`` its last sample (all derivatives included, i.e. the sample is held, not
brought to rest).

Scenarios (:data:`SCENARIOS`, built by :func:`make_scenario`; every default is overridable):

==============  ==========================================================================
hover           hold (x0, y0, z0) = (0, 0, 2), psi0 = 0; 10 s
step            (0, 0, 2), psi 0; position -> (1, 1, 3) at t_step = 1 s, psi -> pi/2 at
                t_yaw = 5 s; 10 s
circle          centre (0, 0), radius 5 m, period 20 s, z0 = 2 m, counter-clockwise from
                (0, -R) heading +x; constant yaw psi0 = 0 (Figure 5.2); 20 s
circle-tangent  the same circle, yaw tangent to the path psi = omega t (Figures 5.3, 5.5)
helix           the same circle geometry, 3 turns climbing from z0 = 1 m to z1 = 10 m at
                constant speed, yaw 6 turns psi = 12 pi t / duration (Figures 5.6, 5.7); 60 s
lissajous       x = A sin(a c t + delta), y = B sin(b c t), A = 10, B = 5, a = 2, b = 3,
                delta = 0, time scale c = 0.2 (c = 1 is the thesis' literal curve, not
                flyable); yaw tangent to the path; z steps 0 -> 4 m at 10 s -> 8 m at 20 s
                (Figures 5.8, 5.9); 30 s
==============  ==========================================================================

Runtime module: numpy only.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from .flatness import _ZERO3, FlatSample, full_reference  # FlatSample, full_reference re-exported
from .params import Params

__all__ = [
    "FlatSample", "Trajectory", "SetpointTrajectory", "CircleTrajectory", "LissajousTrajectory",
    "CsvTrajectory", "SCENARIOS", "make_scenario", "scenario_defaults", "full_reference",
    "MAX_CSV_BYTES", "MAX_CSV_ROWS",
]

class Trajectory:
    """Base class of the reference trajectories.

    Subclasses set ``name``, ``duration`` and the scenario parameters and implement
    :meth:`_flat` on [0, duration]; this class clamps time and derives the rest.

    Attributes
    ----------
    name : str
        Scenario name (e.g. ``"helix"``, ``"csv"``).
    duration : float
        Default run length, s (> 0).
    """

    name: str = "trajectory"
    duration: float = 0.0

    def __init__(self, name: str, duration: float, params: dict) -> None:
        duration = float(duration)
        if not (math.isfinite(duration) and duration > 0.0):
            raise ValueError(f"{name}: duration must be finite and > 0, got {duration!r}")
        self.name = name
        self.duration = duration
        self._params = dict(params)

    def _flat(self, t: float) -> FlatSample:
        """The flat sample at t in [0, duration]."""
        raise NotImplementedError

    def flat(self, t: float) -> FlatSample:
        """Flat outputs and their derivatives at time t (clamped to [0, duration]).

        Parameters
        ----------
        t : float
            Time since the start of the trajectory, s.

        Returns
        -------
        FlatSample
            World ENU, SI, psi unwrapped; jerk and snap filled in.

        Raises
        ------
        ValueError
            If t is not a finite number.
        """
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t!r}")
        return self._flat(min(max(t, 0.0), self.duration))

    def output(self, t: float) -> np.ndarray:
        """The thesis' reference r(t) = (x, y, z, psi) (§5.1): m, m, m, rad (unwrapped), shape (4,)."""
        s = self.flat(t)
        return np.array([*s.p.tolist(), s.psi])

    def full(self, t: float, p: Params, drag_quadratic: float = 0.0) -> np.ndarray:
        """Full reference (x_ref (12,), u_ref (4,)) at t by the flatness map :func:`full_reference`.

        The attitude rates and angular accelerations are analytic (from the sample's jerk and
        snap), not finite differences. Shape (16,), the layout ``Controller.step`` accepts.
        ``drag_quadratic``: a vehicle profile's quadratic drag, 1/m (``Controller.drag_quadratic``).
        """
        if drag_quadratic:
            return full_reference(self.flat(t), p, drag_quadratic)
        return full_reference(self.flat(t), p)

    def z_steps(self) -> tuple:
        """The height steps of a piecewise-constant z: (t, z_before, z_after) per step, times
        increasing; () when the height has none (the default). A flight plan flies them as
        smooth transitions (:mod:`gs_core.step_shaping`)."""
        return ()

    def params_dict(self) -> dict:
        """The scenario's parameters (JSON-serialisable: numbers, strings, lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self._params.items()}

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(name={self.name!r}, duration={self.duration!r}, "
                f"params={self._params!r})")


def _piecewise(t: float, times: tuple[float, ...], values: tuple) -> object:
    """values[i] with i the number of switching times <= t (right-continuous steps)."""
    return values[sum(t >= s for s in times)]


class SetpointTrajectory(Trajectory):
    """Piecewise-constant setpoints (hover, steps): zero derivatives everywhere.

    Parameters
    ----------
    name : str
    duration : float
        s.
    positions : sequence of (3,)
        Positions (m, ENU); ``positions[i]`` holds from ``pos_times[i-1]`` (inclusive).
    pos_times : sequence of float
        Increasing switching times of the position, s (len(positions) - 1 of them).
    yaws : sequence of float
        Yaws (rad), switching at ``yaw_times`` the same way.
    yaw_times : sequence of float
    params : dict
        Scenario parameters reported by :meth:`params_dict`.

    Notes
    -----
    A step has no derivatives, so the feedforward is hover at the current setpoint
    (C^T r, u_ss) (4.7), as in §5.1.
    """

    def __init__(self, name: str, duration: float, positions, pos_times, yaws, yaw_times,
                 params: dict) -> None:
        super().__init__(name, duration, params)
        self._positions = tuple(tuple(float(c) for c in q) for q in positions)
        self._pos_times = tuple(float(t) for t in pos_times)
        self._yaws = tuple(float(y) for y in yaws)
        self._yaw_times = tuple(float(t) for t in yaw_times)
        if len(self._positions) != len(self._pos_times) + 1 or len(self._yaws) != len(self._yaw_times) + 1:
            raise ValueError(f"{name}: need one more setpoint than switching times")

    def _flat(self, t: float) -> FlatSample:
        return FlatSample(p=_piecewise(t, self._pos_times, self._positions), v=_ZERO3, a=_ZERO3,
                          psi=_piecewise(t, self._yaw_times, self._yaws), psi_dot=0.0, psi_ddot=0.0)


def _sine_jet(amp: float, w: float, s: float, c: float) -> tuple[float, ...]:
    """amp sin(w t + phi) and its first four time derivatives, given s = sin(w t + phi) and
    c = cos(w t + phi)."""
    return amp * s, amp * w * c, -amp * w ** 2 * s, -amp * w ** 3 * c, amp * w ** 4 * s


class CircleTrajectory(Trajectory):
    """Counter-clockwise circle with linear climb and linear yaw: circle, circle-tangent, helix.

    p(t) = (cx + R sin(w t), cy - R cos(w t), z0 + vz t), psi(t) = psi0 + psi_rate t: it starts
    at (cx, cy - R) heading +x, so the tangent heading is w t.

    Parameters
    ----------
    name : str
    duration : float
        s.
    centre : (float, float)
        (cx, cy), m, ENU.
    radius : float
        R, m (> 0).
    omega : float
        Angular rate w of the motion around the centre, rad/s (> 0: counter-clockwise).
    z0 : float
        Altitude at t = 0, m.
    z_rate : float
        Climb rate vz, m/s.
    psi0 : float
        Yaw at t = 0, rad.
    psi_rate : float
        Constant yaw rate, rad/s (0: constant yaw; omega: tangent to the path).
    params : dict
        Scenario parameters reported by :meth:`params_dict`.
    """

    def __init__(self, name: str, duration: float, centre, radius: float, omega: float, z0: float,
                 z_rate: float, psi0: float, psi_rate: float, params: dict) -> None:
        super().__init__(name, duration, params)
        self.cx, self.cy = (float(c) for c in centre)
        self.radius, self.omega = float(radius), float(omega)
        self.z0, self.z_rate = float(z0), float(z_rate)
        self.psi0, self.psi_rate = float(psi0), float(psi_rate)

    def _flat(self, t: float) -> FlatSample:
        R, w = self.radius, self.omega
        sn, cs = math.sin(w * t), math.cos(w * t)
        x = _sine_jet(R, w, sn, cs)
        y = _sine_jet(R, w, -cs, sn)  # -R cos(w t): a sine whose derivative is R w sin(w t)
        z = (self.z0 + self.z_rate * t, self.z_rate, 0.0, 0.0, 0.0)
        p, v, a, j, s = zip(x, y, z)
        return FlatSample(p=(self.cx + p[0], self.cy + p[1], p[2]), v=v, a=a, jerk=j, snap=s,
                          psi=self.psi0 + self.psi_rate * t, psi_dot=self.psi_rate, psi_ddot=0.0)


class LissajousTrajectory(Trajectory):
    """Lissajous curve of §5.2 with the yaw tangent to the path and z steps.

    x = A sin(a c t + delta), y = B sin(b c t), z piecewise constant;
    psi = atan2(vy, vx) made continuous (unwrapped).

    Parameters
    ----------
    name : str
    duration : float
        s.
    A, B : float
        Amplitudes, m.
    a, b : float
        Frequencies at time scale 1, rad/s (the thesis: 2, 3).
    delta : float
        Phase of x, rad.
    time_scale : float
        c (> 0): the curve is flown at frequencies (a c, b c). c = 1 is the thesis' literal
        curve (max speed sqrt((A a)^2 + (B b)^2) = 25 m/s, ~6 g, not flyable).
    z_levels : sequence of float
        Altitudes, m; ``z_levels[i]`` from ``z_times[i-1]`` (inclusive).
    z_times : sequence of float
        Increasing step times, s.
    params : dict
        Scenario parameters reported by :meth:`params_dict`.

    Raises
    ------
    ValueError
        If the horizontal velocity (nearly) vanishes within [0, duration]: the tangent yaw is
        undefined there (happens e.g. for some delta).

    Notes
    -----
    The yaw value is the exact atan2(vy, vx) plus the multiple of 2 pi that puts it next to a
    continuous (np.unwrap) copy precomputed on a 1 ms grid at construction; its derivatives
    are analytic: psi' = (vx ay - vy ax) / (vx^2 + vy^2) and the derivative of that quotient.
    The z steps have zero derivatives (a step in the reference, as in Figure 5.9).
    """

    _GRID_DT = 1e-3

    def __init__(self, name: str, duration: float, A: float, B: float, a: float, b: float,
                 delta: float, time_scale: float, z_levels, z_times, params: dict) -> None:
        super().__init__(name, duration, params)
        self.A, self.B, self.delta = float(A), float(B), float(delta)
        self.wx, self.wy = float(a) * float(time_scale), float(b) * float(time_scale)
        self._z_levels = tuple(float(z) for z in z_levels)
        self._z_times = tuple(float(t) for t in z_times)
        if len(self._z_levels) != len(self._z_times) + 1:
            raise ValueError(f"{name}: z_levels needs one more entry than z_times, got "
                             f"{len(self._z_levels)} and {len(self._z_times)}")
        n = int(math.ceil(self.duration / self._GRID_DT)) + 1
        tg = np.linspace(0.0, self.duration, n)
        vx = self.A * self.wx * np.cos(self.wx * tg + self.delta)
        vy = self.B * self.wy * np.cos(self.wy * tg)
        speed = np.hypot(vx, vy)
        k = int(np.argmin(speed))
        if speed[k] < 1e-3 * max(float(speed.max()), 1e-300):
            raise ValueError(f"{name}: the horizontal velocity vanishes near t = {tg[k]:.3f} s "
                             "(tangent yaw undefined); change delta or the frequencies")
        self._tg = tg
        self._psi_grid = np.unwrap(np.arctan2(vy, vx))

    def z_steps(self) -> tuple:
        z = self._z_levels
        return tuple((t, z[i], z[i + 1]) for i, t in enumerate(self._z_times)
                     if 0.0 < t < self.duration and z[i + 1] != z[i])

    def _flat(self, t: float) -> FlatSample:
        arg = self.wx * t + self.delta
        x = _sine_jet(self.A, self.wx, math.sin(arg), math.cos(arg))
        y = _sine_jet(self.B, self.wy, math.sin(self.wy * t), math.cos(self.wy * t))
        (_, vx, axx, jx, _), (_, vy, ayy, jy, _) = x, y
        z = _piecewise(t, self._z_times, self._z_levels)
        raw = math.atan2(vy, vx)
        near = float(np.interp(t, self._tg, self._psi_grid))
        psi = raw + 2.0 * math.pi * round((near - raw) / (2.0 * math.pi))
        num, den = vx * ayy - vy * axx, vx * vx + vy * vy
        psi_d = num / den
        psi_dd = (vx * jy - vy * jx) / den - 2.0 * psi_d * (vx * axx + vy * ayy) / den
        return FlatSample(p=(x[0], y[0], z), v=(vx, vy, 0.0), a=(axx, ayy, 0.0), jerk=(jx, jy, 0.0),
                          snap=(x[4], y[4], 0.0), psi=psi, psi_dot=psi_d, psi_ddot=psi_dd)


#: Largest CSV reference file, bytes (checked before reading): 128 MiB, about 1.3 million rows
#: of five 17-digit numbers.
MAX_CSV_BYTES = 128 * 2**20
#: Most data rows of a CSV reference: 1,000,000, i.e. 2.8 hours at 100 Hz (longer than any
#: battery), and about 150 MB for the interpolation table (n x 18 float64).
MAX_CSV_ROWS = 1_000_000


class CsvTrajectory(Trajectory):
    """A user reference from a CSV file with columns t, x, y, z, psi.

    Parameters
    ----------
    path : str or path-like
        CSV file: one sample per line, ``t, x, y, z, psi`` (s, m ENU, rad). An optional header
        line (any first line that is not all numbers, with 5 fields) is skipped; blank lines
        are ignored. t strictly increasing, at least 2 rows, all values finite. psi may be
        wrapped (e.g. to (-pi, pi] as logged): it is unwrapped along the file (``np.unwrap``),
        so a jump of more than pi between two samples is read as the shorter turn.

    Raises
    ------
    ValueError
        Unreadable or missing file, wrong column count, a non-number or non-finite value, t
        not strictly increasing (message with the line number), fewer than 2 rows, a last
        t <= 0, or a file beyond the limits :data:`MAX_CSV_BYTES` (128 MiB) or
        :data:`MAX_CSV_ROWS` (1,000,000 data rows).

    Notes
    -----
    Positions and psi are linearly interpolated between samples. Velocity, acceleration, jerk,
    snap and the psi derivatives are repeated finite differences of the samples
    (``np.gradient``, second order inside, first order at the ends), linearly interpolated;
    they amplify noise, so give smooth, densely sampled data if you use :meth:`full`. Every
    quantity is held constant before the first and after the last sample; ``duration`` is the
    last t.
    """

    _NCOL = 5

    def __init__(self, path) -> None:
        self.path = Path(path)
        tk, data = self._read(self.path)  # (n,), (n, 4): x, y, z, psi
        super().__init__("csv", float(tk[-1]),
                         {"path": str(self.path), "rows": len(tk), "t_first": float(tk[0]),
                          "t_last": float(tk[-1])})
        data[:, 3] = np.unwrap(data[:, 3])
        derivs = [data]
        for _ in range(4):  # v, a, jerk, snap (psi_dot, psi_ddot from the first two)
            derivs.append(np.gradient(derivs[-1], tk, axis=0))
        P, V, A, J, S = (d[:, :3] for d in derivs)
        psi, psi_d, psi_dd = (d[:, 3] for d in derivs[:3])
        self._tk = tk
        self._table = np.column_stack([P, V, A, J, S, psi, psi_d, psi_dd])  # (n, 18)

    @classmethod
    def _read(cls, path: Path) -> tuple[np.ndarray, np.ndarray]:
        """(t (n,), rows (n, 4)) of a CSV reference, checked (see the class docstring).

        Bounded and vectorised: the size is checked before reading (:data:`MAX_CSV_BYTES`),
        the row count before parsing (:data:`MAX_CSV_ROWS`); numpy parses the numbers and
        checks finiteness and monotonic t on whole columns. Only a file numpy cannot parse
        (a non-number, a changing column count) is read again line by line, to name the
        first bad line exactly.
        """
        try:
            size = path.stat().st_size
            if size > MAX_CSV_BYTES:
                raise ValueError(f"{path}: {size / 2**20:.1f} MiB is larger than the "
                                 f"{MAX_CSV_BYTES // 2**20} MiB a CSV reference may have "
                                 f"(MAX_CSV_BYTES; thin the samples, e.g. to 100 Hz)")
            text = path.read_bytes().decode("utf-8-sig")
        except (OSError, UnicodeDecodeError) as e:
            raise ValueError(f"cannot read CSV reference {str(path)!r}: {e}") from None
        lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
        kept = [i for i, ln in enumerate(lines) if ln.replace(",", "").strip()]  # not blank
        if kept:
            head = next(csv.reader([lines[kept[0]]]))
            if len(head) != cls._NCOL:
                raise ValueError(f"{path}:{kept[0] + 1}: expected {cls._NCOL} columns "
                                 f"(t, x, y, z, psi), got {len(head)}")
            try:
                [float(f) for f in head]
            except ValueError:
                kept = kept[1:]  # a header line
        if len(kept) > MAX_CSV_ROWS:
            raise ValueError(f"{path}: {len(kept)} data rows, more than the {MAX_CSV_ROWS} a CSV "
                             f"reference may have (MAX_CSV_ROWS; thin the samples, e.g. to 100 Hz)")
        if len(kept) < 2:
            raise ValueError(f"{path}: a CSV reference needs at least 2 data rows, got {len(kept)}")
        try:
            arr = np.loadtxt([lines[i] for i in kept], delimiter=",", dtype=np.float64, ndmin=2,
                             quotechar='"')
        except ValueError:
            arr = cls._read_lines(path, lines, kept)  # raises naming the first bad line
        if arr.shape[1] != cls._NCOL:
            raise ValueError(f"{path}:{kept[0] + 1}: expected {cls._NCOL} columns "
                             f"(t, x, y, z, psi), got {arr.shape[1]}")
        t = arr[:, 0]
        nonfinite = np.flatnonzero(~np.isfinite(arr).all(axis=1))
        backwards = np.flatnonzero(~(np.diff(t) > 0.0)) + 1
        first_nf = int(nonfinite[0]) if nonfinite.size else len(t)
        first_bw = int(backwards[0]) if backwards.size else len(t)
        if first_nf < len(t) and first_nf <= first_bw:
            ln = kept[first_nf]
            raise ValueError(f"{path}:{ln + 1}: non-finite value in "
                             f"{next(csv.reader([lines[ln]]))!r}")
        if first_bw < len(t):
            raise ValueError(f"{path}:{kept[first_bw] + 1}: t = {float(t[first_bw])!r} is not "
                             f"greater than the previous t = {float(t[first_bw - 1])!r} "
                             f"(t must be strictly increasing)")
        if not t[-1] > 0.0:
            raise ValueError(f"{path}: the last t must be > 0 (it is the duration), got "
                             f"{float(t[-1])!r}")
        return np.ascontiguousarray(t), np.ascontiguousarray(arr[:, 1:])

    @classmethod
    def _read_lines(cls, path: Path, lines: list, kept: list) -> np.ndarray:
        """The slow path for what numpy cannot parse: each kept line with Python's csv and
        float; raises for the first line with the wrong column count or a non-number."""
        out = np.empty((len(kept), cls._NCOL))
        for k, i in enumerate(kept):
            fields = next(csv.reader([lines[i]]))
            if len(fields) != cls._NCOL:
                raise ValueError(f"{path}:{i + 1}: expected {cls._NCOL} columns (t, x, y, z, psi), "
                                 f"got {len(fields)}")
            try:
                out[k] = [float(f) for f in fields]
            except ValueError:
                raise ValueError(f"{path}:{i + 1}: not a number in {fields!r}") from None
        return out

    def _flat(self, t: float) -> FlatSample:
        tk = self._tk
        i = min(max(int(np.searchsorted(tk, t, side="right")) - 1, 0), len(tk) - 2)
        w = min(max((t - tk[i]) / (tk[i + 1] - tk[i]), 0.0), 1.0)
        r = ((1.0 - w) * self._table[i] + w * self._table[i + 1]).tolist()
        return FlatSample(p=r[0:3], v=r[3:6], a=r[6:9], jerk=r[9:12], snap=r[12:15],
                          psi=r[15], psi_dot=r[16], psi_ddot=r[17])


# -- scenarios -----------------------------------------------------------------------

SCENARIOS: tuple[str, ...] = ("hover", "step", "circle", "circle-tangent", "helix", "lissajous")

_CIRCLE = {"cx": 0.0, "cy": 0.0, "radius": 5.0, "period": 20.0, "z0": 2.0}
_DEFAULTS: dict[str, dict] = {
    "hover": {"x0": 0.0, "y0": 0.0, "z0": 2.0, "psi0": 0.0, "duration": 10.0},
    "step": {"x0": 0.0, "y0": 0.0, "z0": 2.0, "psi0": 0.0, "x1": 1.0, "y1": 1.0, "z1": 3.0,
             "psi1": math.pi / 2, "t_step": 1.0, "t_yaw": 5.0, "duration": 10.0},
    "circle": {**_CIRCLE, "psi0": 0.0, "duration": 20.0},
    "circle-tangent": {**_CIRCLE, "duration": 20.0},
    "helix": {"cx": 0.0, "cy": 0.0, "radius": 5.0, "turns": 3.0, "z0": 1.0, "z1": 10.0,
              "yaw_turns": 6.0, "duration": 60.0},
    "lissajous": {"A": 10.0, "B": 5.0, "a": 2.0, "b": 3.0, "delta": 0.0, "time_scale": 0.2,
                  "z_levels": (0.0, 4.0, 8.0), "z_times": (10.0, 20.0), "duration": 30.0},
}
assert tuple(_DEFAULTS) == SCENARIOS

#: Parameters that must be > 0.
_POSITIVE = frozenset({"radius", "period", "turns", "duration", "A", "B", "a", "b", "time_scale"})


def _build(name: str, q: dict) -> Trajectory:
    """The trajectory of scenario ``name`` with validated parameters ``q``."""
    T = q["duration"]
    if name == "hover":
        return SetpointTrajectory(name, T, [(q["x0"], q["y0"], q["z0"])], (), [q["psi0"]], (), q)
    if name == "step":
        return SetpointTrajectory(name, T, [(q["x0"], q["y0"], q["z0"]), (q["x1"], q["y1"], q["z1"])],
                                  (q["t_step"],), [q["psi0"], q["psi1"]], (q["t_yaw"],), q)
    if name == "circle":
        w = 2.0 * math.pi / q["period"]
        return CircleTrajectory(name, T, (q["cx"], q["cy"]), q["radius"], w, q["z0"], 0.0,
                                q["psi0"], 0.0, q)
    if name == "circle-tangent":
        w = 2.0 * math.pi / q["period"]
        return CircleTrajectory(name, T, (q["cx"], q["cy"]), q["radius"], w, q["z0"], 0.0,
                                0.0, w, q)
    if name == "helix":
        return CircleTrajectory(name, T, (q["cx"], q["cy"]), q["radius"], 2.0 * math.pi * q["turns"] / T,
                                q["z0"], (q["z1"] - q["z0"]) / T, 0.0,
                                2.0 * math.pi * q["yaw_turns"] / T, q)
    return LissajousTrajectory(name, T, q["A"], q["B"], q["a"], q["b"], q["delta"], q["time_scale"],
                               q["z_levels"], q["z_times"], q)


def _number(name: str, key: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: {key} must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{name}: {key} must be finite, got {v!r}")
    if key in _POSITIVE and not v > 0.0:
        raise ValueError(f"{name}: {key} must be > 0, got {v!r}")
    return v


def _validate(name: str, key: str, default, v):
    """An override ``v`` for ``key`` checked against the type of its default."""
    if not isinstance(default, tuple):
        return _number(name, key, v)
    if isinstance(v, (str, bytes)) or not hasattr(v, "__iter__"):
        raise ValueError(f"{name}: {key} must be a sequence of numbers, got {v!r}")
    vals = tuple(_number(name, key, x) for x in v)
    if key == "z_times" and any(b <= a for a, b in zip(vals, vals[1:])):
        raise ValueError(f"{name}: z_times must be strictly increasing, got {list(vals)}")
    return vals


def scenario_defaults(name: str) -> dict:
    """Default parameters of scenario ``name`` (a fresh copy; times s, lengths m, angles rad).

    Raises
    ------
    ValueError
        Unknown scenario.
    """
    if name not in _DEFAULTS:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    return dict(_DEFAULTS[name])


def make_scenario(name: str, **overrides) -> Trajectory:
    """Build the reference trajectory of a thesis scenario (table in the module docstring).

    Parameters
    ----------
    name : str
        One of :data:`SCENARIOS`.
    **overrides
        Any parameter of :func:`scenario_defaults` (name), e.g. ``radius=3.0`` or
        ``z_levels=(0, 2, 4)``.

    Returns
    -------
    Trajectory

    Raises
    ------
    ValueError
        Unknown scenario, unknown parameter, or an invalid value (non-number, non-finite, a
        length/period/duration/time scale <= 0, z_times not increasing, z_levels not one longer
        than z_times, a Lissajous whose velocity vanishes); the message names it.
    """
    q = scenario_defaults(name)
    unknown = sorted(set(overrides) - set(q))
    if unknown:
        raise ValueError(f"{name}: unknown parameter(s) {unknown}; known: {sorted(q)}")
    for key, v in overrides.items():
        q[key] = _validate(name, key, q[key], v)
    return _build(name, q)
