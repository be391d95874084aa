"""The position estimate's error of a flight, against the simulator's truth.

An autopilot reports its estimator's position (LOCAL_POSITION_NED), not the true one. PX4 SIH
sends the simulated truth on request as HIL_STATE_QUATERNION (message 115; lat, lon, alt of the
true position), and so does the built-in vehicle (``gsq vehicle``); ArduPilot's SITL sends it
as SIM_STATE (message 108; lat_int, lon_int, alt). This records them from a link
(``--record``: requests LOCAL_POSITION_NED and both truth messages at 50 Hz and writes a
``.tlog``) and reports, for each axis
(ENU x east, y north, z up), the error estimate - truth over the samples at least
``min_height`` above the take-off ground (truth): its std, the 1/e time of its autocorrelation,
its change per 0.1 s and its rms in octave bands from 0.01 to 2.56 Hz (Welch, on a uniform
50 Hz grid; a band longer than a third of the flight is left out). These are what ``gsq vehicle
--horizontal-error``, ``--height-error`` and ``--estimate-bands`` reproduce (docs/vehicle.md).

The truth is put into the estimate's frame by the median of estimate - truth on the ground
before the take-off (the estimator's origin is not the simulator's); the mean error is
reported against that.

Command line::

    python -m tools.estimate_error --record OUT.tlog --connect udpin:127.0.0.1:14550 --duration 120
    python -m tools.estimate_error FLIGHT.tlog [FLIGHT.tlog ...]

``--record`` sends a HEARTBEAT every second (a ``udpout`` endpoint is then learned by the
vehicle), waits up to 60 s for the vehicle's, and stops after ``--duration`` seconds.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["estimate_error", "error_series", "record", "tau_1e", "BAND_EDGES_HZ", "main"]

#: octave band edges of the report, Hz
BAND_EDGES_HZ = tuple(0.01 * 2.0 ** k for k in range(9))
_R_EARTH = 6378137.0  # the flat earth of sim.vehicle.telemetry
_GRID_HZ = 50.0


def tau_1e(x: np.ndarray, period: float) -> float | None:
    """The lag (s) at which the autocorrelation of ``x`` (uniform samples ``period`` s apart)
    first falls below 1/e; None when it never does, 0 for a constant ``x``."""
    x = np.asarray(x, dtype=float) - np.mean(x)
    ac = np.correlate(x, x, "full")[len(x) - 1:]
    ac = ac / ac[0] if ac[0] > 0 else ac
    below = np.nonzero(ac < math.exp(-1))[0]
    return float(below[0] * period) if below.size else None


def _read(path: str | Path):
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="common", robust_parsing=True)
    est, truth = [], []
    try:
        while True:
            m = conn.recv_match(type=["LOCAL_POSITION_NED", "HIL_STATE_QUATERNION", "SIM_STATE"])
            if m is None:
                break
            kind = m.get_type()
            if kind == "LOCAL_POSITION_NED":
                v = (m._timestamp, m.time_boot_ms * 1e-3, m.y, m.x, -m.z)  # ENU
                if all(map(math.isfinite, v)):
                    est.append(v)
            elif kind == "HIL_STATE_QUATERNION":
                truth.append((m._timestamp, m.time_usec * 1e-6, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3))
            else:  # SIM_STATE: no time stamp; lat_int/lon_int (1e-7 deg) where sent, else the floats
                lat = m.lat_int * 1e-7 if getattr(m, "lat_int", 0) else m.lat
                lon = m.lon_int * 1e-7 if getattr(m, "lon_int", 0) else m.lon
                v = (m._timestamp, 0.0, lat, lon, m.alt)
                if all(map(math.isfinite, v)):
                    truth.append(v)
    finally:
        conn.close()
    for name, rows in (("LOCAL_POSITION_NED", est), ("HIL_STATE_QUATERNION or SIM_STATE", truth)):
        if len(rows) < 50:
            raise ValueError(f"{path}: {len(rows)} samples of {name}; at least 50 needed")
    return np.array(est), np.array(truth)


def error_series(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, e, h): the estimate's error estimate - truth, (n, 3) ENU m, on a uniform 50 Hz grid
    of the estimate's clock ``t`` (s since boot) where both messages were received, and the
    true height above the first truth sample ``h`` (n,), m. The truth's position is taken
    relative to its first sample (the estimator's origin is not put in; module docstring).

    Raises
    ------
    ValueError
        Fewer than 50 samples of either message.
    """
    est, truth = _read(path)
    est = est[np.argsort(est[:, 1], kind="stable")]
    # the truth's time on the estimate's clock: its own stamp where it has one (the built-in
    # vehicle), else its arrival mapped through the estimate's arrivals (PX4 SIH sends 0)
    if truth[:, 1].max() > 0:
        t_truth = truth[:, 1]
    else:
        t_truth = np.interp(truth[:, 0], est[:, 0], est[:, 1])
    lat0, lon0 = math.radians(truth[0, 2]), math.radians(truth[0, 3])
    true_enu = np.c_[(np.radians(truth[:, 3]) - lon0) * _R_EARTH * math.cos(lat0),
                     (np.radians(truth[:, 2]) - lat0) * _R_EARTH, truth[:, 4] - truth[0, 4]]
    t0, t1 = max(est[0, 1], t_truth[0]), min(est[-1, 1], t_truth[-1])
    grid = np.arange(t0, t1, 1.0 / _GRID_HZ)
    e = np.c_[[np.interp(grid, est[:, 1], est[:, k]) - np.interp(grid, t_truth, true_enu[:, k - 2])
               for k in (2, 3, 4)]].T
    return grid, e.reshape(-1, 3), np.interp(grid, t_truth, true_enu[:, 2])


