"""Did a flight end well? Facts from its logs, not from what the flying program printed.

:func:`check_flight` reads a flight's ``.tlog`` (the vehicle's own HEARTBEAT,
LOCAL_POSITION_NED and EXTENDED_SYS_STATE, as recorded by the bridge or by
:mod:`mavbridge.position_target`) and, optionally, its CSV (the mission's reference and the
telemetry the loop used, columns of :mod:`mavbridge.flightlog`), and returns
:class:`FlightFacts`:

- ``disarmed``: the vehicle's last HEARTBEAT shows it disarmed, after one showed it armed;
- ``touchdown_speed_mps``: the largest descent speed (LOCAL_POSITION_NED ``vz``) in the last
  half second before the end of the last descent (the last sample whose running median of the
  descent speed over 0.22 s exceeds 0.2 m/s): the speed it hit the ground with. Taken from the
  vertical speed, not the height, because an EKF's height can be off by half a metre at
  touchdown; only descents count because it may drift upwards on the ground (PX4 SIH: 0.3 m/s
  after a landing); and only the last one, because a descent may pause above the ground and go
  on. The half second keeps a planned flare (the bridge's landing leg slows to zero at the
  ground) from being judged by its speed higher up;
- ``landed``: the vehicle's own land detector (the last EXTENDED_SYS_STATE) says ON_GROUND, or,
  without that message, the last height is within 0.5 m of the ground (the median height of the
  samples before the first armed HEARTBEAT);
- ``rmse_pos_m`` (CSV): the position RMSE of the rows of the ``mission`` phase that carry a new
  measurement, by :func:`gs_core.metrics.tracking_metrics` (the metric ``gsq fly`` reports);
- ``ok``: it flew (higher than 1 m), it is landed and disarmed, the touchdown was slower than
  ``max_touchdown_speed`` (1 m/s) and, when a bound is given, ``rmse_pos_m`` is within it;
  ``problems`` names every fact that failed (``at_rest`` is reported, not judged).

The vehicle is the first HEARTBEAT source that is an autopilot (not a GCS or an onboard
controller such as the bridge); other sources are ignored.
"""
from __future__ import annotations

import csv
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["FlightFacts", "check_flight", "touchdown_speed", "read_vehicle_track", "rmse_from_csv", "MAX_TOUCHDOWN_SPEED"]

#: touchdown vertical speed above which a landing is a crash, m/s
MAX_TOUCHDOWN_SPEED = 1.0
#: a flight went higher than this above the ground, m
FLEW_HEIGHT = 1.0
#: without EXTENDED_SYS_STATE, a vehicle whose last sample is within this of the ground has landed, m
LANDED_HEIGHT = 0.5
#: descending: a descent speed above this, m/s (at rest: |vz| below it)
REST_SPEED = 0.2
#: ... as the running median over this many samples (0.22 s at 50 Hz)
SMOOTH_SAMPLES = 11
#: the touchdown: this long before the end of the last descent, s
TOUCHDOWN_WINDOW = 0.5


@dataclass
class FlightFacts:
    """What the logs say about one flight (SI units; heights above the take-off ground)."""

    tlog: str = ""
    csv: str = ""
    vehicle: tuple = ()
    armed_seen: bool = False
    disarmed: bool = False
    last_mode: int | None = None
    landed_state: int | None = None
    landed: bool = False
    at_rest: bool = False
    touchdown_time_s: float | None = None
    position_samples: int = 0
    ground_z_m: float | None = None
    max_height_m: float | None = None
    final_height_m: float | None = None
    touchdown_speed_mps: float | None = None
    max_touchdown_speed: float = MAX_TOUCHDOWN_SPEED
    rmse_pos_m: float | None = None
    rmse_yaw_rad: float | None = None
    max_pos_err_m: float | None = None
    mission_samples: int = 0
    rmse_bound_m: float | None = None
    problems: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict:
        d = asdict(self)
        d["ok"] = self.ok
        return d

    def summary(self) -> str:
        def f(v, spec=".2f"):
            return "-" if v is None else format(v, spec)

        return (f"{'OK' if self.ok else 'FAILED'}: disarmed {self.disarmed}, landed {self.landed}, touchdown "
                f"{f(self.touchdown_speed_mps)} m/s (< {self.max_touchdown_speed:g}), final height "
                f"{f(self.final_height_m)} m, max height {f(self.max_height_m)} m, rmse_pos "
                f"{f(self.rmse_pos_m, '.3f')} m" + (f" (<= {self.rmse_bound_m:g})" if self.rmse_bound_m else "")
                + (f"; problems: {'; '.join(self.problems)}" if self.problems else ""))


