"""The one TOML configuration of everything a user tunes (docs/design.md §Conventions).

Tables and their defaults (the thesis' values where the thesis gives one)::

    [params]            # gs_core.params.Params, thesis Appendix A
    [design]
    control = "pi"      # "p" (§5.2, §5.4) or "pi" (§5.3, §5.5)
    dt = 0.01           # fixed step of the core, s (100 Hz)
    wx = 10.0           # Q = diag(wx, wy, wz, 1, 1, wpsi, 1, 1, 1, 1, 1, 1)   (5.1)
    wy = 10.0
    wz = 10.0
    wpsi = 10.0
    w_rest = 1.0        # the ones of (5.1)
    wu = [0.001, 0.001, 0.001, 0.001]   # R = diag(wu)                         (5.1)
    wu_profile = [0.001, 1.0, 1.0, 1.0]  # R of the profile model (thrust, theta_sp, phi_sp,
                                        # psi_sp): cheap attitude setpoints amplify the
                                        # measurement noise (docs/design.md)
    w_sigma = 1.0       # Q_sigma = w_sigma I4                                 (5.4)
    psi_tol = 0.5235987755982988        # sector width / switch tolerance, rad (pi/6)
    [observer]
    method = "place"    # "place" (pole placement, (2.4)) or "kalman" (steady-state Kalman gain, §6.5)
    factor = 0.4        # "place": observer poles at this multiple of the P design's closed-loop
                        # poles (continuous-time equivalent); < 1 = slower than the controller,
                        # which avoids peaking (docs/design.md)
    factor_profile = 2.0   # "place", profile model (vehicle flown through attitude setpoints):
                        # the same, faster than its soft controller: at 0.4 the estimate lagged
                        # the telemetry by 0.1 m on ArduCopter SITL (docs/design.md)
    meas_std = [0.02, 0.02, 0.02, 0.01]   # "kalman": measurement noise std (m, m, m, rad)
    accel_std = [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]   # "kalman": process noise std on the
                                          # accelerations (x, y, z m/s^2; theta, phi, psi rad/s^2)
    pos_std = [0.05, 0.05, 0.05, 0.05]    # "kalman": random walk of x, y, z (m), psi (rad) per
                                          # step: absorbs an initial offset in position instead of
                                          # in velocity and tilt (no peaking, see docs/design.md)
    [limits]
    u1_min = 0.0        # thrust / mass, m/s^2
    u1_max = 19.6       # 2 g
    u_ang_max = [20.0, 20.0, 10.0]        # |u2|, |u3|, |u4|, rad/s^2
    max_tilt = 0.6108652381980153         # rad (35 deg): thesis model, |theta|, |phi| of the
                                          # estimate kept within it by braking u2, u3; profile
                                          # model, |(theta_sp, phi_sp)| <= max_tilt;
                                          # inf: no tilt limit (gsq report, the thesis)
    max_yaw_offset = 0.5                  # profile model: |psi_sp - psi_ref| <= this, rad
    [schedule]
    scheduler = "sector"   # fixed | switch | sector | interp | exact
    switch_resolution = 0.017453292519943295   # grid of the "switch" table, rad (1 deg)
    hysteresis = 0.03      # "sector": keep a sector until psi is this far (rad) past its edge
    force = false          # allow a schedule whose worst yaw deviation exceeds delta_crit

Unknown keys and wrong types are refused with a ``ValueError`` naming the file, the table and
the key. :func:`load_toml` and :func:`from_table` are the one TOML loader and table check of
every configuration (this one, ``mavbridge.config``, ``sim.vehicle.config``,
``gs_core.vehicle_profile``); each keeps its own schema (its dataclass).
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from .params import Params

__all__ = ["DesignConfig", "ObserverConfig", "Limits", "ScheduleConfig", "Config", "SCHEDULERS",
           "load_toml", "check_table", "build", "from_table"]

SCHEDULERS = ("fixed", "switch", "sector", "interp", "exact")


def _num(name: str, v: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise ValueError(f"{name} must be > 0, got {v!r}")
    if nonneg and v < 0:
        raise ValueError(f"{name} must be >= 0, got {v!r}")
    return float(v)


def _vec(name: str, v: Any, n: int, *, positive: bool = False) -> tuple[float, ...]:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise ValueError(f"{name} must be a list of {n} numbers, got {v!r}")
    return tuple(_num(f"{name}[{i}]", x, positive=positive) for i, x in enumerate(v))


@dataclass(frozen=True)
class DesignConfig:
    """LQR design settings: Q, R of (5.1), Q_sigma of (5.4), the core's dt and psi_tol."""

    control: str = "pi"
    dt: float = 0.01
    wx: float = 10.0
    wy: float = 10.0
    wz: float = 10.0
    wpsi: float = 10.0
    w_rest: float = 1.0
    wu: tuple[float, float, float, float] = (0.001, 0.001, 0.001, 0.001)
    wu_profile: tuple[float, float, float, float] = (0.001, 1.0, 1.0, 1.0)
    w_sigma: float = 1.0
    psi_tol: float = math.pi / 6

    def __post_init__(self) -> None:
        if self.control not in ("p", "pi"):
            raise ValueError(f"design.control must be 'p' or 'pi', got {self.control!r}")
        for name in ("dt", "wx", "wy", "wz", "wpsi", "w_rest", "w_sigma", "psi_tol"):
            object.__setattr__(self, name, _num(f"design.{name}", getattr(self, name), positive=True))
        object.__setattr__(self, "wu", _vec("design.wu", self.wu, 4, positive=True))
        object.__setattr__(self, "wu_profile",
                           _vec("design.wu_profile", self.wu_profile, 4, positive=True))
        if self.psi_tol > 2 * math.pi:
            raise ValueError(f"design.psi_tol must be <= 2 pi, got {self.psi_tol}")

    @property
    def Q_diag(self) -> tuple[float, ...]:
        """Diagonal of Q in (5.1), state order of the model."""
        r = self.w_rest
        return (self.wx, self.wy, self.wz, r, r, self.wpsi, r, r, r, r, r, r)


