"""Metrics of a closed-loop run, as a JSON-safe dict (no NaN or inf: ``None`` instead).

The tracking errors and input peaks/jumps come from :func:`gs_core.metrics.tracking_metrics`,
the one implementation shared with ``gsq fly``; this module adds what only a simulation knows
(true state: tilt, observer error) and the run's settings.

Errors are the true state minus the output reference at the control instants t_k; yaw errors
are shortest-way (wrapped to (-pi, pi]). Keys (units in the names):

==========================  ==================================================================
scenario, scheduler,        what ran (``psi_tol``: switch tolerance, or the sector width of
control, feedback, psi_tol  sector/interp; ``None`` for fixed/exact)
duration_s, t_end_s         requested simulated time; time reached (less when diverged)
diverged, diverged_reason   bool; ``None`` or why the run stopped
rmse_pos_m, rmse_x_m, ...   RMS position error (3-D norm and per axis), RMS yaw error
max_pos_err_m               largest 3-D position error
lag_m                       mean 3-D position error over the second half of the run (the
                            steady tracking lag, without the start transient)
final_pos_err_m,            at the last sample
final_yaw_err_rad           (absolute, shortest way)
switches                    gain switches of the scheduler
u_peak                      max |u_i| over the run (4)
u_jump_max                  max |u_i[k+1] - u_i[k]| between consecutive control steps (4)
saturated_frac              fraction of steps each input was clipped by the controller (4)
observer_err_at_3s          output feedback: norm of the (x, y, z, psi) a-priori estimate error
                            at t = 3 s (psi shortest way); ``None`` for state feedback or runs
                            shorter than 3 s
max_tilt_deg                largest tilt
tilt_oscillation            the verdict of :func:`gs_core.spectrum.oscillation` on the tilt
                            command (:func:`tilt_command`) against the reference's own tilt
                            (``reference_tilt``, when given): oscillation (bool or None),
                            axis, freq_hz, amp_deg, peak_frac, held_frac, windows, reason
wall_s, realtime_factor     wall-clock time of the loop; simulated s per wall s
feedforward, seed, ...      run options
==========================  ==================================================================
"""
from __future__ import annotations

import json

import numpy as np

from gs_core.angles import wrap_pi_array
from gs_core.metrics import json_safe, tracking_metrics
from gs_core.model import IPHI, IPOS, IPSI, ITHETA, IX, IY, IZ
from gs_core.spectrum import oscillation, world_tilt

__all__ = ["metrics", "metrics_runs", "json_safe", "dumps", "observer_error_at", "tilt_command", "OBSERVER_T"]

#: time at which the observer error is reported, s (the thesis' figures 5.15, 5.17 span 0..3 s)
OBSERVER_T = 3.0


def dumps(d: dict, **kw) -> str:
    """JSON text of a metrics dict; refuses NaN/inf (there are none after :func:`json_safe`)."""
    return json.dumps(json_safe(d), allow_nan=False, **kw)


#: most runs whose metrics are computed in one stack (memory: the spectra of a 30 s run at
#: 100 Hz take about 0.7 MB)
STACK = 64


def metrics(result, *, seed=None, scenario: str | None = None, reference_tilt=None, **extra) -> dict:
    """Summarise a :class:`sim.closed_loop.SimResult` (see the module docstring for keys).

    Parameters
    ----------
    result : SimResult
    seed : int, optional
        Noise seed of the run, recorded as ``seed``.
    scenario : str, optional
        Scenario name (default: ``result.scenario``).
    reference_tilt : ndarray, shape (M, 2), optional
        The reference's own (pitch, roll), rad, every ``result.dt``
        (:func:`gs_core.spectrum.reference_tilt`): its spectrum is not counted as oscillation.
    **extra
        Further JSON-able entries (e.g. scenario parameters), added as they are.
    """
    return metrics_runs([result], seeds=[seed], scenario=scenario, reference_tilt=reference_tilt,
                        extras=[extra])[0]


def metrics_runs(results, *, seeds=None, scenario: str | None = None, reference_tilt=None,
                 extras=None) -> list[dict]:
    """:func:`metrics` of several runs, computed together: a list equal, dict for dict, to one
    :func:`metrics` call per run (how a batched sweep computes its rows).

    Runs of the same length and sample period (and record widths) are stacked, at most
    :data:`STACK` at a time, and their tracking errors, input peaks, saturation, tilt and
    tilt-command spectra computed in one call each (:func:`gs_core.metrics.tracking_metrics`,
    :func:`gs_core.spectrum.oscillation` with a leading run axis; the reference's spectrum
    once). The observer error at 3 s and the JSON conversion stay per run.

    Parameters
    ----------
    results : list of SimResult
    seeds : list, optional
        Per run, as ``seed`` of :func:`metrics` (default: all None).
    scenario, reference_tilt
        As :func:`metrics`, shared by every run.
    extras : list of dict, optional
        Per run, as ``**extra`` of :func:`metrics`.
    """
    results = list(results)
    nr = len(results)
    seeds = [None] * nr if seeds is None else list(seeds)
    extras = [{}] * nr if extras is None else list(extras)
    if len(seeds) != nr or len(extras) != nr:
        raise ValueError("metrics_runs: one seed and one extras dict per result")
    groups: dict = {}
    for i, res in enumerate(results):
        key = (res.n, res.dt, bool(res.profile_model), res.x.shape, res.x_hat.shape, res.r.shape,
               res.u.shape, res.saturated.shape)
        groups.setdefault(key, []).append(i)
    parts: list = [None] * nr
    try:
        for idx in groups.values():
            for c in range(0, len(idx), STACK):
                chunk = idx[c:c + STACK]
                for i, g in zip(chunk, _stacked([results[i] for i in chunk], reference_tilt)):
                    parts[i] = g
    except ValueError:
        if nr == 1:
            raise
        # the error of the first run that raises, as one call per run would give it
        for res in results:
            _stacked([res], reference_tilt)
        raise
    return [_assemble(res, parts[i], seeds[i], scenario, extras[i])
            for i, res in enumerate(results)]


