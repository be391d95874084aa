"""The spec of ``gsq sweep``: parameter grids and seeded random distributions over the options
of ``gsq simulate``, expanded into cases (one ``gsq simulate`` command line each).

A spec is a TOML file (docs/sweep.md)::

    [sweep]
    seed = 1              # seed of the random draws (default 0)
    repeat = 4            # random draws per grid point (default 1)

    [fixed]               # one value for every case
    scenario = "lissajous"
    duration = 30

    [grid]                # every combination (lists)
    scheduler = ["sector", "interp"]
    psi_tol = [0.5236, 0.2618]

    [random]              # drawn per case from the seeded generator
    wind_x = { dist = "uniform", low = -1.0, high = 1.0 }
    mass_error = { dist = "normal", mean = 0.0, std = 0.05 }
    x_hat_error_pos = { dist = "choice", values = [0.0, 0.5] }

    [success]             # a run succeeds when it did not diverge and every metric <= its bound
    rmse_pos_m = 0.5

    [plot]                # heat maps over two parameters, the worst cases listed
    x = "psi_tol"
    y = "wind_x"
    bins = 6
    worst = 10

Parameters are the long options of ``gsq simulate`` with ``_`` for ``-`` (``psi_tol``,
``plant_rate``, ``feedforward`` true/false, ``vehicle_profile``, ...), read from its parser so
that every option it takes can be swept, plus components of its vector options:
``noise_pos``, ``noise_yaw`` (``--noise``), ``wind_x``, ``wind_y``, ``wind_z`` (``--wind``),
``x_hat_error_pos``, ``x_hat_error_yaw`` (``--x-hat-error``), ``mass_error``,
``inertia_error``, ``drag_error`` (``--model-error``) and ``set.KEY`` (``--set KEY=VALUE``,
a scenario parameter). Without a ``seed`` parameter every case gets its own noise seed,
drawn from the sweep's generator.

Distributions: ``uniform`` (low, high), ``normal`` (mean, std), ``lognormal`` (mean, sigma
of the log), ``integers`` (low, high: low <= n < high), ``choice`` (values). Draws: for each
grid point in order, ``repeat`` times, every random parameter in the order of the spec, from
``numpy.random.default_rng(seed)``: the same spec and seed give the same cases.

Pure: no I/O beyond reading the spec file; errors are :class:`SpecError` (a ``ValueError``).
"""
from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["SpecError", "Spec", "Case", "load_spec", "parse_spec", "parameters"]

#: options of gsq simulate that are about output, not the run
_NOT_SWEPT = ("json", "plot", "quiet", "overrides", "noise", "wind", "x_hat_error",
              "model_error", "help")
#: component parameters: name -> (option, index, count)
_COMPONENTS = {
    "noise_pos": ("--noise", 0, 2), "noise_yaw": ("--noise", 1, 2),
    "wind_x": ("--wind", 0, 3), "wind_y": ("--wind", 1, 3), "wind_z": ("--wind", 2, 3),
    "x_hat_error_pos": ("--x-hat-error", 0, 2), "x_hat_error_yaw": ("--x-hat-error", 1, 2),
}
_MODEL_ERROR = {"mass_error": "mass", "inertia_error": "inertia", "drag_error": "drag"}
_SECTIONS = ("sweep", "fixed", "grid", "random", "success", "plot")
_DISTS = {"uniform": ("low", "high"), "normal": ("mean", "std"), "lognormal": ("mean", "sigma"),
          "integers": ("low", "high"), "choice": ("values",)}
#: largest number of cases a spec may expand to
MAX_CASES = 1_000_000


class SpecError(ValueError):
    """A spec that cannot be run (the message says where and why)."""


@dataclass(frozen=True)
class Param:
    """One sweepable parameter: ``kind`` float, int, str, bool or scenario (a TOML value)."""

    name: str
    kind: str
    choices: tuple | None = None
    flag: str = ""


