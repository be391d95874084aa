"""Figures of a closed-loop run in the style of the thesis' chapter 5 (matplotlib, Agg).

:func:`plot_result` writes ONE PNG with these panels:

- the path, x-y (3-D for scenarios that climb: helix, lissajous, or any reference whose z
  varies by more than 1 m), coloured by the active sector, reference dashed (figs 5.2, 5.5,
  5.6, 5.8);
- x, y, z, psi against time, state solid blue, reference dashed green (figs 5.7, 5.9);
- the inputs u1..u4 against time coloured by the active sector, broken at every switch so the
  discontinuities show (figs 5.23-5.27);
- output feedback only: the observer x^ (dashed green) against the state x (solid blue) for
  the first 3 s, eight panels x, y, z, psi, xd, yd, theta, phi (figs 5.15, 5.17, 5.20);
- when the tilt command is given: its spectrum (world x and y, :mod:`gs_core.spectrum`) against
  the reference's own, the verdict on sustained oscillation in the title and its peak marked.

:func:`plot_flight` draws the first four rows of the same figure from a ``gsq fly`` flight log
(:class:`mavbridge.flightlog.FlightLog`: measured position and yaw instead of the true state,
the flight phases marked), and the spectrum of the setpoints the bridge sent.

matplotlib is imported inside the functions (``gsq`` on a companion computer never needs it)
and only its object-oriented API with the Agg canvas is used: no pyplot, no global backend
switch, no window.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from gs_core.angles import wrap_pi_array
from gs_core.model import IPOS, IPSI

__all__ = ["plot_result", "plot_flight", "plot_identification", "sector_colours"]

_STATE_LABELS = ("x (m)", "y (m)", "z (m)", r"$\theta$ (rad)", r"$\phi$ (rad)", r"$\psi$ (rad)",
                 r"$\dot x$ (m/s)", r"$\dot y$ (m/s)", r"$\dot z$ (m/s)", r"$\dot\theta$ (rad/s)",
                 r"$\dot\phi$ (rad/s)", r"$\dot\psi$ (rad/s)")
_U_LABELS = (r"$u_1$ (m/s$^2$)", r"$u_2$ (rad/s$^2$)", r"$u_3$ (rad/s$^2$)", r"$u_4$ (rad/s$^2$)")
_OBSERVER_STATES = (0, 1, 2, 5, 6, 7, 3, 4)
_STATE_COLOUR, _REF_COLOUR = "tab:blue", "tab:green"


def sector_colours(sectors: np.ndarray):
    """RGBA colour per sample: 18 distinct colours (tab20 without its greys, dark shades
    first so that neighbouring sectors differ in hue), cycled by sector index."""
    from matplotlib import colormaps

    cmap = colormaps["tab20"]
    order = [i for i in list(range(0, 20, 2)) + list(range(1, 20, 2)) if i not in (14, 15)]
    palette = np.array([cmap(i) for i in order])
    return palette[np.asarray(sectors, dtype=int) % len(palette)]


def _segments(t: np.ndarray, v: np.ndarray, sectors: np.ndarray, break_at_switch: bool):
    """Line segments (t_k, v_k) -> (t_k+1, v_k+1) and their colours (sector at k); segments
    across a sector change are dropped when ``break_at_switch``."""
    n = len(t)
    if n < 2:
        return np.zeros((0, 2, 2)), np.zeros((0, 4))
    seg = np.stack([np.column_stack([t[:-1], v[:-1]]), np.column_stack([t[1:], v[1:]])], axis=1)
    col = sector_colours(sectors[:-1])
    if break_at_switch:
        keep = sectors[1:] == sectors[:-1]
        seg, col = seg[keep], col[keep]
    return seg, col


def _is_3d(result) -> bool:
    if result.scenario in ("helix", "lissajous"):
        return True
    return result.n > 0 and float(np.ptp(result.r[:, 2])) > 1.0


def _path_panel(fig, spec, result):
    x, r, sec = result.x, result.r, result.sector
    colours = sector_colours(sec[:-1]) if result.n > 1 else np.zeros((0, 4))
    if _is_3d(result):
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        ax = fig.add_subplot(spec, projection="3d")
        ax.plot(r[:, 0], r[:, 1], r[:, 2], "--", color="0.45", lw=1.0, label="reference")
        if result.n > 1:
            seg = np.stack([x[:-1, :3], x[1:, :3]], axis=1)
            ax.add_collection3d(Line3DCollection(seg, colors=colours, linewidths=2.0))
        ax.set_zlabel("z (m)")
        pts = np.vstack([x[:, :3], r[:, :3]])
        lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
        pad = 0.05 * np.maximum(hi - lo, 1.0)
        ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
        ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
        ax.set_zlim(lo[2] - pad[2], hi[2] + pad[2])
        end = x[-1, :3]
        ax.scatter(*x[0, :3], color="k", marker="o", s=20, label="start")
        if result.diverged:
            ax.scatter(*end, color="red", marker="x", s=60, label="diverged")
    else:
        from matplotlib.collections import LineCollection

        ax = fig.add_subplot(spec)
        ax.plot(r[:, 0], r[:, 1], "--", color="0.45", lw=1.0, label="reference")
        if result.n > 1:
            seg = np.stack([x[:-1, :2], x[1:, :2]], axis=1)
            ax.add_collection(LineCollection(seg, colors=colours, linewidths=2.0))
        ax.set_aspect("equal", adjustable="datalim")
        ax.autoscale_view()
        ax.plot(x[0, 0], x[0, 1], "ko", ms=4, label="start")
        if result.diverged:
            ax.plot(x[-1, 0], x[-1, 1], "rx", ms=9, mew=2, label="diverged")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"path, coloured by sector ({result.switches} switches)", fontsize=10)
    ax.legend(fontsize=8, loc="best")
    return ax


def _time_panel(ax, t, v, ref=None, label="", dashed_name="reference", state_name="state"):
    ax.plot(t, v, "-", color=_STATE_COLOUR, lw=1.3, label=state_name)
    if ref is not None:
        ax.plot(t, ref, "--", color=_REF_COLOUR, lw=1.3, label=dashed_name)
    ax.set_ylabel(label)
    ax.grid(True, alpha=0.3)


def _title(result, metrics: dict | None) -> tuple[str, str]:
    tol = "" if result.psi_tol is None else f", psi_tol {result.psi_tol:.4g} rad"
    head = (f"{result.scenario or 'trajectory'}: {result.scheduler}{tol}, {result.control.upper()}, "
            f"{result.feedback} feedback{', feedforward' if result.feedforward else ''}, "
            f"{result.t_end:.1f}/{result.duration:.1f} s")
    if result.diverged:
        sub = f"DIVERGED at t = {result.t_end:.2f} s: {result.reason}"
    elif metrics:
        sub = (f"rmse pos {metrics.get('rmse_pos_m', float('nan')):.3g} m, max "
               f"{metrics.get('max_pos_err_m', float('nan')):.3g} m, rmse yaw "
               f"{metrics.get('rmse_yaw_rad', float('nan')):.3g} rad")
    else:
        sub = "ok"
    return head, sub


def _nanminmax(v: np.ndarray) -> tuple[float, float]:
    f = v[np.isfinite(v)]
    return (float(f.min()), float(f.max())) if f.size else (-1.0, 1.0)


def _draw_main(fig, gs, result, *, state_name: str = "state", phases=None) -> None:
    """Rows 0-3 of the figure: path, states vs reference, inputs by sector, errors."""
    t = result.t
    _path_panel(fig, gs[0:2, 0:2], result)

    # states against the reference (figures 5.7, 5.9)
    for i, (row, col, si, ri) in enumerate(((0, 2, 0, 0), (0, 3, 1, 1), (1, 2, 2, 2), (1, 3, 5, 3))):
        ax = fig.add_subplot(gs[row, col])
        _time_panel(ax, t, result.x[:, si], result.r[:, ri], _STATE_LABELS[si],
                    state_name=state_name)
        _mark_phases(ax, phases)
        if i == 0:
            ax.legend(fontsize=8, loc="best")
        ax.set_xlabel("t (s)")

    # inputs coloured by sector, broken at switches (figures 5.23-5.27)
    from matplotlib.collections import LineCollection

    for i in range(4):
        ax = fig.add_subplot(gs[2, i])
        seg, col = _segments(t, result.u[:, i], result.sector, break_at_switch=True)
        ax.add_collection(LineCollection(seg, colors=col, linewidths=1.2))
        lo, hi = _nanminmax(result.u[:, i])
        pad = 0.05 * max(hi - lo, 1e-3)
        ax.set_xlim(float(t[0]), float(t[-1]) if t[-1] > t[0] else float(t[0]) + result.dt)
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(_U_LABELS[i])
        ax.set_xlabel("t (s)")
        ax.grid(True, alpha=0.3)
        if i == 0:
            ax.set_title("inputs, coloured by sector", fontsize=10, loc="left")

    # position error and yaw error: what the metrics summarise
    e = np.linalg.norm(result.x[:, IPOS] - result.r[:, :3], axis=1)
    e_psi = wrap_pi_array(result.x[:, IPSI] - result.r[:, 3])
    ax = fig.add_subplot(gs[3, 0:2])
    _mark_phases(ax, phases, label=True)
    ax.plot(t, e, color=_STATE_COLOUR, lw=1.2)
    ax.set_ylabel("|position error| (m)")
    ax.set_xlabel("t (s)")
    ax.grid(True, alpha=0.3)
    ax = fig.add_subplot(gs[3, 2:4])
    ax.plot(t, e_psi, color=_STATE_COLOUR, lw=1.2)
    ax.set_ylabel("yaw error (rad, shortest way)")
    ax.set_xlabel("t (s)")
    ax.grid(True, alpha=0.3)


def _mark_phases(ax, phases, label: bool = False) -> None:
    """Dotted vertical lines at the start of each flight phase [(t, name), ...]."""
    for t0, name in phases or ():
        ax.axvline(t0, color="0.5", ls=":", lw=1.0)
        if label:
            ax.text(t0, 1.0, f" {name}", transform=ax.get_xaxis_transform(), fontsize=8,
                    va="top", ha="left", color="0.35")


def _spectrum_row(fig, spec_gs, tilt, ref, dt: float, verdict: dict | None) -> None:
    """One row: amplitude spectral density of the tilt command (x, y) against the reference's
    own (dashed), the searched band shaded, the verdict's peak marked."""
    from gs_core.spectrum import F_HI_HZ, F_LO_HZ, tilt_spectrum

    ax = fig.add_subplot(spec_gs)
    spec = tilt_spectrum(tilt, dt) if tilt is not None else None
    if spec is None:
        ax.text(0.5, 0.5, "tilt command: leg too short for a spectrum", ha="center", va="center")
        ax.set_axis_off()
        return
    rs = tilt_spectrum(ref, dt) if ref is not None else None
    f = spec.f
    keep = f <= min(F_HI_HZ, 0.5 / dt)
    for i, (name, colour) in enumerate((("x", "tab:blue"), ("y", "tab:orange"))):
        ax.semilogy(f[keep], np.degrees(np.sqrt(spec.psd[keep, i])) + 1e-6, color=colour, lw=1.3,
                    label=f"command {name}")
        if rs is not None:
            ax.semilogy(f[keep], np.degrees(np.sqrt(rs.psd[keep, i])) + 1e-6, "--", color=colour,
                        lw=1.0, label=f"reference {name}")
    ax.axvspan(0.0, F_LO_HZ, color="0.9", zorder=0)
    if verdict and verdict.get("freq_hz") is not None:
        ax.axvline(verdict["freq_hz"], color="red" if verdict.get("oscillation") else "0.4", ls=":")
    ax.set_xlim(0.0, float(f[keep][-1]))
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel(r"tilt command (deg/$\sqrt{Hz}$)")
    ax.grid(True, alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="upper right", ncol=2)
    head = f"tilt command spectrum (Welch, {spec.window_s:g} s windows)"
    if verdict:
        head += ": " + verdict.get("reason", "")
    ax.set_title(head, fontsize=10, loc="left",
                 color="red" if verdict and verdict.get("oscillation") else "black")