@dataclass(frozen=True)
class ObserverConfig:
    """Observer gain design: steady-state Kalman gain (§6.5) or pole placement (observer (2.4))."""

    method: str = "place"
    factor: float = 0.4
    factor_profile: float = 2.0
    meas_std: tuple[float, float, float, float] = (0.02, 0.02, 0.02, 0.01)
    accel_std: tuple[float, ...] = (1.0, 1.0, 1.0, 2.0, 2.0, 2.0)
    pos_std: tuple[float, float, float, float] = (0.05, 0.05, 0.05, 0.05)

    def __post_init__(self) -> None:
        if self.method not in ("kalman", "place"):
            raise ValueError(f"observer.method must be 'kalman' or 'place', got {self.method!r}")
        object.__setattr__(self, "factor", _num("observer.factor", self.factor, positive=True))
        object.__setattr__(self, "factor_profile",
                           _num("observer.factor_profile", self.factor_profile, positive=True))
        object.__setattr__(self, "meas_std", _vec("observer.meas_std", self.meas_std, 4, positive=True))
        object.__setattr__(self, "accel_std", _vec("observer.accel_std", self.accel_std, 6, positive=True))
        object.__setattr__(self, "pos_std", _vec("observer.pos_std", self.pos_std, 4))
        if min(self.pos_std) < 0:
            raise ValueError(f"observer.pos_std must be >= 0, got {self.pos_std}")


@dataclass(frozen=True)
class Limits:
    """Input saturation: u1_min <= u1 <= u1_max, |u_i| <= u_ang_max[i-2] (§6.4), and the tilt
    limit (module docstring; docs/design.md, "Tilt limit")."""

    u1_min: float = 0.0
    u1_max: float = 19.6
    u_ang_max: tuple[float, float, float] = (20.0, 20.0, 10.0)
    max_tilt: float = math.radians(35.0)
    max_yaw_offset: float = 0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "u1_min", _num("limits.u1_min", self.u1_min, nonneg=True))
        object.__setattr__(self, "u1_max", _num("limits.u1_max", self.u1_max, positive=True))
        object.__setattr__(self, "u_ang_max", _vec("limits.u_ang_max", self.u_ang_max, 3, positive=True))
        t = self.max_tilt
        if isinstance(t, bool) or not isinstance(t, (int, float)) or math.isnan(t) \
                or not (0 < t < math.pi / 2 or t == math.inf):
            raise ValueError(f"limits.max_tilt must be in (0, pi/2) rad, or inf for no tilt limit "
                             f"(the thesis' model as printed), got {t!r}")
        object.__setattr__(self, "max_tilt", float(t))
        object.__setattr__(self, "max_yaw_offset",
                           _num("limits.max_yaw_offset", self.max_yaw_offset, positive=True))
        if self.u1_min >= self.u1_max:
            raise ValueError(f"limits.u1_min ({self.u1_min}) must be below limits.u1_max ({self.u1_max})")

    @property
    def lower(self) -> tuple[float, float, float, float]:
        a = self.u_ang_max
        return (self.u1_min, -a[0], -a[1], -a[2])

    @property
    def upper(self) -> tuple[float, float, float, float]:
        return (self.u1_max,) + tuple(self.u_ang_max)


