"""Vehicle profiles: what the autopilot between the bridge and the motors does to a setpoint.

A vehicle flown through attitude setpoints (SET_ATTITUDE_TARGET) does not produce the angular
accelerations of the thesis' model (4.4) directly: its own attitude controller turns the
setpoint into an attitude after a lag and a delay, and its thrust path maps the normalised
thrust to a force (hover thrust, ArduCopter's angle boost). A :class:`VehicleProfile` holds that
inner-loop response, identified by ``gsq identify`` or written by hand, in one TOML table::

    [profile]
    name = "arducopter-sitl"
    source = "gsq identify ... (how these numbers were obtained)"
    hover_thrust = 0.39        # normalised thrust that holds altitude level (0..1)
    angle_boost = true         # the autopilot divides the thrust by cos(tilt of the target)
    drag = 0.0                 # linear drag / mass not in the params, 1/s (x, y, z alike)
    drag_quadratic = 0.0       # quadratic drag / mass, 1/m (optional, x, y, z alike)
    thrust_tau = 0.0           # first-order lag of the thrust response, s
    thrust_delay = 0.0         # transport delay of the thrust response, s
    [profile.roll]             # per axis: a'' = wn^2 (a_sp(t - delay) - a) - 2 zeta wn a'
    wn = 8.0                   # rad/s
    zeta = 0.9
    delay = 0.05               # s
    [profile.pitch]
    ...
    [profile.yaw]
    ...

Axes in the model frame (ENU/FLU, ZYX Euler angles): ``pitch`` is theta, ``roll`` is phi,
``yaw`` is psi; the response model is the same second-order lag with a transport delay on each.
A first-order lag with time constant tau is approximated by ``zeta = 1, wn = 2 / tau``.

Drag: the acceleration the airframe loses to drag beyond the params' linear k1..k3 is, per
axis of the *yaw frame* (world ENU turned by the yaw psi: forward, left, up),
``-(drag u + drag_quadratic u |u|)`` with ``u = Rz(-psi) v`` the velocity in that frame.
The yaw frame is the body frame at zero tilt: ArduPilot SITL applies its drag per body axis,
and a per-axis ``u |u|`` is not invariant under rotation, so world axes would make the drag
of a flight along a diagonal 29 % smaller than along an axis; the tilt (a few degrees in
tracking flight) is neglected. The linear term is the same in every frame.

Format: there is no version key; new keys are optional with a default that means "as
before", so older profiles load unchanged. ``drag_quadratic`` (added December 2026) defaults
to 0; :meth:`VehicleProfile.to_dict` leaves it out when it is 0, so a profile without it
serialises (and hashes into a gain table's metadata) exactly as before.

Pure data: no I/O but :meth:`VehicleProfile.from_toml` (stdlib ``tomllib``).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["AxisResponse", "VehicleProfile", "IDEAL", "resolve_profile", "shipped_profiles"]

_AXES = ("roll", "pitch", "yaw")


def _pos(name: str, v: Any, *, zero_ok: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
            or v < 0 or (v == 0 and not zero_ok):
        raise ValueError(f"profile.{name} must be a finite number {'>= 0' if zero_ok else '> 0'}, "
                         f"got {v!r}")
    return float(v)


@dataclass(frozen=True)
class AxisResponse:
    """Setpoint-to-angle response of one attitude axis.

    ``a'' = wn^2 (a_sp(t - delay) - a) - 2 zeta wn a'`` with ``a`` the angle (rad), ``a_sp`` the
    setpoint angle (rad).

    Attributes
    ----------
    wn : float
        Natural frequency, rad/s (> 0).
    zeta : float
        Damping ratio (> 0).
    delay : float
        Transport delay from the setpoint leaving the bridge to the response starting, s (>= 0).
    """

    wn: float
    zeta: float = 1.0
    delay: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "wn", _pos("wn", self.wn))
        object.__setattr__(self, "zeta", _pos("zeta", self.zeta))
        object.__setattr__(self, "delay", _pos("delay", self.delay, zero_ok=True))
        if self.delay > 2.0:
            raise ValueError(f"profile: an attitude delay of {self.delay} s is beyond 2 s")


@dataclass(frozen=True)
class VehicleProfile:
    """The inner loop of a vehicle flown through attitude setpoints (module docstring).

    Attributes
    ----------
    name : str
    hover_thrust : float
        Normalised thrust (0..1) that holds a level vehicle at constant height.
    angle_boost : bool
        The autopilot divides the commanded thrust by cos(tilt of the attitude target)
        (ArduCopter in GUIDED_NOGPS); the bridge then sends thrust * cos(tilt).
    drag : float
        Linear drag per unit mass the autopilot's airframe has beyond the params', 1/s.
    drag_quadratic : float
        Quadratic drag per unit mass, 1/m: ``drag_quadratic u |u|`` per axis of the yaw frame
        (module docstring); 0 (default) for a linear drag only.
    thrust_tau, thrust_delay : float
        First-order lag and transport delay of the thrust response, s.
    roll, pitch, yaw : AxisResponse
    source : str
        How the numbers were obtained (command, log), free text.
    fit : dict
        Goodness of the identification fit (e.g. rms residual per axis), free form.
    """

    name: str
    hover_thrust: float
    roll: AxisResponse
    pitch: AxisResponse
    yaw: AxisResponse
    angle_boost: bool = False
    drag: float = 0.0
    drag_quadratic: float = 0.0
    thrust_tau: float = 0.0
    thrust_delay: float = 0.0
    source: str = ""
    fit: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError("profile.name must be a non-empty string")
        h = self.hover_thrust
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not 0 < h < 1:
            raise ValueError(f"profile.hover_thrust must be in (0, 1), got {h!r}")
        object.__setattr__(self, "hover_thrust", float(h))
        if not isinstance(self.angle_boost, bool):
            raise ValueError(f"profile.angle_boost must be true or false, got {self.angle_boost!r}")
        for name in ("drag", "drag_quadratic", "thrust_tau", "thrust_delay"):
            object.__setattr__(self, name, _pos(name, getattr(self, name), zero_ok=True))
        for ax in _AXES:
            v = getattr(self, ax)
            if not isinstance(v, AxisResponse):
                raise ValueError(f"profile.{ax} must be an AxisResponse")
        if not isinstance(self.source, str) or not isinstance(self.fit, dict):
            raise ValueError("profile.source must be a string and profile.fit a table")

    @property
    def axes(self) -> tuple[AxisResponse, AxisResponse, AxisResponse]:
        """(pitch, roll, yaw): the model's Euler angle order (theta, phi, psi)."""
        return (self.pitch, self.roll, self.yaw)

    @property
    def max_delay(self) -> float:
        return max(self.roll.delay, self.pitch.delay, self.yaw.delay, self.thrust_delay)

    # -- TOML ------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: dict) -> "VehicleProfile":
        """From the ``[profile]`` table (a dict); unknown keys are a ``ValueError``."""
        from .config import check_table

        check_table(d, cls, "profile")
        missing = sorted({"name", "hover_thrust", *_AXES} - set(d))
        if missing:
            raise ValueError(f"[profile] lacks {missing}")
        kw = dict(d)
        for ax in _AXES:
            sub = kw[ax]
            if not isinstance(sub, dict):
                raise ValueError(f"[profile.{ax}] must be a table with wn, zeta, delay")
            bad = sorted(set(sub) - {"wn", "zeta", "delay"})
            if bad or "wn" not in sub:
                raise ValueError(f"[profile.{ax}] needs wn (and optionally zeta, delay); "
                                 f"unknown: {bad}")
            kw[ax] = AxisResponse(**sub)
        return cls(**kw)

    @classmethod
    def from_toml(cls, path: str | Path) -> "VehicleProfile":
        """Read the ``[profile]`` table of a TOML file (``ValueError`` naming the file)."""
        from .config import load_toml

        d = load_toml(path)
        if "profile" not in d:
            raise ValueError(f"{path}: no [profile] table")
        try:
            return cls.from_dict(d["profile"])
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None

    def to_dict(self) -> dict:
        """The ``[profile]`` table as a dict (TOML-writable: no None values; ``drag_quadratic``
        only when it is not 0, so that a linear-drag profile's table is as it always was)."""
        d = asdict(self)
        if d.get("drag_quadratic") == 0.0:
            del d["drag_quadratic"]
        return {k: v for k, v in d.items() if v is not None}