def plot_result(result, path, *, metrics: dict | None = None, observer_window: float = 3.0,
                reference_tilt=None, dpi: int = 90) -> Path:
    """Write the figure of a :class:`sim.closed_loop.SimResult` as one PNG at ``path``.

    Parameters
    ----------
    result : SimResult
    path : str or Path
        Output file (PNG; other extensions matplotlib knows work too).
    metrics : dict, optional
        :func:`sim.metrics.metrics` of the run, shown in the title (and its
        ``tilt_oscillation`` over the spectrum).
    observer_window : float
        Length of the observer-vs-state window from t = 0, s (output feedback).
    reference_tilt : ndarray, shape (M, 2), optional
        The reference's own tilt (:func:`gs_core.spectrum.reference_tilt`), drawn dashed in
        the spectrum.
    dpi : int

    Returns
    -------
    Path
        The file written.
    """
    from matplotlib.figure import Figure

    from sim.metrics import tilt_command

    path = Path(path)
    obs = result.feedback == "output" and result.n > 0
    nrows = 4 + (2 if obs else 0) + 1
    height = 3.0 * nrows + 0.8
    fig = Figure(figsize=(17, height), dpi=dpi)
    # fixed margins (constrained layout doubles the drawing time of these 20+ axes)
    gs = fig.add_gridspec(nrows, 4, left=0.05, right=0.99, bottom=0.65 / height,
                          top=1.0 - 1.05 / height, wspace=0.28, hspace=0.45)
    head, sub = _title(result, metrics)
    fig.suptitle(head + "\n" + sub, fontsize=12, color="red" if result.diverged else "black",
                 y=1.0 - 0.12 / height, va="top")

    if result.n == 0:
        ax = fig.add_subplot(gs[:, :])
        ax.text(0.5, 0.5, "no samples recorded", ha="center", va="center")
        ax.set_axis_off()
        fig.savefig(path)
        return path

    _draw_main(fig, gs, result)
    t = result.t

    # observer against the state for the first seconds (figures 5.15, 5.17)
    if obs:
        m = t <= observer_window + 1e-9
        for j, si in enumerate(_OBSERVER_STATES):
            ax = fig.add_subplot(gs[4 + j // 4, j % 4])
            _time_panel(ax, t[m], result.x[m, si], result.x_hat[m, si], _STATE_LABELS[si],
                        dashed_name="observer")
            ax.set_xlabel("t (s)")
            if j == 0:
                ax.legend(fontsize=8, loc="best")
                ax.set_title(f"observer (dashed) vs state, first {observer_window:g} s",
                             fontsize=10, loc="left")
    _spectrum_row(fig, gs[nrows - 1, :], tilt_command(result), reference_tilt, result.dt,
                  (metrics or {}).get("tilt_oscillation"))
    fig.savefig(path)
    return path


def plot_flight(log, path, *, title: str | None = None, tilt=None, dpi: int = 90) -> Path:
    """Write the figure of a ``gsq fly`` flight log as one PNG at ``path``.

    Parameters
    ----------
    log : mavbridge.flightlog.FlightLog
        Rows of the flight (``column(name)`` gives a column; names as in its ``COLUMNS``).
    path : str or Path
    title : str, optional
    tilt : tuple, optional
        ``(command, reference, dt, verdict)`` of the mission leg
        (:func:`tools.flight_report.flight_tilt`, the ``tilt_oscillation`` of the metrics): the
        spectrum row is drawn when given.
    dpi : int

    Returns
    -------
    Path
        The file written.

    Notes
    -----
    The "state" drawn is the telemetry (meas_x, meas_y, meas_z, meas_psi; pitch and roll from
    the controller's estimate): a real vehicle's true state is unknown.
    """
    from types import SimpleNamespace

    from matplotlib.figure import Figure

    path = Path(path)
    col = log.column
    t = col("t")
    n = int(t.shape[0])
    x = np.full((n, 12), np.nan)
    for i, name in ((0, "meas_x"), (1, "meas_y"), (2, "meas_z"), (5, "meas_psi")):
        x[:, i] = col(name)
    for i in (3, 4, 6, 7, 8, 9, 10, 11):
        x[:, i] = col(f"xhat_{i}")
    r = np.column_stack([col(c) for c in ("ref_x", "ref_y", "ref_z", "ref_psi")]) if n else \
        np.zeros((0, 4))
    if n:  # telemetry yaw is wrapped: draw it next to the (unwrapped) reference
        x[:, IPSI] = r[:, 3] + wrap_pi_array(x[:, IPSI] - r[:, 3])
    u = np.column_stack([col(c) for c in ("u1", "u2", "u3", "u4")]) if n else np.zeros((0, 4))
    sector = np.nan_to_num(col("sector"), nan=-1.0).astype(int) if n else np.zeros(0, int)
    sw = col("switches")
    phase = col("phase")
    phases = [(float(t[k]), str(phase[k])) for k in range(n) if k == 0 or phase[k] != phase[k - 1]]
    dt = float(np.median(np.diff(t))) if n > 1 else 0.01
    res = SimpleNamespace(t=t, x=x, r=r, u=u, sector=sector, n=n, dt=dt, scenario=None,
                          switches=int(sw[-1] - sw[0]) if n else 0, diverged=False)

    nrows = 4 + (1 if tilt is not None else 0)
    height = 3.0 * nrows + 0.8
    fig = Figure(figsize=(17, height), dpi=dpi)
    gs = fig.add_gridspec(nrows, 4, left=0.05, right=0.99, bottom=0.65 / height,
                          top=1.0 - 1.05 / height, wspace=0.28, hspace=0.45)
    fig.suptitle(title or "flight", fontsize=12, y=1.0 - 0.12 / height, va="top")
    if n == 0:
        ax = fig.add_subplot(gs[:, :])
        ax.text(0.5, 0.5, "no samples recorded", ha="center", va="center")
        ax.set_axis_off()
    else:
        _draw_main(fig, gs, res, state_name="telemetry", phases=phases)
        if tilt is not None:
            _spectrum_row(fig, gs[4, :], *tilt)
    fig.savefig(path)
    return path


def plot_identification(result, path, *, title: str | None = None, dpi: int = 90) -> Path:
    """Measured vs modelled attitude response per axis of ``gsq identify`` as one PNG.

    Parameters
    ----------
    result : gs_core.identify.IdentifyResult
        ``series`` holds, per axis (pitch, roll, yaw), the measured angle, the fitted model's
        response and the setpoint (rad).
    path : str or Path
    title : str, optional
    dpi : int

    Returns
    -------
    Path
        The file written.
    """
    from matplotlib.figure import Figure

    path = Path(path)
    s = result.series
    t = np.asarray(s["t"], dtype=float)
    t0 = float(t[0]) if t.shape[0] else 0.0
    axes = ("roll", "pitch", "yaw")
    height = 2.6 * len(axes) + 1.0
    fig = Figure(figsize=(14, height), dpi=dpi)
    gs = fig.add_gridspec(len(axes), 1, left=0.07, right=0.98, bottom=0.55 / height,
                          top=1.0 - 0.9 / height, hspace=0.45)
    fig.suptitle(title or f"gsq identify: {result.profile.name}", fontsize=12,
                 y=1.0 - 0.12 / height, va="top")
    for k, name in enumerate(axes):
        ax = fig.add_subplot(gs[k, 0])
        d = s[name]
        f = result.axes[name]
        ax.step(np.asarray(d["t_sp"]) - t0, np.degrees(d["setpoint"]), where="post",
                color="0.6", lw=1.0, label="setpoint")
        ax.plot(t - t0, np.degrees(d["measured"]), color=_STATE_COLOUR, lw=1.2, label="measured")
        ax.plot(t - t0, np.degrees(d["model"]), "--", color=_REF_COLOUR, lw=1.2,
                label="model")
        ax.set_xlim(0.0, float(t[-1] - t0) if t.shape[0] else 1.0)
        ax.set_ylabel(f"{name} (deg)")
        ax.set_title(f"{name}: wn {f.wn:.2f} rad/s, zeta {f.zeta:.2f}, delay {1000 * f.delay:.0f} ms"
                     f" (63 % step time {1000 * f.lag63:.0f} ms); rms {np.degrees(f.rms):.2f} deg, "
                     f"r2 {f.r2:.3f}", fontsize=9)
        ax.grid(True, alpha=0.3)
        if k == 0:
            ax.legend(loc="upper right", fontsize=8)
    fig.axes[-1].set_xlabel("t (s) since the start of the fit window")
    fig.savefig(path)
    return path
