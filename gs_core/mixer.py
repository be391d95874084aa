"""The mixer: the core's input u = (u1, u2, u3, u4) to the four rotor forces F (N), by inverting
the thesis' input map (4.3), with per-motor limits and a normalised motor command.

(4.3), with C the force-to-moment factor (rotor torque T_i = C F_i, ``Params.c_moment``)::

    u1 = (F1 + F2 + F3 + F4) / m            thrust / mass, m/s^2
    u2 = l (-F1 - F2 + F3 + F4) / I1        pitch angular acceleration, rad/s^2
    u3 = l (-F1 + F2 + F3 - F4) / I2        roll angular acceleration
    u4 = C ( F1 - F2 + F3 - F4) / I3        yaw angular acceleration

Motor order and spin directions (what the signs of (4.3) mean in the model's body FLU axes)
-------------------------------------------------------------------------------------------
A rotor at body position (x_i, y_i) pushing F_i along +z_b gives the moments
M_x = y_i F_i (roll, about +x_b forward) and M_y = -x_i F_i (pitch, about +y_b left; positive
pitch tilts the thrust towards +x, docs/design.md §Conventions). Matching the signs of u2 and u3::

              +x_b (forward)
                  ^
       rotor 2    |    rotor 1          rotor 1  front right  (+l, -l)  CW  seen from above
       (CCW)  \\   |   /  (CW)            rotor 2  front left   (+l, +l)  CCW
               \\  |  /                   rotor 3  rear left    (-l, +l)  CW
    +y_b <------- o                      rotor 4  rear right   (-l, -l)  CCW
   (left)      /     \\
              /       \\                 (l is half the distance between adjacent rotors,
       rotor 3         rotor 4           the arm is l sqrt(2): an "X" frame)
       (CW)            (CCW)

Yaw: a rotor's drag torque on the body opposes the rotor's spin, so a rotor turning clockwise
seen from above (angular velocity along -z_b) pushes the body counter-clockwise (+z_b, +psi).
u4 has +F1 and +F3: rotors 1 and 3 (one diagonal) spin CW, rotors 2 and 4 CCW - the thesis'
"two rotors opposite to each other rotate clockwise".

Compared with the PX4 / ArduPilot "Quad X" (motor 1 front right CCW, 2 rear left CCW,
3 front left CW, 4 rear right CW): the positions map by :data:`QUAD_X_ORDER`
(``F[QUAD_X_ORDER]`` lists the forces in PX4/ArduPilot motor order) and every spin direction is
the opposite. An airframe built for PX4/ArduPilot therefore needs ``reverse_spin=True`` (the
yaw row of (4.3) negated); the thesis' own frame uses the default.

Saturation priority (each F_i limited to [f_min, f_max])
--------------------------------------------------------
A command whose exact inverse fits is delivered exactly. Otherwise, in this order of priority:

1. Collective: the commanded thrust per motor T = m u1 / 4 is first clipped to [f_min, f_max].
2. Roll and pitch are kept. Their force pattern D has D1 = -D3 and D2 = -D4, so each diagonal
   pair must span 2 |D1| (2 |D2|) within f_max - f_min; only if it cannot is D scaled down
   (``rp_scale``, roll : pitch ratio kept). Then the collective is shifted by the smallest
   amount (``thrust_shift``) that lets T + D (+ any part of the commanded yaw) fit: thrust gives
   way to roll/pitch only where it must, as in PX4's airmode for roll and pitch.
3. Yaw is given up first: with that collective, the largest part ``yaw_scale`` in [0, 1] of
   the yaw pattern (w, -w, w, -w) that fits is delivered; yaw never costs thrust, roll or pitch.

The result is continuous in u (each step is a clip of continuous quantities), so a slowly
growing command never makes the forces jump.

Why this order (PX4's ``ControlAllocationSequentialDesaturation`` and ArduPilot's
``AP_MotorsMatrix`` also sacrifice yaw first): roll and pitch keep the vehicle upright and are
how it translates; an error in thrust costs height for a moment and the altitude loop (the
integrator of the PI law) corrects it; yaw authority of a quadcopter is small (reaction torque
arm C against the rotor arm l: 0.05 m against 0.2 m here, and I3 = 2 I1) and a yaw error does
not endanger the flight. The input actually delivered is reported (:meth:`Mixer.mix`), so a
caller can see what was given up.

Force model and the normalised command (:meth:`Mixer.throttle`)
---------------------------------------------------------------
Rotor thrust F = k_f omega^2. The normalised motor command c in [0, 1] (DroneCAN RawCommand
c * 8191, PWM, DShot...) is modelled as in PX4's ``THR_MDL_FAC`` = k::

    F / f_full = (1 - k) c + k c^2

k = 1 (default): the command is linear in rotor speed omega (an ESC's duty cycle sets roughly
the speed), thrust quadratic in the command, c = sqrt(F / f_full). k = 0: the command is linear
in force. ``f_full`` is the thrust at full command (default ``f_max``).

Runtime module: numpy only, no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import Params

__all__ = ["Mixer", "MixResult", "QUAD_X_ORDER", "ROTOR_POSITIONS", "SPIN"]

#: Rotor positions (x, y) in body FLU in units of l (rotor i at row i - 1).
ROTOR_POSITIONS = ((1.0, -1.0), (1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0))
#: Spin seen from above of rotors 1..4 with the default ``reverse_spin=False``.
SPIN = ("CW", "CCW", "CW", "CCW")
#: Thesis rotor index (0-based) of PX4 / ArduPilot Quad X motors 1..4:
#: motor 1 front right = rotor 1, 2 rear left = rotor 3, 3 front left = rotor 2,
#: 4 rear right = rotor 4. The permutation is its own inverse.
QUAD_X_ORDER = (0, 2, 1, 3)

# the +-1 patterns of (4.3), rows: thrust, pitch, roll, yaw
_H = np.array([[1.0, 1.0, 1.0, 1.0],
               [-1.0, -1.0, 1.0, 1.0],
               [-1.0, 1.0, 1.0, -1.0],
               [1.0, -1.0, 1.0, -1.0]])


def _finite_vector(v, name: str) -> np.ndarray:
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of 4 numbers, got {v!r}") from None
    if a.shape != (4,):
        raise ValueError(f"{name} must have shape (4,), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} holds non-finite values: {a.tolist()}")
    return a


@dataclass(frozen=True)
class MixResult:
    """What :meth:`Mixer.mix` did.

    Attributes
    ----------
    forces : ndarray, shape (4,)
        Rotor forces F1..F4 within [f_min, f_max], N.
    u : ndarray, shape (4,)
        The input these forces deliver, (4.3) forward.
    thrust_shift : float
        Collective change per motor (N) made to fit roll/pitch (step 2), after the collective
        clip of step 1.
    rp_scale, yaw_scale : float
        Factors in [0, 1] applied to the roll/pitch and the yaw force patterns.
    saturated : bool
        True if anything was given up (collective clipped or shifted, a scale below 1).
    """

    forces: np.ndarray
    u: np.ndarray
    thrust_shift: float
    rp_scale: float
    yaw_scale: float
    saturated: bool


class Mixer:
    """u <-> rotor forces by (4.3), with per-motor limits and a normalised command.

    Parameters
    ----------
    params : Params
        m, l, I1, I2, I3 and c_moment (C of (4.3)) are used.
    f_min, f_max : float
        Per-motor force limits, N, 0 <= f_min < f_max. Default f_max: m g / 2, a
        thrust-to-weight ratio of 2, which matches the core's default u1_max = 2 g.
    reverse_spin : bool
        Negate the yaw row of (4.3): rotors 1 and 3 spin CCW (a PX4 / ArduPilot Quad X).
    thrust_model : float
        k of the force model F / f_full = (1 - k) c + k c^2, in [0, 1] (PX4's THR_MDL_FAC);
        1 = command linear in rotor speed (default), 0 = linear in force.
    f_full : float, optional
        Thrust at full command c = 1, N (default ``f_max``); must be >= f_max.

    Raises
    ------
    ValueError
        Invalid limits or model parameters.
    """

    def __init__(self, params: Params, f_min: float = 0.0, f_max: float | None = None, *,
                 reverse_spin: bool = False, thrust_model: float = 1.0,
                 f_full: float | None = None) -> None:
        p = params
        if f_max is None:
            f_max = 0.5 * p.m * p.g
        for name, v in (("f_min", f_min), ("f_max", f_max), ("thrust_model", thrust_model)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"mixer: {name} must be a finite number, got {v!r}")
        if not 0.0 <= f_min < f_max:
            raise ValueError(f"mixer: need 0 <= f_min < f_max, got f_min={f_min}, f_max={f_max}")
        if not 0.0 <= thrust_model <= 1.0:
            raise ValueError(f"mixer: thrust_model must be in [0, 1], got {thrust_model}")
        f_full = float(f_max) if f_full is None else f_full
        if isinstance(f_full, bool) or not isinstance(f_full, (int, float)) \
                or not math.isfinite(f_full) or f_full < f_max:
            raise ValueError(f"mixer: f_full must be a finite number >= f_max, got {f_full!r}")
        self.params = p
        self.f_min = float(f_min)
        self.f_max = float(f_max)
        self.f_full = float(f_full)
        self.thrust_model = float(thrust_model)
        self.reverse_spin = bool(reverse_spin)
        ysign = -1.0 if reverse_spin else 1.0
        gains = np.array([1.0 / p.m, p.l / p.I1, p.l / p.I2, ysign * p.c_moment / p.I3])
        #: forward map u = M F of (4.3), (4, 4)
        self.M = gains[:, None] * _H
        # H H^T = 4 I, so M^-1 = H^T diag(1 / gains) / 4: column j is the force pattern of u_j
        #: inverse map F = M_inv u, (4, 4)
        self.M_inv = _H.T / (4.0 * gains[None, :])
        for a in (self.M, self.M_inv):
            a.setflags(write=False)

    # -- maps ------------------------------------------------------------------
    @property
    def hover_forces(self) -> np.ndarray:
        """The forces that hover: m g / 4 each (u = (g, 0, 0, 0))."""
        return np.full(4, 0.25 * self.params.m * self.params.g)

    def authority(self, u1: float | None = None) -> tuple[float, float, float]:
        """Largest |u2|, |u3|, |u4| (rad/s^2) each axis alone gets at collective u1 (default g)
        without saturating: h / |pattern| with h the headroom of the collective to the nearer
        limit. Use it to choose the core's ``limits.u_ang_max`` inside what the rotors deliver
        (the observer predicts with the core's saturated u, not with the mixer's)."""
        p = self.params
        u1 = p.g if u1 is None else float(u1)
        t = float(self.M_inv[0, 0]) * u1
        h = max(0.0, min(t - self.f_min, self.f_max - t))
        a = [h / abs(float(self.M_inv[0, j])) for j in (1, 2, 3)]
        return a[0], a[1], a[2]

    def forces_unlimited(self, u) -> np.ndarray:
        """The exact inverse of (4.3), without limits (forces may be negative)."""
        return self.M_inv @ _finite_vector(u, "u")

    def u_of(self, F) -> np.ndarray:
        """The forward map (4.3): rotor forces F (4,) in N -> u (4,). No limits applied."""
        return self.M @ _finite_vector(F, "F")

    def forces(self, u) -> np.ndarray:
        """Rotor forces (4,) in [f_min, f_max] for u (4,), with the documented priority."""
        return self.mix(u).forces

    def mix(self, u) -> MixResult:
        """Rotor forces for u with the saturation priority of the module docstring.

        Raises
        ------
        ValueError
            u not of shape (4,) or not finite.
        """
        u = _finite_vector(u, "u")
        lo, hi = self.f_min, self.f_max
        Mi = self.M_inv
        t_cmd = float(Mi[0, 0] * u[0])               # m u1 / 4 per motor
        t = min(max(t_cmd, lo), hi)                  # 1. collective
        D = Mi[:, 1] * u[1] + Mi[:, 2] * u[2]        # roll + pitch pattern: D1 = -D3, D2 = -D4
        Y = Mi[:, 3] * u[3]                          # yaw pattern: (w, -w, w, -w)
        d1, d2, w = abs(float(D[0])), abs(float(D[1])), float(Y[0])
        # 2. roll/pitch: the spread of each diagonal pair (2 d1, 2 d2) must fit f_max - f_min;
        #    yaw moves both rotors of a pair together, so it cannot help that
        half = 0.5 * (hi - lo)
        big = max(d1, d2)
        rp_scale = 1.0 if big <= half else half / big
        h1 = max(0.0, half - rp_scale * d1)          # room of pair (1, 3) around the middle
        h2 = max(0.0, half - rp_scale * d2)          # room of pair (2, 4)
        mid = lo + half - t
        # with a collective shift s and a yaw force v = yaw_scale w (v between 0 and w):
        #   pair (1, 3): s + v in [mid - h1, mid + h1];  pair (2, 4): s - v in [mid - h2, mid + h2]
        v0, v1 = min(0.0, w), max(0.0, w)
        vf0, vf1 = max(v0, -0.5 * (h1 + h2)), min(v1, 0.5 * (h1 + h2))   # v with some s
        va = min(max(0.5 * (h2 - h1), vf0), vf1)
        s_lo = max(mid - h1 - va, mid - h2 + va)     # smallest feasible shift
        vb = min(max(0.5 * (h1 - h2), vf0), vf1)
        s_hi = min(mid + h1 - vb, mid + h2 + vb)     # largest feasible shift
        shift = min(max(0.0, s_lo), s_hi)            # the shift nearest to 0
        # 3. yaw: the most of w that fits with that shift
        v_lo = max(v0, mid - h1 - shift, shift - mid - h2)
        v_hi = min(v1, mid + h1 - shift, shift - mid + h2)
        if w > 0.0:
            v = max(min(w, v_hi), 0.0)
        elif w < 0.0:
            v = min(max(w, v_lo), 0.0)
        else:
            v = 0.0
        yaw_scale = 1.0 if w == 0.0 else min(max(v / w, 0.0), 1.0)
        sigma = Y / w if w != 0.0 else np.zeros(4)
        F = np.clip(t + shift + rp_scale * D + v * sigma, lo, hi)   # the clip removes rounding
        saturated = t != t_cmd or shift != 0.0 or rp_scale < 1.0 or yaw_scale < 1.0
        return MixResult(forces=F, u=self.M @ F, thrust_shift=shift, rp_scale=rp_scale,
                         yaw_scale=yaw_scale, saturated=bool(saturated))

    # -- motor command ---------------------------------------------------------
    def throttle(self, F) -> np.ndarray:
        """Normalised motor commands c in [0, 1] for rotor forces F (4,), N.

        Inverts F / f_full = (1 - k) c + k c^2 (k = ``thrust_model``). Forces outside
        [0, f_full] are clipped first (a command cannot be negative or above full).
        """
        F = _finite_vector(F, "F")
        x = np.clip(F / self.f_full, 0.0, 1.0)
        k = self.thrust_model
        if k == 0.0:
            return x
        if k == 1.0:
            return np.sqrt(x)
        a = 1.0 - k
        # the root of k c^2 + a c - x = 0 in [0, 1], written without cancellation
        return np.clip(2.0 * x / (a + np.sqrt(a * a + 4.0 * k * x)), 0.0, 1.0)

    def force_of_throttle(self, c) -> np.ndarray:
        """Rotor forces (4,), N, for normalised commands c (4,) (clipped to [0, 1])."""
        c = np.clip(_finite_vector(c, "c"), 0.0, 1.0)
        k = self.thrust_model
        return self.f_full * ((1.0 - k) * c + k * c * c)
