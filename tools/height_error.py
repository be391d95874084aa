"""The height estimate's error of a logged flight, against its downward rangefinder.

An autopilot's estimator (PX4's EKF2, ArduPilot's EKF3) reports a height that wanders from the
true one; PX4 SIH also simulates a downward rangefinder (DISTANCE_SENSOR, orientation
MAV_SENSOR_ROTATION_PITCH_270) that gives the true height above its flat ground. This reads a
``.tlog``'s LOCAL_POSITION_NED (the estimate, -z), ATTITUDE (roll, pitch: the range is slanted,
height = range cos(roll) cos(pitch)) and DISTANCE_SENSOR, and reports the error
estimate - true over the samples with a valid range at least ``min_height`` up: mean, std,
extremes, the lag at which its autocorrelation falls to 1/e, and its change per sample.
These are what ``gsq vehicle --height-error STD,TAU`` reproduces (docs/vehicle.md).

Command line::

    python -m tools.height_error FLIGHT.tlog [FLIGHT.tlog ...]
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from tools.estimate_error import tau_1e

__all__ = ["height_error", "main"]


def height_error(path: str | Path, *, min_height: float = 0.3) -> dict:
    """The estimate's height error over one flight log.

    Parameters
    ----------
    path : str or Path
        A ``.tlog`` with LOCAL_POSITION_NED, ATTITUDE and DISTANCE_SENSOR.
    min_height : float
        Rangefinder heights below this (m; on the ground the range reads its minimum) and
        invalid ranges (0 or >= max_distance) are left out.

    Returns
    -------
    dict
        ``samples``, ``mean_m``, ``std_m``, ``min_m``, ``max_m``, ``tau_s`` (1/e time of the
        autocorrelation; None when it never falls that far), ``step_std_m`` (std of the change
        between consecutive rangefinder samples at most 1.5 median periods apart) and
        ``period_s`` (median rangefinder period).

    Raises
    ------
    ValueError
        A log without enough of the three messages (the message says which).
    """
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="common", robust_parsing=True)
    pos, att, rng = [], [], []
    try:
        while True:
            m = conn.recv_match(type=["LOCAL_POSITION_NED", "ATTITUDE", "DISTANCE_SENSOR"])
            if m is None:
                break
            kind, t = m.get_type(), m.time_boot_ms * 1e-3
            if kind == "LOCAL_POSITION_NED":
                if math.isfinite(m.z):
                    pos.append((t, -m.z))
            elif kind == "ATTITUDE":
                if math.isfinite(m.roll) and math.isfinite(m.pitch):
                    att.append((t, m.roll, m.pitch))
            elif 0 < m.current_distance < m.max_distance:
                rng.append((t, m.current_distance * 0.01))
    finally:
        conn.close()
    for name, rows in (("LOCAL_POSITION_NED", pos), ("ATTITUDE", att), ("a valid DISTANCE_SENSOR", rng)):
        if len(rows) < 20:
            raise ValueError(f"{path}: {len(rows)} samples of {name}; at least 20 needed")
    pos, att, rng = (np.array(sorted(r)) for r in (pos, att, rng))
    t = rng[:, 0]
    roll, pitch = np.interp(t, att[:, 0], att[:, 1]), np.interp(t, att[:, 0], att[:, 2])
    h = rng[:, 1] * np.cos(roll) * np.cos(pitch)
    e = np.interp(t, pos[:, 0], pos[:, 1]) - h
    keep = h >= min_height
    if keep.sum() < 20:
        raise ValueError(f"{path}: {int(keep.sum())} rangefinder samples at least {min_height:g} m up; "
                         f"at least 20 needed")
    t, e = t[keep], e[keep]
    period = float(np.median(np.diff(t)))
    near = np.diff(t) <= 1.5 * period
    return {"samples": int(len(e)), "mean_m": float(e.mean()), "std_m": float(e.std()),
            "min_m": float(e.min()), "max_m": float(e.max()), "tau_s": tau_1e(e, period),
            "step_std_m": float(np.diff(e)[near].std()) if near.any() else None,
            "period_s": period}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.height_error", description=__doc__.split("\n\n")[0])
    ap.add_argument("logs", nargs="+", metavar="FLIGHT.tlog")
    ap.add_argument("--min-height", type=float, default=0.3, metavar="M")
    a = ap.parse_args(argv)
    rc = 0
    for p in a.logs:
        try:
            r = height_error(p, min_height=a.min_height)
        except (OSError, ValueError) as e:
            print(f"{p}: {e}", file=sys.stderr)
            rc = 2
            continue
        tau = "-" if r["tau_s"] is None else f"{r['tau_s']:.1f} s"
        print(f"{p}: {r['samples']} samples every {r['period_s']:.2f} s; estimate - true height: mean "
              f"{r['mean_m']:+.3f} m, std {r['std_m']:.3f} m, {r['min_m']:+.3f}..{r['max_m']:+.3f} m, "
              f"1/e time {tau}, change per sample {r['step_std_m']:.4f} m (std)")
    return rc


if __name__ == "__main__":
    sys.exit(main())