def estimate_error(path: str | Path, *, min_height: float = 0.5) -> dict:
    """The estimate's position error over one flight log (module docstring).

    Parameters
    ----------
    path : str or Path
        A ``.tlog`` with LOCAL_POSITION_NED and HIL_STATE_QUATERNION or SIM_STATE of one vehicle.
    min_height : float
        Only samples whose true height is at least this above the take-off ground, m.

    Returns
    -------
    dict
        ``samples``, ``seconds`` (the airborne span), and ``axes``: for "x", "y", "z" a dict
        with ``mean_m``, ``std_m``, ``tau_s``, ``step_std_m`` (change per 0.1 s) and ``bands``
        (list of (f_lo Hz, f_hi Hz, rms m)).

    Raises
    ------
    ValueError
        Too few samples of either message, or of airborne samples (the message says which).
    """
    _, e, h = error_series(path)
    air = h >= min_height
    if air.sum() < 10 * _GRID_HZ:
        raise ValueError(f"{path}: {air.sum() / _GRID_HZ:.1f} s at least {min_height:g} m up; "
                         f"at least 10 s needed")
    i0, i1 = int(np.argmax(air)), len(air) - int(np.argmax(air[::-1]))
    ground = e[:i0] if i0 > 0 else e[:1]
    e = e[i0:i1] - np.median(ground, axis=0)
    from scipy.signal import welch

    n = len(e)
    f, P = welch(e - e.mean(axis=0), fs=_GRID_HZ, nperseg=min(n, 4096), axis=0)
    df = f[1] - f[0]
    span = n / _GRID_HZ
    step = int(round(0.1 * _GRID_HZ))  # samples per 0.1 s
    axes = {}
    for k, name in enumerate("xyz"):
        bands = [(lo, hi, float(np.sqrt(P[(f >= lo) & (f < hi), k].sum() * df)))
                 for lo, hi in zip(BAND_EDGES_HZ[:-1], BAND_EDGES_HZ[1:]) if 1.0 / lo <= span / 3.0]
        axes[name] = {"mean_m": float(e[:, k].mean()), "std_m": float(e[:, k].std()),
                      "tau_s": tau_1e(e[:, k], 1.0 / _GRID_HZ),
                      "step_std_m": float(np.diff(e[::step, k]).std()), "bands": bands}
    return {"samples": n, "seconds": span, "axes": axes}