@functools.lru_cache(maxsize=1)
def parameters() -> dict[str, Param]:
    """Every sweepable parameter by name (from the ``gsq simulate`` parser, module docstring)."""
    import argparse

    from tools import cmd_simulate

    sub = argparse.ArgumentParser().add_subparsers()
    cmd_simulate.register(sub)
    sim = sub.choices["simulate"]
    out: dict[str, Param] = {}
    for a in sim._actions:
        if not a.option_strings or a.dest in _NOT_SWEPT:
            continue
        if isinstance(a, argparse._StoreTrueAction):
            kind = "bool"
        elif a.type is float:
            kind = "float"
        elif a.type is int:
            kind = "int"
        else:
            kind = "str"
        out[a.dest] = Param(a.dest, kind, tuple(a.choices) if a.choices else None,
                            a.option_strings[-1])
    for name in (*_COMPONENTS, *_MODEL_ERROR):
        out[name] = Param(name, "float")
    return out


@dataclass(frozen=True)
class Case:
    """One run: its parameters (name -> value) and the ``gsq simulate`` arguments they make."""

    index: int
    params: dict
    argv: tuple

    @property
    def key(self) -> str:
        """Hash of the case (its ``gsq simulate`` arguments): what a resumed sweep looks up."""
        return hashlib.sha256(json.dumps(list(self.argv)).encode()).hexdigest()[:16]

    @property
    def command(self) -> str:
        """The command line that reproduces this run."""
        import shlex

        return "gsq simulate " + " ".join(shlex.quote(a) for a in self.argv)


@dataclass
class Spec:
    """A parsed spec (module docstring)."""

    seed: int
    repeat: int
    fixed: dict
    grid: dict
    random: dict
    success: dict
    plot: dict
    names: list = field(default_factory=list)  # every parameter, in spec order

    @property
    def n_cases(self) -> int:
        return math.prod(len(v) for v in self.grid.values()) * self.repeat

    def cases(self) -> list[Case]:
        """Every case, in order (module docstring: the draws)."""
        rng = np.random.default_rng(self.seed)
        own_seed = "seed" not in self.names
        out = []
        keys = list(self.grid)
        for combo in itertools.product(*(self.grid[k] for k in keys)):
            for _ in range(self.repeat):
                params = dict(self.fixed)
                params.update(zip(keys, combo))
                for name, (dist, args) in self.random.items():
                    params[name] = _draw(rng, dist, args)
                if own_seed:
                    params["seed"] = int(rng.integers(0, 2 ** 31 - 1))
                out.append(Case(len(out), params, _argv(params)))
        return out


