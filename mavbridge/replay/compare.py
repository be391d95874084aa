"""Our commands against theirs: the log's attitude targets (or its measured attitude) at each
replay step, and the differences per axis."""
from __future__ import annotations

import numpy as np

from mavwire import frames
from .steps import Steps

__all__ = ["compare_targets", "measured_as_targets"]


def measured_as_targets(attitude):
    """The measured attitude (``mavbridge.logs.AttitudeSamples``) in the shape of their targets
    (thrust unknown), to compare our commands with what the vehicle did."""
    from ..logs import Targets

    n = len(attitude)
    return Targets(attitude.t_us, attitude.roll, attitude.pitch, attitude.yaw, np.full(n, np.nan),
                   attitude.source)


def compare_targets(steps: Steps, targets, max_age_us: int, mask=None) -> tuple[np.ndarray, dict]:
    """Their attitude target at each step (the newest at or before it, if not older than
    ``max_age_us``) and the differences ours - theirs per axis (over the steps where ``mask``
    is true, when given: e.g. the segments where the vehicle flew its position target).

    Returns
    -------
    theirs : ndarray, (N, 4)
        MAVLink roll, pitch, yaw (rad) and thrust; NaN where unknown.
    stats : dict
        Per axis (roll, pitch, yaw, thrust): ``n``, ``mean``, ``rms``, ``max_abs`` of
        ours - theirs (rad; yaw the shortest way; thrust normalised).
    """
    n = len(steps)
    theirs = np.full((n, 4), np.nan)
    if targets is None or len(targets) == 0 or n == 0:
        return theirs, {}
    j = np.searchsorted(targets.t_us, steps.t_us, side="right") - 1
    ok = j >= 0
    jj = np.maximum(j, 0)
    ok &= steps.t_us - targets.t_us[jj] <= max_age_us
    cols = (targets.roll, targets.pitch, targets.yaw, targets.thrust)
    for c, v in enumerate(cols):
        theirs[ok, c] = np.asarray(v, dtype=float)[jj[ok]]
    ours = np.column_stack([steps.euler, steps.thrust])
    out = {}
    sel = np.ones(n, bool) if mask is None else np.asarray(mask, bool).reshape(n)
    for c, name in enumerate(("roll", "pitch", "yaw", "thrust")):
        m = np.isfinite(theirs[:, c]) & sel
        d = ours[m, c] - theirs[m, c]
        if name == "yaw" and d.size:
            d = np.asarray(frames.wrap_pi(d), dtype=float).reshape(-1)
        if d.size:
            out[name] = {"n": int(d.size), "mean": float(d.mean()), "rms": float(np.sqrt(np.mean(d * d))),
                         "max_abs": float(np.max(np.abs(d)))}
        else:
            out[name] = {"n": 0}
    return theirs, out
