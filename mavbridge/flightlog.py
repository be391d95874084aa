"""What the bridge records of a flight: one row per control step (telemetry in, setpoints out,
controller internals), kept in memory for the metrics and written as CSV.

Columns (SI, model frame ENU unless named otherwise)::

    t, phase, step_time (vehicle time of the step, s; event timing: the control instant),
    new_meas, meas_x, meas_y, meas_z, meas_psi, meas_time,
    ref_x, ref_y, ref_z, ref_psi, u1..u4, sector, switches, sigma_x..sigma_psi,
    xhat_0..xhat_11 (the prediction for the next step), q_w..q_z (NED/FRD), rate_p, rate_q, rate_r,
    thrust, latency_us (telemetry arrival -> setpoint sent, steps with a new measurement),
    plan_x, plan_y, plan_z, plan_psi (the reference the controller was given)

``ref_*`` is the reference tracking is scored against: the plan's, except in the mission leg,
where it is the mission as given (its height steps; the controller flew them as the plan's
smooth transitions, ``plan_*``: gs_core.step_shaping).

The same file is what ``gsq replay`` compares against and ``tools/plots.py`` draws; the
MAVLink traffic itself goes to the ``.tlog`` next to it.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

__all__ = ["FlightLog", "COLUMNS", "write_csv"]

COLUMNS = (["t", "phase", "step_time", "new_meas", "meas_x", "meas_y", "meas_z", "meas_psi", "meas_time",
            "ref_x", "ref_y", "ref_z", "ref_psi", "u1", "u2", "u3", "u4", "sector", "switches",
            "sigma_x", "sigma_y", "sigma_z", "sigma_psi"]
           + [f"xhat_{i}" for i in range(12)]
           + ["q_w", "q_x", "q_y", "q_z", "rate_p", "rate_q", "rate_r", "thrust", "latency_us",
              "plan_x", "plan_y", "plan_z", "plan_psi"])


class FlightLog:
    """Rows of a flight, appended once per control step."""

    def __init__(self) -> None:
        self.rows: list[list] = []

    def append(self, *, t, phase, step_time, new_meas, meas, meas_time, ref, u, sector, switches, sigma,
               x_hat, sp, latency_us, plan) -> None:
        self.rows.append([t, phase, step_time, int(new_meas), *meas, meas_time, *ref, *u, sector, switches,
                          *sigma, *x_hat, *sp.q, *sp.body_rates, sp.thrust, latency_us, *plan])

    def column(self, name: str) -> np.ndarray:
        i = COLUMNS.index(name)
        return np.array([r[i] for r in self.rows], dtype=object if name == "phase" else float)

    def write_csv(self, path: str | Path) -> None:
        write_csv(path, COLUMNS, self.rows)


def write_csv(path: str | Path, columns, rows) -> None:
    """A header and rows of strings and numbers (numbers as ``repr(float)``, exact round trip)."""
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for r in rows:
            w.writerow([v if isinstance(v, str) else repr(float(v)) for v in r])