def load_spec(path: str | Path) -> Spec:
    """Read and check a spec file (:class:`SpecError` on any problem)."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            d = tomllib.load(fh)
    except FileNotFoundError:
        raise SpecError(f"spec file not found: {path}") from None
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"spec {path} is not valid TOML: {e}") from None
    return parse_spec(d, where=str(path))


def parse_spec(d: dict, where: str = "spec") -> Spec:
    """Check a spec given as a dict (as TOML reads it)."""
    unknown = sorted(set(d) - set(_SECTIONS))
    if unknown:
        raise SpecError(f"{where}: unknown section(s) {unknown}; known: {list(_SECTIONS)}")
    for s in _SECTIONS:
        if not isinstance(d.get(s, {}), dict):
            raise SpecError(f"{where}: [{s}] must be a table")
    known = dict(parameters())
    sw = dict(d.get("sweep", {}))
    seed = sw.pop("seed", 0)
    repeat = sw.pop("repeat", 1)
    if sw:
        raise SpecError(f"{where}: unknown [sweep] key(s) {sorted(sw)}; known: seed, repeat")
    for name, v, lo in (("seed", seed, 0), ("repeat", repeat, 1)):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise SpecError(f"{where}: [sweep] {name} must be an integer >= {lo}, got {v!r}")
    seen: dict[str, str] = {}

    def check_name(name: str, section: str) -> Param:
        if name in seen:
            raise SpecError(f"{where}: parameter {name!r} is in both [{seen[name]}] and [{section}]")
        seen[name] = section
        if name.startswith("set.") and len(name) > 4:
            return Param(name, "scenario")
        if name not in known:
            raise SpecError(f"{where}: [{section}] unknown parameter {name!r}; known: "
                            f"{', '.join(sorted(known))}, set.KEY (a scenario parameter)")
        return known[name]

    fixed = {}
    for name, v in d.get("fixed", {}).items():
        fixed[name] = _value(check_name(name, "fixed"), v, f"{where}: [fixed] {name}")
    grid = {}
    for name, vs in d.get("grid", {}).items():
        p = check_name(name, "grid")
        if not isinstance(vs, list) or not vs:
            raise SpecError(f"{where}: [grid] {name} must be a non-empty list, got {vs!r}")
        grid[name] = [_value(p, v, f"{where}: [grid] {name}") for v in vs]
    random = {}
    for name, v in d.get("random", {}).items():
        p = check_name(name, "random")
        random[name] = _dist(p, v, f"{where}: [random] {name}")
    success = {}
    for name, v in d.get("success", {}).items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SpecError(f"{where}: [success] {name} must be a number (the largest value "
                            f"allowed), got {v!r}")
        if name not in SUCCESS_METRICS:
            raise SpecError(f"{where}: [success] unknown metric {name!r}; known: "
                            f"{', '.join(SUCCESS_METRICS)}")
        success[name] = float(v)
    plot = _plot(dict(d.get("plot", {})), list(seen), where)
    spec = Spec(seed, repeat, fixed, grid, random, success, plot, list(seen))
    if spec.n_cases > MAX_CASES:
        raise SpecError(f"{where}: {spec.n_cases} cases, more than {MAX_CASES}")
    return spec


#: metrics a [success] bound may name (scalars of gsq simulate's metrics; ``tilt_oscillation``
#: is the verdict, true counting as 1: a bound of 0 asks for no sustained oscillation of the
#: tilt command, and a run without a verdict, shorter than two windows, fails it)
SUCCESS_METRICS = ("rmse_pos_m", "rmse_x_m", "rmse_y_m", "rmse_z_m", "rmse_yaw_rad",
                   "max_pos_err_m", "lag_m", "final_pos_err_m", "final_yaw_err_rad",
                   "max_tilt_deg", "switches", "observer_err_at_3s", "tilt_oscillation",
                   "tilt_oscillation_amp_deg")


def _plot(d: dict, names: list, where: str) -> dict:
    out = {"x": None, "y": None, "bins": 6, "worst": 10}
    for k, v in d.items():
        if k not in out:
            raise SpecError(f"{where}: unknown [plot] key {k!r}; known: x, y, bins, worst")
        if k in ("x", "y"):
            if v not in names:
                raise SpecError(f"{where}: [plot] {k} = {v!r} is not a parameter of the spec "
                                f"({', '.join(names) or 'none'})")
        elif isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise SpecError(f"{where}: [plot] {k} must be an integer >= 1, got {v!r}")
        out[k] = v
    if (out["x"] is None) != (out["y"] is None):
        raise SpecError(f"{where}: [plot] needs both x and y (or neither)")
    if out["x"] is not None and out["x"] == out["y"]:
        raise SpecError(f"{where}: [plot] x and y must be two different parameters")
    return out


def _value(p: Param, v, where: str):
    """A checked value of parameter ``p``."""
    if p.kind == "scenario":
        if isinstance(v, dict):
            raise SpecError(f"{where}: a scenario parameter is a number, string or list")
        return v
    if p.kind == "bool":
        if not isinstance(v, bool):
            raise SpecError(f"{where}: must be true or false, got {v!r}")
        return v
    if p.kind in ("float", "int"):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SpecError(f"{where}: must be a finite number, got {v!r}")
        if p.kind == "int":
            if float(v) != int(v):
                raise SpecError(f"{where}: must be an integer, got {v!r}")
            return int(v)
        return float(v)
    if not isinstance(v, str):
        raise SpecError(f"{where}: must be a string, got {v!r}")
    if p.choices is not None and v not in p.choices:
        raise SpecError(f"{where}: {v!r} is not one of {', '.join(p.choices)}")
    return v


def _dist(p: Param, v, where: str) -> tuple[str, dict]:
    if not isinstance(v, dict) or "dist" not in v:
        raise SpecError(f"{where}: must be a table with dist = one of {', '.join(_DISTS)}")
    v = dict(v)
    dist = v.pop("dist")
    if dist not in _DISTS:
        raise SpecError(f"{where}: unknown dist {dist!r}; known: {', '.join(_DISTS)}")
    need = _DISTS[dist]
    if set(v) != set(need):
        raise SpecError(f"{where}: dist {dist!r} takes {', '.join(need)}, got {', '.join(v) or 'nothing'}")
    if dist == "choice":
        vals = v["values"]
        if not isinstance(vals, list) or not vals:
            raise SpecError(f"{where}: values must be a non-empty list")
        return dist, {"values": [_value(p, x, where) for x in vals]}
    if p.kind not in ("float", "int", "scenario"):
        raise SpecError(f"{where}: {p.name} is not a number; use dist = \"choice\"")
    args = {}
    for k in need:
        x = v[k]
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise SpecError(f"{where}: {k} must be a finite number, got {x!r}")
        args[k] = x
    a, b = (args[k] for k in need)
    if dist in ("uniform", "integers") and not a < b:
        raise SpecError(f"{where}: low must be < high, got {a!r}, {b!r}")
    if dist in ("normal", "lognormal") and b < 0:
        raise SpecError(f"{where}: {need[1]} must be >= 0, got {b!r}")
    if dist == "integers":
        if p.kind not in ("int", "scenario") or int(a) != a or int(b) != b:
            raise SpecError(f"{where}: integers needs an integer parameter and integer bounds")
    elif p.kind == "int":
        raise SpecError(f"{where}: {p.name} is an integer; use dist = \"integers\" or \"choice\"")
    return dist, args


def _draw(rng: np.random.Generator, dist: str, a: dict):
    if dist == "uniform":
        return float(rng.uniform(a["low"], a["high"]))
    if dist == "normal":
        return float(rng.normal(a["mean"], a["std"]))
    if dist == "lognormal":
        return float(rng.lognormal(a["mean"], a["sigma"]))
    if dist == "integers":
        return int(rng.integers(int(a["low"]), int(a["high"])))
    vals = a["values"]
    return vals[int(rng.integers(0, len(vals)))]


def _num(v) -> str:
    """A number as text that reads back to the same float (or int)."""
    return repr(float(v)) if isinstance(v, float) else str(v)


def _argv(params: dict) -> tuple:
    """The ``gsq simulate`` arguments of a case (options in a fixed order)."""
    known = parameters()
    argv: list[str] = []
    vectors: dict[str, list] = {}
    model_error = []
    sets = []
    for name in sorted(params):
        v = params[name]
        if name.startswith("set."):
            sets.append(f"{name[4:]}={_toml(v)}")
        elif name in _COMPONENTS:
            opt, i, n = _COMPONENTS[name]
            vectors.setdefault(opt, [0.0] * n)[i] = v
        elif name in _MODEL_ERROR:
            model_error.append(f"{_MODEL_ERROR[name]}={_num(v)}")
        else:
            p = known[name]
            if p.kind == "bool":
                if v:
                    argv.append(p.flag)
            else:
                argv.append(f"{p.flag}={_num(v) if p.kind in ('float', 'int') else v}")
    # OPT=VALUE: a value that starts with '-' is never taken for an option
    for opt in sorted(vectors):
        argv.append(f"{opt}=" + ",".join(_num(float(x)) for x in vectors[opt]))
    if model_error:
        argv.append("--model-error=" + ",".join(model_error))
    for s in sets:
        argv.append(f"--set={s}")
    return tuple(argv)


def _toml(v) -> str:
    """A scenario value as the TOML literal ``--set`` reads."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else "nan"
    if isinstance(v, list):
        return "[" + ",".join(_toml(x) for x in v) + "]"
    if isinstance(v, str):
        return json.dumps(v)
    return str(v)