def _is_vehicle_heartbeat(msg, mavlink) -> bool:
    return msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID and msg.type not in (
        mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_TYPE_GIMBAL,
        mavlink.MAV_TYPE_ADSB, mavlink.MAV_TYPE_CAMERA)


def _running_median(a: np.ndarray, n: int) -> np.ndarray:
    """Median of each sample and the n - 1 before it (the first sample repeated at the start)."""
    return np.median(np.lib.stride_tricks.sliding_window_view(np.pad(a, (n - 1, 0), mode="edge"), n), axis=1)


def read_vehicle_track(tlog: str | Path) -> dict:
    """The vehicle's HEARTBEATs and LOCAL_POSITION_NED from a tlog, in record order.

    Returns
    -------
    dict
        ``vehicle`` (sysid, compid), ``heartbeats`` [(record index, armed, custom_mode)],
        ``landed_states`` [(record index, EXTENDED_SYS_STATE.landed_state)],
        ``t`` (vehicle time s), ``z_up``, ``vz_up`` (m, m/s, up positive), ``index`` (record index of
        each position sample).
    """
    from pymavlink import mavutil

    mavlink = mavutil.mavlink
    conn = mavutil.mavlink_connection(str(tlog), dialect="common", robust_parsing=True)
    vehicle = None
    hbs, landed, t, z, vz, idx = [], [], [], [], [], []
    k = 0
    last_ms = -1
    try:
        while True:
            msg = conn.recv_match(type=["HEARTBEAT", "LOCAL_POSITION_NED", "EXTENDED_SYS_STATE"])
            if msg is None:
                break
            k += 1
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if msg.get_type() == "HEARTBEAT":
                if vehicle is None and _is_vehicle_heartbeat(msg, mavlink):
                    vehicle = src
                if src == vehicle:
                    hbs.append((k, bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED), int(msg.custom_mode)))
                continue
            if vehicle is not None and src != vehicle:
                continue
            if msg.get_type() == "EXTENDED_SYS_STATE":
                landed.append((k, int(msg.landed_state)))
                continue
            if not all(math.isfinite(v) for v in (msg.z, msg.vz)) or msg.time_boot_ms <= last_ms:
                continue  # non-finite, duplicated or out of order
            last_ms = msg.time_boot_ms
            t.append(msg.time_boot_ms * 1e-3)
            z.append(-float(msg.z))
            vz.append(-float(msg.vz))
            idx.append(k)
    finally:
        conn.close()
    return {"vehicle": vehicle, "heartbeats": hbs, "landed_states": landed, "t": np.array(t), "z_up": np.array(z),
            "vz_up": np.array(vz), "index": np.array(idx, dtype=int)}


def touchdown_speed(t, vz_up) -> tuple[float | None, float | None]:
    """The touchdown of a flight: its speed and time (the module docstring's rule).

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s, increasing.
    vz_up : array_like, shape (n,)
        Vertical speed, m/s (up positive).

    Returns
    -------
    speed : float or None
        The largest descent speed (m/s, >= 0) in the last ``TOUCHDOWN_WINDOW`` seconds before
        the end of the last descent (the last sample whose running median of the descent speed
        over ``SMOOTH_SAMPLES`` samples exceeds ``REST_SPEED``); None without any descent.
    time : float or None
        The end of the last descent, s.

    The bridge (:class:`mavbridge.bridge.Bridge`) and :func:`check_flight` both judge a landing
    by this function, one from the live telemetry, one from the tlog.
    """
    t, vz = (np.asarray(a, dtype=float) for a in (t, vz_up))
    if not (t.ndim == 1 and t.shape == vz.shape):
        raise ValueError(f"t and vz_up must be 1-D arrays of one length; got shapes {t.shape}, "
                         f"{vz.shape}")
    if t.size == 0:
        return None, None
    descending = _running_median(-vz, SMOOTH_SAMPLES) > REST_SPEED  # one noisy sample is not motion
    if not descending.any():
        return None, None
    i = int(np.flatnonzero(descending)[-1])
    window = (t >= t[i] - TOUCHDOWN_WINDOW) & (t <= t[i] + 0.1)
    return float(max(-vz[window].min(), 0.0)), float(t[i])