@dataclass(frozen=True)
class ScheduleConfig:
    """Which scheduler the controller uses (docs/design.md §Schedulers)."""

    scheduler: str = "sector"
    switch_resolution: float = math.pi / 180
    hysteresis: float = 0.03
    force: bool = False

    def __post_init__(self) -> None:
        if self.scheduler not in SCHEDULERS:
            raise ValueError(f"schedule.scheduler must be one of {SCHEDULERS}, got {self.scheduler!r}")
        object.__setattr__(
            self, "switch_resolution",
            _num("schedule.switch_resolution", self.switch_resolution, positive=True))
        object.__setattr__(self, "hysteresis", _num("schedule.hysteresis", self.hysteresis, nonneg=True))
        if not isinstance(self.force, bool):
            raise ValueError(f"schedule.force must be true or false, got {self.force!r}")


def load_toml(path: str | Path) -> dict:
    """Read a TOML file; a missing or unreadable file or a syntax error is a ``ValueError``
    naming it. The one TOML reader of every configuration (core, bridge, vehicle, profile)."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ValueError(f"config file not found: {path}") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"config file {path} is not valid TOML: {e}") from None
    except OSError as e:
        raise ValueError(f"cannot read config file {path}: {e}") from None


def _where(source: str | Path | None) -> str:
    return "" if source is None else f"{source}: "


def check_table(sec: Any, klass: type, table: str, *, source: str | Path | None = None) -> dict:
    """Check one TOML table against a config dataclass' fields.

    Parameters
    ----------
    sec : Any
        The table as read (must be a dict).
    klass : type
        The dataclass whose fields are the table's keys (its schema).
    table : str
        Dotted table name for messages, e.g. ``"bridge"`` or ``"vehicle.limits"``.
    source : str or Path, optional
        The file it came from; named in every message.

    Returns
    -------
    dict
        ``sec`` itself.

    Raises
    ------
    ValueError
        If ``sec`` is not a table or holds a key that is not a field of ``klass``; the message
        names the file, the table and the keys.
    """
    if not isinstance(sec, dict):
        raise ValueError(f"{_where(source)}[{table}] must be a table")
    known = {f.name for f in fields(klass)}
    bad = sorted(set(sec) - known)
    if bad:
        raise ValueError(f"{_where(source)}unknown key(s) {bad} in [{table}]; known: {sorted(known)}")
    return sec


def build(klass: type, kw: dict, *, source: str | Path | None = None):
    """``klass(**kw)``; the dataclass' own checks (wrong types and values, naming
    ``table.key``) become a ``ValueError`` that also names the file."""
    try:
        return klass(**kw)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{_where(source)}{e}") from None


def from_table(klass: type, sec: Any, table: str, *, source: str | Path | None = None,
               base: dict | None = None):
    """A config dataclass from one TOML table: :func:`check_table`, then :func:`build` with the
    table's keys over ``base`` (default: the dataclass' own defaults)."""
    check_table(sec, klass, table, source=source)
    return build(klass, {**(base or {}), **sec}, source=source)


_SECTIONS = {
    "params": Params,
    "design": DesignConfig,
    "observer": ObserverConfig,
    "limits": Limits,
    "schedule": ScheduleConfig,
}


@dataclass(frozen=True)
class Config:
    """Everything the core's design and runtime need, with the thesis' defaults."""

    params: Params = field(default_factory=Params)
    design: DesignConfig = field(default_factory=DesignConfig)
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    limits: Limits = field(default_factory=Limits)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)

    @classmethod
    def from_dict(cls, d: dict, *, ignore: tuple[str, ...] = (),
                  source: str | Path | None = None) -> "Config":
        """Build from a dict of TOML tables. Tables named in ``ignore`` belong to other
        tools (e.g. ``[vehicle]``, ``[bridge]``) and are skipped; ``source`` (the file) is
        named in error messages."""
        unknown = sorted(set(d) - set(_SECTIONS) - set(ignore))
        if unknown:
            raise ValueError(f"{_where(source)}unknown config table(s) {unknown}; "
                             f"known: {sorted(_SECTIONS)}")
        return cls(**{name: from_table(klass, d.get(name, {}), name, source=source)
                      for name, klass in _SECTIONS.items()})

    @classmethod
    def from_toml(cls, path: str | Path, *, ignore: tuple[str, ...] = ()) -> "Config":
        """Load a TOML file; a missing file, a syntax error, an unknown key or a bad value is a
        clear ``ValueError`` naming the file."""
        return cls.from_dict(load_toml(path), ignore=ignore, source=path)

    def replace(self, **sections: dict) -> "Config":
        """A copy with some fields of some tables replaced, e.g. ``replace(design={"dt": 0.02})``."""
        kw = {}
        for name, changes in sections.items():
            if name not in _SECTIONS:
                raise ValueError(f"unknown config table {name!r}")
            kw[name] = dataclasses.replace(getattr(self, name), **changes)
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict:
        out = {}
        for name in _SECTIONS:
            d = dataclasses.asdict(getattr(self, name))
            out[name] = {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}
        return out
