"""Metrics, summary and files of a ``gsq fly`` flight (the keys of ``gsq simulate``)."""
from __future__ import annotations

import json

import numpy as np


def flight_tilt(log, mission, params, dt: float):
    """(command, reference) tilts of a flight's mission leg for :func:`gs_core.spectrum.oscillation`:
    the attitude setpoints the bridge sent (the log's q_w..q_z, NED/FRD) as
    :func:`gs_core.spectrum.world_tilt`, shape (N, 2), rad, and the mission's own flatness tilt
    every ``dt`` (:func:`gs_core.spectrum.reference_tilt`). ``(None, None)`` without mission rows."""
    from gs_core.spectrum import reference_tilt, world_tilt
    from mavwire.frames import model_euler_from_quat_ned_frd

    if not log.rows:
        return None, None
    sel = log.column("phase") == "mission"
    if not np.any(sel):
        return None, None
    q = np.column_stack([log.column(c) for c in ("q_w", "q_x", "q_y", "q_z")])[sel]
    theta, phi, psi = model_euler_from_quat_ned_frd(q)
    return (world_tilt(np.column_stack([theta, phi, psi])),
            reference_tilt(mission, params, dt))


def tilt_oscillation(log, mission, params, dt: float) -> dict:
    """:func:`gs_core.spectrum.oscillation` of the flight's tilt commands (:func:`flight_tilt`);
    no verdict (``oscillation`` None and the reason) without scipy, mission rows or a usable leg."""
    from gs_core.spectrum import oscillation

    try:
        tilt, ref = flight_tilt(log, mission, params, dt)
        if tilt is None:
            return {"oscillation": None, "reason": "no mission leg flown"}
        return oscillation(tilt, dt, reference=ref)
    except ImportError as e:  # scipy is in the design extra, a companion computer may lack it
        return {"oscillation": None, "reason": f"no spectrum: {e}"}
    except ValueError as e:  # the metrics are written on every path: never fail them here
        return {"oscillation": None, "reason": f"no spectrum: {e}"}


def flight_metrics(bridge, result, mission, *, scheduler: str, feedforward: bool) -> dict:
    """The metrics JSON of a flight: tracking errors of the *mission* leg measured against the
    vehicle's telemetry (the steps at which a new position arrived), plus loop timing."""
    from gs_core.metrics import json_safe, tracking_metrics

    log = result.log
    ctl = bridge.ctl
    d = {"scenario": mission.name, "scheduler": scheduler, "control": ctl.table.control,
         "feedback": "output", "psi_tol": ctl.table.sector_width if scheduler in ("sector", "interp")
         else (getattr(ctl.scheduler, "psi_tol", None)), "feedforward": feedforward,
         "outcome": result.outcome, "failsafe_reason": result.failsafe_reason or None,
         "touchdown": result.touchdown or None, "disarmed": result.disarmed,
         "failsafe_kind": result.failsafe_kind or None, "touchdown_speed_mps": result.touchdown_speed,
         "took_off": result.took_off, "disarm_refused": result.disarm_refused,
         "link_lost": result.link_lost, "handover_stage": result.handover_stage or None,
         "ticks": dict(result.ticks), "messages": list(result.messages),
         "profile": bridge.cfg.profile, "timing": bridge.cfg.timing, "rate_hz": bridge.cfg.rate_hz}
    if log.rows:
        phase = log.column("phase")
        new = log.column("new_meas") > 0
        sel = (phase == "mission") & new
        pos = np.column_stack([log.column(c) for c in ("meas_x", "meas_y", "meas_z")])[sel]
        psi = log.column("meas_psi")[sel]
        ref = np.column_stack([log.column(c) for c in ("ref_x", "ref_y", "ref_z", "ref_psi")])[sel]
        u = np.column_stack([log.column(c) for c in ("u1", "u2", "u3", "u4")])[phase == "mission"]
        d.update(tracking_metrics(pos, psi, ref, u))
        sw = log.column("switches")[phase == "mission"]
        d["switches"] = int(sw[-1] - sw[0]) if sw.size else 0
        t = log.column("t")
        d["duration_s"] = float(t[-1] - t[0]) if t.size else 0.0
        d["mission_duration_s"] = float(mission.duration)
        d["diverged"] = result.outcome == "diverged"
        d["tilt_oscillation"] = tilt_oscillation(log, mission, ctl.params, 1.0 / bridge.cfg.rate_hz)
    else:
        d["tilt_oscillation"] = {"oscillation": None, "reason": "no mission leg flown"}
        d.update(tracking_metrics(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 4)), np.zeros((0, 4))))
        d.update(switches=0, duration_s=0.0, diverged=result.outcome == "diverged")
    d["observer_err_at_3s"] = None  # the true state is unknown on a real vehicle
    lat = np.array(result.latency_us, dtype=float)
    jit = np.abs(np.array(result.period_jitter_us, dtype=float))
    d.update(
        latency_us_median=float(np.median(lat)) if lat.size else None,
        latency_us_p99=float(np.percentile(lat, 99)) if lat.size else None,
        period_jitter_us_median=float(np.median(jit)) if jit.size else None,
        period_jitter_us_p99=float(np.percentile(jit, 99)) if jit.size else None,
        overruns=result.overruns, steps=result.steps,
        wall_s=result.wall_s,
        realtime_factor=(result.steps / bridge.cfg.rate_hz) / result.wall_s if result.wall_s > 0 else None,
        link_stats=dict(bridge.link.stats), telemetry_stats=dict(bridge.telem.stats),
    )
    return json_safe(d)