def record(connect: str, out: str | Path, duration: float, *, rate_hz: float = 50.0,
           wait: float = 60.0) -> int:
    """Request LOCAL_POSITION_NED, HIL_STATE_QUATERNION and SIM_STATE at ``rate_hz`` on ``connect`` and
    write every message received for ``duration`` s to ``out`` (tlog); returns the count.

    Raises
    ------
    TimeoutError
        No HEARTBEAT within ``wait`` s.
    """
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(connect, source_system=246, source_component=190)
    M = mavutil.mavlink
    count = 0
    try:
        deadline = time.monotonic() + wait
        hb = None
        while hb is None:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no HEARTBEAT on {connect} within {wait:g} s")
            m.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
        sysid, compid = hb.get_srcSystem(), hb.get_srcComponent()
        for mid in (M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, M.MAVLINK_MSG_ID_SIM_STATE,
                    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
            m.mav.command_long_send(sysid, compid, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid,
                                    1e6 / rate_hz, 0, 0, 0, 0, 0)
        with Path(out).open("wb") as fh:
            t_end = time.monotonic() + duration
            beat = 0.0
            while time.monotonic() < t_end:
                if time.monotonic() - beat >= 1.0:
                    m.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                    beat = time.monotonic()
                msg = m.recv_match(blocking=True, timeout=0.2)
                if msg is None or msg.get_type() == "BAD_DATA" or msg.get_srcSystem() != sysid:
                    continue
                fh.write(int(time.time() * 1e6).to_bytes(8, "big") + msg.get_msgbuf())
                count += 1
    finally:
        m.close()
    return count


def _report(path: str, r: dict) -> str:
    lines = [f"{path}: {r['samples']} samples ({r['seconds']:.0f} s) in the air; estimate - truth:"]
    head = " ".join(f"{lo:g}-{hi:g}" for lo, hi, _ in r["axes"]["x"]["bands"])
    lines.append(f"  axis   mean     std   1/e time  per 0.1 s  | band rms (m), Hz: {head}")
    for name, a in r["axes"].items():
        tau = "-" if a["tau_s"] is None else f"{a['tau_s']:.1f} s"
        lines.append(f"  {name}   {a['mean_m']:+.3f}  {a['std_m']:.3f} m  {tau:>8}  {a['step_std_m']:.4f} m"
                     f"  | " + " ".join(f"{rms:.4f}" for _, _, rms in a["bands"]))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.estimate_error", description=__doc__.split("\n\n")[0])
    ap.add_argument("logs", nargs="*", metavar="FLIGHT.tlog")
    ap.add_argument("--record", metavar="OUT.tlog", help="record from --connect instead")
    ap.add_argument("--connect", default="udpin:127.0.0.1:14550", help="(--record) endpoint")
    ap.add_argument("--duration", type=float, default=120.0, metavar="S", help="(--record) seconds")
    ap.add_argument("--min-height", type=float, default=0.5, metavar="M")
    a = ap.parse_args(argv)
    if a.record:
        if a.logs or not (math.isfinite(a.duration) and a.duration > 0):
            ap.error("--record takes no logs and a --duration > 0")
        try:
            n = record(a.connect, a.record, a.duration)
        except (OSError, TimeoutError) as e:
            print(f"--record: {e}", file=sys.stderr)
            return 2
        print(f"{a.record}: {n} messages")
        return 0
    if not a.logs:
        ap.error("give flight logs, or --record OUT.tlog")
    rc = 0
    for p in a.logs:
        try:
            print(_report(p, estimate_error(p, min_height=a.min_height)))
        except (OSError, ValueError) as e:
            print(f"{p}: {e}", file=sys.stderr)
            rc = 2
    return rc


if __name__ == "__main__":
    sys.exit(main())
