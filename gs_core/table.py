"""Gain tables: the precomputed psi-sector designs of (6.1), saved as one ``.npz`` file.

A table holds, for n = 2 pi / sector_width sectors with centres psi*_k = (k - 1/2) sector_width
(k = 1..n, eq. 6.1), the state-feedback gain K_k (P: 4x12; PI: 4x16 = [K1 K2]) and the
observer gain L_k (12x4), plus the design at psi* = psi_fixed used by the ``fixed`` and
``exact`` schedulers, and metadata (params, design and observer settings, limits, dt,
delta_crit, per-sector margins). The file is read with numpy alone (``allow_pickle=False``);
a content hash over every array and the metadata is checked on load.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import Config, DesignConfig, Limits, ObserverConfig, ScheduleConfig
from .model import NU, NX, NY
from .params import Params

__all__ = ["GainTable", "FORMAT_VERSION"]

FORMAT_VERSION = 1
_ARRAYS = ("psi_star", "K", "L", "K_fixed", "L_fixed")


@dataclass(frozen=True)
class GainTable:
    """Precomputed sector designs and their metadata.

    Attributes
    ----------
    psi_star : ndarray, shape (n,)
        Sector centres (k - 1/2) sector_width, rad.
    K : ndarray, shape (n, 4, nx)
        Discrete-time LQR gains per sector; nx = 12 (P) or 16 (PI, [K1 K2]).
    L : ndarray, shape (n, 12, ny)
        Observer gains per sector (current-estimator form: x^ += L (y - C x^)); ny = 4 for
        the thesis model (4.12), 6 for the profile model (:mod:`gs_core.profile_model`).
    K_fixed, L_fixed : ndarray
        The design at psi* = ``meta["psi_fixed"]`` (0 by default).
    meta : dict
        JSON-serialisable metadata (see :func:`gs_core.design.build_table`).
    """

    psi_star: np.ndarray
    K: np.ndarray
    L: np.ndarray
    K_fixed: np.ndarray
    L_fixed: np.ndarray
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in _ARRAYS:
            a = np.ascontiguousarray(np.asarray(getattr(self, name), dtype=np.float64))
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        self._validate()

    # -- derived ---------------------------------------------------------------
    @property
    def n_sectors(self) -> int:
        return int(self.psi_star.shape[0])

    @property
    def sector_width(self) -> float:
        return 2.0 * math.pi / self.n_sectors

    @property
    def control(self) -> str:
        return "pi" if self.K.shape[2] == NX + NY else "p"

    @property
    def dt(self) -> float:
        return float(self.meta["design"]["dt"])

    @property
    def params(self) -> Params:
        return Params.from_dict(self.meta["params"])

    @property
    def limits(self) -> Limits:
        d = self.meta["limits"]
        extra = {k: d[k] for k in ("max_tilt", "max_yaw_offset") if k in d}
        return Limits(d["u1_min"], d["u1_max"], tuple(d["u_ang_max"]), **extra)

    @property
    def model_kind(self) -> str:
        """``"thesis"`` (4.4) or ``"profile"`` (a vehicle flown through attitude setpoints)."""
        return self.meta.get("model", {}).get("kind", "thesis")

    @property
    def profile(self):
        """The :class:`gs_core.vehicle_profile.VehicleProfile` of a profile table, else None."""
        if self.model_kind != "profile":
            return None
        from .vehicle_profile import VehicleProfile

        return VehicleProfile.from_dict(self.meta["model"]["profile"])

    @property
    def model(self):
        """The design model: :class:`gs_core.model.ThesisModel` or
        :class:`gs_core.profile_model.ProfileModel` (built anew on each access)."""
        if self.model_kind == "profile":
            from .profile_model import ProfileModel

            return ProfileModel(self.params, self.profile, self.dt)
        from .model import ThesisModel

        return ThesisModel(self.params)

    @property
    def config(self) -> Config:
        m = self.meta
        return Config(
            params=self.params,
            design=DesignConfig(**{**m["design"], "wu": tuple(m["design"]["wu"]),
                                    **({"wu_profile": tuple(m["design"]["wu_profile"])}
                                       if "wu_profile" in m["design"] else {})}),
            observer=ObserverConfig(**{k: tuple(v) if isinstance(v, list) else v
                                       for k, v in m["observer"].items()}),
            limits=self.limits,
            schedule=ScheduleConfig(**m.get("schedule", {})),
        )

    @property
    def delta_crit(self) -> dict:
        """Critical yaw deviation (rad) per feedback mode: {"state": .., "output": ..}."""
        return dict(self.meta["delta_crit"])

    @property
    def content_hash(self) -> str:
        return content_hash({n: getattr(self, n) for n in _ARRAYS}, self.meta)

    # -- validation --------------------------------------------------------------
    def _validate(self) -> None:
        n = self.psi_star.shape[0] if self.psi_star.ndim == 1 else -1
        if n < 1:
            raise ValueError(f"gain table: psi_star must have shape (n,), got {self.psi_star.shape}")
        nx = self.K.shape[2] if self.K.ndim == 3 else -1
        if self.K.shape != (n, NU, nx) or nx not in (NX, NX + NY):
            raise ValueError(f"gain table: K must have shape ({n}, 4, 12|16), got {self.K.shape}")
        kind = self.meta.get("model", {}).get("kind", "thesis") if isinstance(self.meta, dict) \
            else "thesis"
        if kind not in ("thesis", "profile"):
            raise ValueError(f"gain table: unknown model kind {kind!r} (thesis or profile)")
        if kind == "profile" and "profile" not in self.meta["model"]:
            raise ValueError("gain table: a profile table's metadata lacks model.profile")
        ny = NY if kind == "thesis" else 6
        if self.L.shape != (n, NX, ny):
            raise ValueError(f"gain table: L must have shape ({n}, 12, {ny}) for the {kind} "
                             f"model, got {self.L.shape}")
        if self.K_fixed.shape != (NU, nx) or self.L_fixed.shape != (NX, ny):
            raise ValueError(
                f"gain table: K_fixed/L_fixed must have shapes (4, {nx}) and (12, {ny}), "
                f"got {self.K_fixed.shape} and {self.L_fixed.shape}")
        for name in _ARRAYS:
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"gain table: {name} holds non-finite values")
        width = 2.0 * math.pi / n
        expect = (np.arange(n) + 0.5) * width
        if not np.allclose(self.psi_star, expect, atol=1e-9):
            raise ValueError("gain table: psi_star are not the sector centres (k - 1/2) 2pi/n of (6.1)")
        for key in ("params", "design", "observer", "limits", "delta_crit"):
            if key not in self.meta:
                raise ValueError(f"gain table: metadata lacks {key!r}")
        self._validate_meta()
        if self.meta["design"].get("control") != self.control:
            raise ValueError(
                f"gain table: metadata says control={self.meta['design'].get('control')!r} "
                f"but K has {nx} columns ({self.control})")

    def _validate_meta(self) -> None:
        """Every metadata value a command reads, checked once here (dt finite > 0, params,
        limits, observer and schedule settings through the config dataclasses' own checks,
        delta_crit finite >= 0, psi_fixed finite), so that every command that loads a table
        gives the same one-line error instead of failing later (e.g. dividing by dt = 0)."""
        try:
            for key in ("params", "design", "observer", "limits"):
                if not isinstance(self.meta[key], dict):
                    raise ValueError(f"{key!r} must be an object")
            self.config  # noqa: B018  (builds and validates Params, DesignConfig, Limits, ...)
            dc = self.meta["delta_crit"]
            if not isinstance(dc, dict) or not {"state", "output"} <= set(dc):
                raise ValueError("'delta_crit' must hold 'state' and 'output'")
            for k in ("state", "output"):
                v = dc[k]
                if isinstance(v, bool) or not isinstance(v, (int, float)) \
                        or not math.isfinite(v) or v < 0:
                    raise ValueError(f"delta_crit.{k} must be a finite number >= 0, got {v!r}")
            psi_fixed = self.meta.get("psi_fixed", 0.0)
            if isinstance(psi_fixed, bool) or not isinstance(psi_fixed, (int, float)) \
                    or not math.isfinite(psi_fixed):
                raise ValueError(f"psi_fixed must be a finite number, got {psi_fixed!r}")
        except (TypeError, ValueError, KeyError, AttributeError) as e:
            msg = f"missing {e}" if isinstance(e, KeyError) else str(e)
            raise ValueError(f"gain table: bad metadata: {msg}") from None

    # -- file I/O ----------------------------------------------------------------
    def save(self, path: str | Path) -> str:
        """Write the table as one ``.npz`` file; returns the content hash."""
        digest = self.content_hash
        meta = json.dumps(self.meta, sort_keys=True, separators=(",", ":"))
        path = Path(path)
        with path.open("wb") as fh:  # keep the exact name (np.savez would append .npz)
            np.savez(fh, **{n: getattr(self, n) for n in _ARRAYS},
                     meta=np.array(meta), hash=np.array(digest),
                     format_version=np.array(FORMAT_VERSION))
        return digest

    @classmethod
    def load(cls, path: str | Path) -> "GainTable":
        """Read a table written by :meth:`save`, with numpy alone.

        Raises
        ------
        ValueError
            If the file is missing, not a gain table, of another format version, its
            shapes are inconsistent, or its content hash does not match.
        """
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                contents = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise ValueError(f"gain table not found: {path}") from None
        except Exception as e:  # not a zip / npy, truncated, or would need pickle
            raise ValueError(f"{path} is not a readable gain table ({type(e).__name__}: {e})") from None
        missing = [k for k in (*_ARRAYS, "meta", "hash", "format_version") if k not in contents]
        if missing:
            raise ValueError(f"{path} is not a gain table: missing {missing}")
        try:
            version = int(contents["format_version"])
            meta = json.loads(str(contents["meta"]))
            stored = str(contents["hash"])
        except (TypeError, ValueError) as e:
            raise ValueError(f"{path}: unreadable table metadata ({e})") from None
        if version != FORMAT_VERSION:
            raise ValueError(f"{path}: table format {version}, this core reads {FORMAT_VERSION}")
        if not isinstance(meta, dict):
            raise ValueError(f"{path}: table metadata is not a JSON object")
        arrays = {k: contents[k] for k in _ARRAYS}
        table = cls(**arrays, meta=meta)
        if table.content_hash != stored:
            raise ValueError(
                f"{path}: content hash mismatch (stored {stored[:12]}..., computed "
                f"{table.content_hash[:12]}...): the file was modified or corrupted")
        return table

    def sector_of(self, psi: float) -> int:
        """Index k - 1 of the sector (6.1) containing psi (taken mod 2 pi)."""
        k = int((psi % (2.0 * math.pi)) // self.sector_width)
        return min(k, self.n_sectors - 1)


def content_hash(arrays: dict, meta: dict) -> str:
    """SHA-256 over the arrays ``_ARRAYS`` (name, shape, little-endian float64 bytes) and the
    canonical JSON of ``meta``: what :meth:`GainTable.save` stores and :meth:`GainTable.load`
    checks."""
    h = hashlib.sha256()
    for name in _ARRAYS:
        a = np.asarray(arrays[name], dtype=np.float64)
        h.update(name.encode())
        h.update(str(a.shape).encode())
        h.update(a.astype("<f8", copy=False).tobytes())
    h.update(json.dumps(meta, sort_keys=True, separators=(",", ":")).encode())
    return h.hexdigest()
