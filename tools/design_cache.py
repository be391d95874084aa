"""A cache of designed gain tables for the commands that design at start (``gsq fly``,
``gsq simulate``, ``gsq hil``).

Designing the table of a flight takes about 4 s before the first setpoint (importing
python-control and scipy.signal, about 2.3 s, and the LQR and observer designs of every
sector, about 1.8 s; docs/bridge.md). A table depends only on its inputs, so it is kept as a
gain-table file (:meth:`gs_core.table.GainTable.save`) under a key that hashes everything
the design reads:

- the whole configuration (:meth:`gs_core.config.Config.to_dict`: params, design, observer,
  limits, schedule), the sector width and the vehicle profile (its ``[profile]`` table);
- the source of every module of ``gs_core`` (a changed design code is a new key, as Numba
  keys its cache by the source), the table format version;
- the versions of numpy, scipy and python-control.

A hit loads the file (:meth:`GainTable.load` checks its content hash; an unreadable or
corrupt entry is designed again and replaced). Entries are written to a temporary name and
renamed into place, so concurrent commands never read half a file.

Where: ``$GSQ_CACHE_DIR`` if set (an empty value switches the cache off), else
``$XDG_CACHE_HOME/gsq/tables``, else ``~/.cache/gsq/tables``. ``--no-design-cache`` on the
command line switches it off for one run. A cache that cannot be written (read-only home)
is skipped silently: the command designs as it would without one. I/O lives here, never in
``gs_core``.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

__all__ = ["cache_dir", "design_key", "cached_table"]

_ENV = "GSQ_CACHE_DIR"
_LIBS = ("numpy", "scipy", "control")


def cache_dir() -> Path | None:
    """The cache's directory (not created here), or None when switched off."""
    env = os.environ.get(_ENV)
    if env is not None:
        return Path(env) if env.strip() else None
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "gsq" / "tables"


def _source_digest() -> str:
    import gs_core

    h = hashlib.sha256()
    root = Path(gs_core.__file__).parent
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def _versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for lib in _LIBS:
        try:
            out[lib] = version(lib)
        except PackageNotFoundError:
            out[lib] = None
    return out


def design_key(cfg, sector_width: float, profile=None) -> str:
    """The hex key of the table ``build_table(cfg, sector_width, profile=profile)`` returns."""
    from gs_core.table import FORMAT_VERSION

    inputs = {"config": cfg.to_dict(), "sector_width": float(sector_width).hex(),
              "profile": None if profile is None else profile.to_dict(),
              "source": _source_digest(), "format": FORMAT_VERSION, "versions": _versions()}
    blob = json.dumps(inputs, sort_keys=True, separators=(",", ":"), default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def cached_table(cfg, sector_width: float, profile=None, *, use_cache: bool = True):
    """``(table, hit)``: the table of ``build_table(cfg, sector_width, profile=profile)``, from
    the cache where it holds one (``hit`` True), else designed (and stored where possible).

    Raises what :func:`gs_core.design.build_table` raises (``ValueError``) on a miss.
    """
    from gs_core.table import GainTable

    where = cache_dir() if use_cache else None
    path = None
    if where is not None:
        path = where / f"{design_key(cfg, sector_width, profile)}.npz"
        if path.is_file():
            try:
                return GainTable.load(path), True
            except ValueError:
                pass  # corrupt or of another format: design it again below and replace it
    from gs_core.design import build_table

    table, _ = build_table(cfg, sector_width=sector_width, profile=profile)
    if path is not None:
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            table.save(tmp)
            os.replace(tmp, path)
        except OSError:
            try:
                tmp.unlink()
            except OSError:
                pass
    return table, False