def print_summary(m: dict, result) -> None:
    def f(v, spec=".3f"):
        return "-" if v is None else format(v, spec)

    print(f"outcome: {m['outcome']}" + (f" (failsafe: {m['failsafe_reason']})" if m.get("failsafe_reason") else ""))
    print(f"{m['scenario']}: rmse_pos {f(m['rmse_pos_m'])} m (x {f(m.get('rmse_x_m'))}, y {f(m.get('rmse_y_m'))}, "
          f"z {f(m.get('rmse_z_m'))}), max {f(m['max_pos_err_m'])} m, "
          f"rmse_yaw {f(m['rmse_yaw_rad'])} rad, switches {m['switches']}")
    print(f"loop: {m['steps']} steps in {f(m['wall_s'], '.1f')} s wall "
          f"(x{f(m['realtime_factor'], '.1f')} real time); latency median {f(m['latency_us_median'], '.0f')} us, "
          f"p99 {f(m['latency_us_p99'], '.0f')} us; jitter median {f(m['period_jitter_us_median'], '.0f')} us, "
          f"p99 {f(m['period_jitter_us_p99'], '.0f')} us")
    print(f"tilt command: {m['tilt_oscillation']['reason']}")


def write_outputs(bridge, result, m: dict, *, json_path=None, plot_path=None, csv_path=None,
                  mission=None) -> None:
    if csv_path:
        result.log.write_csv(csv_path)
    if json_path:
        text = json.dumps(m, indent=2, sort_keys=True, allow_nan=False)
        if json_path == "-":
            print(text)
        else:
            with open(json_path, "w") as fh:
                fh.write(text + "\n")
    if plot_path and result.log.rows:
        from tools.plots import plot_flight

        dt = 1.0 / bridge.cfg.rate_hz
        cmd = ref = None
        if mission is not None:
            try:
                cmd, ref = flight_tilt(result.log, mission, bridge.ctl.params, dt)
            except ImportError:  # no scipy: no spectrum
                pass
        plot_flight(result.log, plot_path, title=f"{m['scenario']} flight ({m['outcome']})",
                    tilt=None if cmd is None else (cmd, ref, dt, m.get("tilt_oscillation")))