def _stacked(runs, reference_tilt) -> list[tuple]:
    """(tracking metrics, saturated/tilt dict, tilt_oscillation) of runs of one length."""
    res0 = runs[0]
    n = res0.n
    X = np.stack([res.x for res in runs])
    U = np.stack([res.u for res in runs])
    r0 = res0.r  # a batch's runs share one reference array (sim.batch): broadcast, not stacked
    R = np.broadcast_to(r0, (len(runs),) + r0.shape) if all(res.r is r0 for res in runs) else \
        np.stack([res.r for res in runs])
    track = tracking_metrics(X[..., IPOS], X[..., IPSI], R, U)
    if n == 0:
        more = [dict(saturated_frac=[None] * 4, max_tilt_deg=None, observer_err_at_3s=None)
                for _ in runs]
    else:
        sat = _saturated_frac(np.stack([res.saturated for res in runs]))
        cos_tilt = np.clip(np.cos(X[..., ITHETA]) * np.cos(X[..., IPHI]), -1.0, 1.0)
        lowest = np.min(cos_tilt, axis=-1)
        more = [dict(saturated_frac=sat[j].tolist(),
                     max_tilt_deg=float(np.degrees(np.arccos(lowest[j]))),
                     observer_err_at_3s=observer_error_at(res, OBSERVER_T))
                for j, res in enumerate(runs)]
    # the commanded attitudes stacked, not the records they are taken from
    att = np.stack([_command_attitude(res.u, res.x_hat, res0.profile_model) for res in runs])
    osc = oscillation(world_tilt(att), res0.dt, reference=reference_tilt)
    return list(zip(track, more, osc))


def _saturated_frac(sat: np.ndarray) -> np.ndarray:
    """``np.mean(sat, axis=1)`` of the clip flags ``sat`` (R, n, 4), shape (R, 4): the same
    numbers (a count over n), counted one input at a time along the long axis n (many times
    faster than a reduction across rows of 4)."""
    return np.stack([np.count_nonzero(sat[..., i], axis=-1) for i in range(sat.shape[-1])],
                    axis=-1) / sat.shape[1]


def _assemble(res, part, seed, scenario, extra) -> dict:
    """The metrics dict of one run from its stacked parts (the key order of :func:`metrics`)."""
    track, more, osc = part
    d: dict = {
        "scenario": scenario if scenario is not None else res.scenario,
        "scheduler": res.scheduler,
        "control": res.control,
        "feedback": res.feedback,
        "psi_tol": res.psi_tol,
        "n_sectors": res.n_sectors,
        "feedforward": bool(res.feedforward),
        "start": res.start,
        "seed": seed,
        "duration_s": res.duration,
        "t_end_s": res.t_end,
        "dt_s": res.dt,
        "plant_rate_hz": res.plant_rate,
        "steps": res.n,
        "diverged": bool(res.diverged),
        "diverged_reason": res.reason or None,
        "schedule_warning": res.schedule_warning or None,
    }
    # the tracking errors and input peaks/jumps: one implementation with ``gsq fly``
    d.update(track)
    d.update(more)
    d["tilt_oscillation"] = osc
    d.update(
        switches=int(res.switches),
        wall_s=float(res.wall_s),
        realtime_factor=res.realtime_factor,
        x_hat0_error=None if res.x_hat0_error is None else res.x_hat0_error.tolist(),
        wind=None if res.wind is None else res.wind.tolist(),
        output_noise=None if res.output_noise is None else res.output_noise.tolist(),
        state_noise=None if res.state_noise is None else res.state_noise.tolist(),
    )
    d.update(extra)
    return json_safe(d)


def tilt_command(result) -> np.ndarray:
    """The tilt the core commanded at each step (:func:`gs_core.spectrum.world_tilt` of the
    commanded attitude), rad, shape (n, 2) (or (n - 1, 2)): for a profile-model table the
    attitude setpoint u2..u4; for a thesis-model table the observer's next-step attitude,
    x_hat(k + 1), which is what the bridge sends as the attitude setpoint
    (:func:`mavbridge.setpoint.attitude_setpoint`, before its tilt clip)."""
    res = result
    return world_tilt(_command_attitude(res.u, res.x_hat, res.profile_model))


def _command_attitude(u, x_hat, profile_model: bool) -> np.ndarray:
    """The commanded attitude of :func:`tilt_command` (theta, phi, psi), from ``u`` (n, 4) and
    ``x_hat`` (n, >= 6): shape (n, 3) or (n - 1, 3), a view of ``u`` or ``x_hat``."""
    if profile_model:
        return u[:, 1:4]
    return x_hat[1:, ITHETA:IPSI + 1]  # theta, phi, psi: consecutive in the model's state


def observer_error_at(result, t: float) -> float | None:
    """Norm of the (x, y, z, psi) estimate error (psi shortest way) at the sample nearest
    ``t``; ``None`` for state feedback or a run that did not reach ``t``."""
    res = result
    if res.feedback != "output" or res.n == 0 or res.t[-1] + 0.5 * res.dt < t:
        return None
    k = int(np.argmin(np.abs(res.t - t)))
    e = res.x_hat[k] - res.x[k]
    v = np.array([e[IX], e[IY], e[IZ], wrap_pi_array(e[IPSI])])
    return float(np.linalg.norm(v))