def rmse_from_csv(path: str | Path, phase: str = "mission") -> dict:
    """Tracking metrics of the ``phase`` rows with a new measurement of a flight CSV (the bridge's
    or the position-target loop's: columns phase, new_meas, meas_x..meas_psi, ref_x..ref_psi)."""
    from gs_core.metrics import tracking_metrics

    with Path(path).open(newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("phase") == phase and float(r.get("new_meas", 0)) > 0]
    pos = np.array([[float(r[f"meas_{c}"]) for c in "xyz"] for r in rows]).reshape(-1, 3)
    psi = np.array([float(r["meas_psi"]) for r in rows])
    ref = np.array([[float(r[f"ref_{c}"]) for c in ("x", "y", "z", "psi")] for r in rows]).reshape(-1, 4)
    m = tracking_metrics(pos, psi, ref, np.zeros((0, 4)))
    m["samples"] = len(rows)
    return m


def check_flight(tlog: str | Path, csv_path: str | Path | None = None, *, rmse_bound: float | None = None,
                 max_touchdown_speed: float = MAX_TOUCHDOWN_SPEED) -> FlightFacts:
    """The facts of one flight (see the module docstring); never raises for a flight that went
    wrong, only for a missing or unreadable file."""
    tr = read_vehicle_track(tlog)
    f = FlightFacts(tlog=str(tlog), csv=str(csv_path or ""), vehicle=tr["vehicle"] or (),
                    max_touchdown_speed=max_touchdown_speed, rmse_bound_m=rmse_bound)
    hbs = tr["heartbeats"]
    f.armed_seen = any(a for _, a, _ in hbs)
    if hbs:
        f.last_mode = hbs[-1][2]
        f.disarmed = f.armed_seen and not hbs[-1][1]
    if not f.vehicle:
        f.problems.append("no HEARTBEAT from an autopilot in the tlog")
    elif not f.armed_seen:
        f.problems.append("never armed (no armed HEARTBEAT)")
    elif not f.disarmed:
        f.problems.append("the last HEARTBEAT shows the vehicle still armed")
    t, z, vz, idx = tr["t"], tr["z_up"], tr["vz_up"], tr["index"]
    f.position_samples = int(t.size)
    if t.size == 0:
        f.problems.append("no LOCAL_POSITION_NED from the vehicle")
    else:
        first_armed = next((k for k, a, _ in hbs if a), None)
        before = z[idx < first_armed] if first_armed is not None else z[:1]
        f.ground_z_m = float(np.median(before if before.size else z[:1]))
        h = z - f.ground_z_m
        f.max_height_m = float(h.max())
        f.final_height_m = float(h[-1])
        f.at_rest = bool(_running_median(np.abs(vz), SMOOTH_SAMPLES)[-1] < REST_SPEED)
        if f.max_height_m <= FLEW_HEIGHT:
            f.problems.append(f"never higher than {FLEW_HEIGHT:g} m above the ground")
        else:
            f.touchdown_speed_mps, f.touchdown_time_s = touchdown_speed(t, vz)
            if f.touchdown_speed_mps is None:
                f.problems.append("no descent at all")
            elif f.touchdown_speed_mps >= max_touchdown_speed:
                f.problems.append(f"touchdown at {f.touchdown_speed_mps:.2f} m/s "
                                  f"(>= {max_touchdown_speed:g} m/s)")
        if tr["landed_states"]:
            f.landed_state = tr["landed_states"][-1][1]
            f.landed = f.landed_state == 1  # MAV_LANDED_STATE_ON_GROUND
            if not f.landed:
                f.problems.append(f"the vehicle's land detector says landed_state {f.landed_state}, "
                                  "not ON_GROUND")
        else:
            f.landed = abs(f.final_height_m) <= LANDED_HEIGHT
            if not f.landed:
                f.problems.append(f"the last position is {f.final_height_m:.2f} m from the ground "
                                  "(and no EXTENDED_SYS_STATE): not landed")
    if csv_path is not None:
        m = rmse_from_csv(csv_path)
        f.mission_samples = m["samples"]
        f.rmse_pos_m, f.rmse_yaw_rad, f.max_pos_err_m = m["rmse_pos_m"], m["rmse_yaw_rad"], m["max_pos_err_m"]
        if f.mission_samples == 0:
            f.problems.append("no mission samples in the CSV")
        elif rmse_bound is not None and not f.rmse_pos_m <= rmse_bound:
            f.problems.append(f"rmse_pos {f.rmse_pos_m:.3f} m above the bound {rmse_bound:g} m")
    elif rmse_bound is not None:
        f.problems.append("an RMSE bound needs the flight's CSV")
    return f