#: The built-in vehicle's ideal attitude loop (``sim.vehicle.attitude.AttitudeLoop`` defaults:
#: PD with rate feed-forward, wn 25 rad/s, zeta 0.8 roll/pitch, 12 rad/s / 0.9 yaw; the 20 ms
#: motor lag is not modelled), hover thrust 0.5 (``MPC_THR_HOVER`` of the PX4 personality).
IDEAL = VehicleProfile(name="ideal", hover_thrust=0.5,
                       roll=AxisResponse(25.0, 0.8), pitch=AxisResponse(25.0, 0.8),
                       yaw=AxisResponse(12.0, 0.9),
                       source="sim.vehicle.attitude.AttitudeLoop defaults (by construction)")


def shipped_profiles() -> list[str]:
    """Names of the profiles shipped in ``gs_core/profiles/*.toml`` (docs/identify.md), plus
    ``"ideal"`` (:data:`IDEAL`)."""
    from importlib import resources

    d = resources.files(__package__) / "profiles"
    names = [p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml")] if d.is_dir() else []
    return sorted(names + ["ideal"])


def resolve_profile(spec: str | Path) -> VehicleProfile:
    """A profile by shipped name (``--vehicle-profile arducopter-sitl``) or by TOML path.

    A ``spec`` that names an existing file, or ends in ``.toml``, is read as a file;
    otherwise it is looked up among :func:`shipped_profiles` (``"ideal"`` is :data:`IDEAL`).
    Unknown names are a ``ValueError`` listing the shipped ones.
    """
    from importlib import resources

    if isinstance(spec, Path) or str(spec).endswith(".toml") or Path(str(spec)).is_file():
        p = Path(spec)
        if not p.is_file():
            raise ValueError(f"vehicle profile file not found: {p}")
        return VehicleProfile.from_toml(p)
    name = str(spec)
    if name == "ideal":
        return IDEAL
    res = resources.files(__package__) / "profiles" / f"{name}.toml"
    if "/" in name or "\\" in name or not res.is_file():
        raise ValueError(f"unknown vehicle profile {name!r}: not a file, and not one of the "
                         f"shipped profiles {shipped_profiles()}")
    with resources.as_file(res) as path:
        return VehicleProfile.from_toml(path)
