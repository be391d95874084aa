"""Sample validation shared by the log readers: rejections counted by stream and reason, finite
and strictly increasing times, unit quaternions, the frame conversions of whole streams (all
through :mod:`mavwire.frames`), and the errors for a log with nothing usable."""
from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np

from mavwire import frames
from .records import AttitudeSamples

__all__ = ["Rejects", "validate", "unit_rows", "psi_from_quat", "psi_from_mavlink",
           "mavlink_euler_from_quat", "attitude_samples", "ned_to_enu", "found", "no_position",
           "rejected_positions"]


class Rejects:
    def __init__(self) -> None:
        self.by_stream: dict[str, Counter] = {}

    def add(self, stream: str, reason: str, n: int = 1) -> None:
        if n:
            self.by_stream.setdefault(stream, Counter())[reason] += int(n)

    def as_dict(self) -> dict:
        return {k: dict(v) for k, v in self.by_stream.items()}


def validate(stream: str, t_us: list, values: list, rej: Rejects, ids: list | None = None) -> list[int]:
    """Indices of the samples to keep: all values finite, times strictly increasing.

    ``values`` is a list of tuples of numbers; ``ids`` an optional second stamp (e.g.
    ``time_boot_ms`` under record time) whose repetition marks a duplicated message.
    """
    keep = []
    last_t = None
    last_id = None
    isfinite = math.isfinite
    for i, (t, v) in enumerate(zip(t_us, values)):
        if not all(map(isfinite, v)):
            rej.add(stream, "non-finite field")
            continue
        if last_t is not None:
            if t == last_t:
                rej.add(stream, "duplicate timestamp")
                continue
            if t < last_t:
                rej.add(stream, "non-monotonic timestamp")
                continue
            if ids is not None and ids[i] == last_id:
                rej.add(stream, "duplicate message (same time_boot_ms)")
                continue
        last_t = t
        if ids is not None:
            last_id = ids[i]
        keep.append(i)
    return keep


def unit_rows(q: np.ndarray) -> np.ndarray:
    """Rows of q (N, 4) that are unit quaternions within frames.UNIT_TOL."""
    if q.shape[0] == 0:
        return np.zeros(0, bool)
    return np.abs(np.linalg.norm(q, axis=1) - 1.0) <= frames.UNIT_TOL


def psi_from_quat(q: np.ndarray) -> np.ndarray:
    if q.shape[0] == 0:
        return np.zeros(0)
    return np.asarray(frames.model_euler_from_quat_ned_frd(q)[2], dtype=float).reshape(-1)


def psi_from_mavlink(rpy: np.ndarray) -> np.ndarray:
    if rpy.shape[0] == 0:
        return np.zeros(0)
    return np.asarray(frames.model_euler_from_mavlink(rpy[:, 0], rpy[:, 1], rpy[:, 2])[2],
                      dtype=float).reshape(-1)


def mavlink_euler_from_quat(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    th, ph, ps = frames.model_euler_from_quat_ned_frd(q)
    return tuple(np.asarray(a, dtype=float).reshape(-1) for a in frames.mavlink_euler_from_model(th, ph, ps))


def attitude_samples(t_us, rpy, source: str) -> AttitudeSamples | None:
    """Finite, strictly increasing samples of (roll, pitch, yaw) rad (not counted as rejected:
    the attitude is an extra stream for identification only)."""
    rpy = [tuple(r) for r in rpy]
    keep = validate("attitude", list(t_us), rpy, Rejects())
    if not keep:
        return None
    a = np.array([rpy[i] for i in keep], dtype=float).reshape(-1, 3)
    return AttitudeSamples(np.array([t_us[i] for i in keep], dtype=np.int64), a[:, 0], a[:, 1],
                           a[:, 2], source)


def ned_to_enu(ned: np.ndarray) -> np.ndarray:
    return frames.ned_to_enu(ned) if ned.shape[0] else np.zeros((0, 3))



def found(messages: dict) -> str:
    return ", ".join(f"{k} x {v}" for k, v in sorted(messages.items(), key=lambda kv: (-kv[1], kv[0]))) \
        or "no readable records"


def no_position(path: Path, names, messages: dict) -> ValueError:
    names = list(names)
    need = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " nor " + names[-1]
    lead = "has no" if len(names) == 1 else "has neither"
    return ValueError(f"{path}: no position data: the log {lead} {need} (found: {found(messages)})")


def rejected_positions(path: Path, n_read: int, source: str, rej: Rejects) -> ValueError:
    """The error for a log whose position records were all rejected, with the reasons counted."""
    reasons = rej.as_dict().get("position", {})
    why = ", ".join(f"{k}: {v}" for k, v in sorted(reasons.items()))
    return ValueError(f"{path}: no usable position samples: all {n_read} {source} records were "
                      f"rejected ({why})")
