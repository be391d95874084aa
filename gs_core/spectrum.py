"""Spectrum of the tilt commands and a verdict on sustained oscillation (numpy in/out, no I/O).

The tilt command is the commanded attitude's tilt: the attitude setpoint the bridge sent, or
offline the command the core gave (:func:`sim.metrics.tilt_command`), as the direction of its
thrust axis in the *world* frame (:func:`world_tilt`: the model's ZYX angles theta, phi, psi of
thesis §4.1 turned by the yaw, so that x is the tilt towards world +x (east) and y towards world
-y, as pitch and roll are at yaw 0). In the world frame the reference's own tilt is its
acceleration's direction: the thesis' circle is a 0.05 Hz sinusoid of 2.9 deg whatever its
yaw, the Lissajous' tones are at 0.064 and 0.095 Hz; in the body frame a tangent yaw (and any
yaw tracking error) would mix them up to the yaw's own frequencies.

Its spectrum is Welch's: Hann windows of ``window_s`` seconds, half overlapping, each detrended
linearly, zero-padded four times (a finer frequency grid, the same density), one-sided power
spectral density in rad^2/Hz (``scipy.signal``, imported inside the functions).

The rule (:func:`oscillation`), per axis (x, y), on the mission leg:

1. The *excess* spectrum: the command's PSD minus the reference's own tilt PSD
   (:func:`reference_tilt`, the flatness tilt of the same trajectory, same windows), clipped at
   0: what the trajectory itself asks for is not an oscillation. Without a reference the
   command's own PSD is used.
2. The peak: the largest excess between ``f_lo`` (0.15 Hz: three times the circle's frequency)
   and ``f_hi`` (5 Hz, or the Nyquist frequency if lower). Its band is the peak +- 1.5 / window
   (the Hann window's main lobe of a sinusoid, most of its power).
3. Its amplitude: that of the sinusoid with the band's excess power, ``sqrt(2 * power)``
   (within 10 % for a pure sinusoid of two or more periods per window).
4. **Sustained oscillation** when all three hold: the amplitude is at least ``min_amp_deg``
   (3 deg; the controller oscillation seen on the real stacks was 17-25 deg at 0.33-0.35 Hz),
   the band holds at least ``min_peak_frac`` (half) of the excess power from ``f_lo`` to
   ``f_hi`` (a narrow peak, not broadband noise or tracking corrections), and it holds its
   power to the end of the leg: the peak's band, in single windows, reaches ``min_amp_deg`` in
   the last window and in at least ``min_held_frac`` (3/4) of the windows from the first one
   where it does (its onset) to the end, at least two windows (1.5 window lengths). A
   transient (the approach's correction, a z step's kick) decays and is in one or two windows;
   an oscillation that grows (a loop going unstable) holds from its onset on. (A kick of 3 deg
   or more still ringing in the last window, its last 6 s, can pass as held.)

The leg must span at least two windows (about 9 s with the default 6 s windows, half
overlapping); a shorter one has no verdict (``None``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["WINDOW_S", "F_LO_HZ", "F_HI_HZ", "MIN_AMP_DEG", "MIN_PEAK_FRAC", "MIN_HELD_FRAC",
           "AXES", "TiltSpectrum", "world_tilt", "tilt_spectrum", "oscillation", "reference_tilt"]

#: Welch window, s (resolution 1/6 Hz; two periods of a 0.33 Hz oscillation per window)
WINDOW_S = 6.0
#: lowest frequency searched, Hz (three times the thesis' circle, 0.05 Hz)
F_LO_HZ = 0.15
#: highest frequency searched, Hz (capped at the Nyquist frequency)
F_HI_HZ = 5.0
#: smallest amplitude called an oscillation, deg
MIN_AMP_DEG = 3.0
#: smallest share of the searched band's excess power in the peak's band
MIN_PEAK_FRAC = 0.5
#: smallest share of windows, from its onset to the end of the leg, in which the peak reaches MIN_AMP_DEG
MIN_HELD_FRAC = 0.75
#: half-width of the peak's band, in 1 / window
_LOBE = 1.5
AXES = ("x", "y")


@dataclass(frozen=True)
class TiltSpectrum:
    """Welch spectrum of a tilt command.

    Attributes
    ----------
    f : ndarray, shape (F,)
        Frequencies, Hz.
    psd : ndarray, shape (F, 2) (or (R, F, 2) for R runs)
        Mean PSD over the windows, (x, y) of :func:`world_tilt`, rad^2/Hz.
    windows : ndarray, shape (F, 2, W) (or (R, F, 2, W))
        PSD of each window, rad^2/Hz.
    window_s : float
        Window length, s.
    """

    f: np.ndarray
    psd: np.ndarray
    windows: np.ndarray
    window_s: float


def world_tilt(att) -> np.ndarray:
    """The tilt of attitudes in the world frame.

    Parameters
    ----------
    att : array_like, shape (N, 3) or (R, N, 3)
        Model ZYX Euler angles (theta pitch, phi roll, psi yaw), rad (ENU/FLU, thesis §4.1);
        with a leading axis, R runs at once (the same values as one call per run, element
        for element).

    Returns
    -------
    ndarray, shape (N, 2) or (R, N, 2)
        (x, y), rad: the thrust axis b = Rz(psi) Ry(theta) Rx(phi) e_z as the flatness map
        writes a tilt (:func:`gs_core.flatness.full_reference`), in the world frame:
        x = atan2(b_x, b_z) (towards world +x), y = atan2(-b_y, hypot(b_x, b_z)) (towards
        world -y); at psi = 0 they are theta and phi.
    """
    a = np.asarray(att, dtype=float)
    if a.ndim not in (2, 3) or a.shape[-1] != 3:
        raise ValueError(f"att must have shape (N, 3) or (R, N, 3) (theta, phi, psi in rad), "
                         f"got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("att must be finite")
    th, ph, ps = a[..., 0], a[..., 1], a[..., 2]
    cph = np.cos(ph)
    bx, by, bz = np.sin(th) * cph, -np.sin(ph), np.cos(th) * cph
    c, s = np.cos(ps), np.sin(ps)
    wx, wy = c * bx - s * by, s * bx + c * by
    return np.stack([np.arctan2(wx, bz), np.arctan2(-wy, np.hypot(wx, bz))], axis=-1)


def _tilt(name: str, a) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim not in (2, 3) or a.shape[-1] != 2:
        raise ValueError(f"{name} must have shape (N, 2) or (R, N, 2) (x, y tilt of world_tilt, rad), "
                         f"got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    return a


def _nperseg(dt: float, window_s: float) -> int:
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0 s, got {dt!r}")
    if not (math.isfinite(window_s) and window_s > 0):
        raise ValueError(f"window_s must be a finite number > 0 s, got {window_s!r}")
    n = int(round(window_s / dt))
    if n < 8:
        raise ValueError(f"window_s {window_s} s is fewer than 8 samples of dt {dt} s")
    return n


def _detrend_linear(d: np.ndarray) -> np.ndarray:
    """Linear detrend of segments along their last axis, each on its own.

    Parameters
    ----------
    d : ndarray, shape (..., nperseg)
        Segments (e.g. (R, 2, W, nperseg): R runs, 2 axes, W windows), rad.

    Returns
    -------
    ndarray, shape as ``d``
        Each segment minus its least-squares line, rad, from the closed form: the segment's
        mean and its slope against the centred sample index (orthogonal to the constant, so
        the two are independent sums).

    Notes
    -----
    Not ``scipy.signal.detrend(type="linear")`` (what ``spectrogram(detrend="linear")``
    calls): it fits all the segments in one least-squares call, whose bits depend on how many
    segments there are, so stacked runs would not get their own call's spectrum, and one call
    per run cost about as much as the FFTs. Here each sum runs along one segment's own
    contiguous samples (numpy's pairwise sum of that row alone), so a segment's result does not
    depend on the others.
    """
    # a C-ordered copy, the result (spectrogram passes a writeable strided view of the signal)
    d = np.array(d, dtype=float, order="C")
    n = d.shape[-1]
    t = np.arange(n) - 0.5 * (n - 1)  # centred index (exact: integers or halves)
    mean = np.mean(d, axis=-1, keepdims=True)
    slope = np.sum(d * t, axis=-1, keepdims=True) / np.sum(t * t)
    d -= mean + slope * t
    return d


def tilt_spectrum(tilt, dt: float, *, window_s: float = WINDOW_S) -> TiltSpectrum | None:
    """Welch spectrum of a tilt command (module docstring).

    Parameters
    ----------
    tilt : array_like, shape (N, 2) or (R, N, 2)
        Commanded tilt (x, y) of :func:`world_tilt`, rad, sampled every ``dt``; with a leading
        axis, R runs of the same length at once (each run's spectrum equal, bit for bit, to
        its own call: each segment is detrended on its own (:func:`_detrend_linear`), the
        windowed FFTs of all runs taken in one call).
    dt : float
        Sample period, s.
    window_s : float
        Window length, s.

    Returns
    -------
    TiltSpectrum or None
        ``None`` when the signal spans fewer than two windows.

    Raises
    ------
    ValueError
        Wrong shape, non-finite values, ``dt`` or ``window_s`` not positive, a window of fewer
        than 8 samples.
    """
    from scipy.signal import spectrogram

    tilt = _tilt("tilt", tilt)
    n = _nperseg(float(dt), float(window_s))
    if tilt.shape[-2] < 2 * n - n // 2:  # two half-overlapping windows
        return None
    runs = tilt if tilt.ndim == 3 else tilt[None]
    # (R, N, 2) -> (R, 2, N), each axis' samples contiguous (its segments are then cheap to
    # detrend)
    x = np.ascontiguousarray(np.moveaxis(runs, -1, -2))
    f, _, s = spectrogram(x, fs=1.0 / dt, window="hann", nperseg=n,
                          noverlap=n // 2, nfft=4 * n, detrend=_detrend_linear,
                          scaling="density", mode="psd", axis=-1)
    s = np.moveaxis(s, -3, -2)  # (R, 2, F, W) -> (R, F, 2, W)
    if tilt.ndim == 2:
        s = s[0]
    return TiltSpectrum(f=f, psd=np.mean(s, axis=-1), windows=s, window_s=n * float(dt))


def oscillation(tilt, dt: float, *, reference=None, window_s: float = WINDOW_S, f_lo: float = F_LO_HZ,
                f_hi: float = F_HI_HZ, min_amp_deg: float = MIN_AMP_DEG,
                min_peak_frac: float = MIN_PEAK_FRAC, min_held_frac: float = MIN_HELD_FRAC):
    """Is there a sustained oscillation in the tilt command? (the rule: module docstring)

    Parameters
    ----------
    tilt : array_like, shape (N, 2) or (R, N, 2)
        Commanded tilt (x, y) of :func:`world_tilt`, rad, every ``dt`` over the mission leg;
        with a leading axis, R runs of the same length against the same reference at once
        (:func:`tilt_spectrum` of all of them in one call, the reference's once; the rule's
        sums for all of them together, each along its own run's frequency bins: :func:`_peaks`).
    dt : float
        Sample period, s.
    reference : array_like, shape (M, 2), optional
        The reference's own tilt (:func:`reference_tilt`), rad, every ``dt``
        (any length spanning two windows; only its spectrum is used, so no time alignment is
        needed).
    window_s, f_lo, f_hi, min_amp_deg, min_peak_frac, min_held_frac
        The rule's constants (module docstring): s, Hz, Hz, deg, fractions.

    Returns
    -------
    dict, or a list of R dicts for R runs (each equal to the run's own call)
        ``oscillation``: True (sustained oscillation on either axis), False, or None (leg
        shorter than two windows); ``reason`` (one line); and for the axis that oscillates (else
        the stronger peak of the two):
        ``axis`` ("x" or "y"), ``freq_hz``, ``amp_deg``, ``peak_frac`` (its band's share
        of the excess power), ``held_frac`` (share of windows where it reaches
        ``min_amp_deg`` from its onset on; 0 when it is not held to the end), ``windows``
        (count), ``onset_s`` (start of the first window where it reaches ``min_amp_deg``, s
        from the start of the leg); ``None`` entries without a verdict.
    """
    if not (0.0 <= f_lo < f_hi):
        raise ValueError(f"need 0 <= f_lo < f_hi, got {f_lo!r}, {f_hi!r}")
    tilt = _tilt("tilt", tilt)
    runs = tilt if tilt.ndim == 3 else tilt[None]
    spec = tilt_spectrum(runs, dt, window_s=window_s)
    if spec is None:
        out = [dict(oscillation=None, axis=None, freq_hz=None, amp_deg=None, peak_frac=None,
                    held_frac=None, windows=0, onset_s=None,
                    reason=f"leg shorter than two {window_s:g} s windows") for _ in runs]
        return out if tilt.ndim == 3 else out[0]
    ref_psd = np.zeros_like(spec.psd[0])
    if reference is not None:
        if np.ndim(reference) != 2:
            raise ValueError(f"reference must have shape (M, 2), got {np.shape(reference)}")
        rs = tilt_spectrum(reference, dt, window_s=window_s)
        if rs is None:
            raise ValueError(f"reference shorter than two {window_s:g} s windows")
        ref_psd = rs.psd
    f = spec.f
    search = (f >= f_lo) & (f <= min(f_hi, 0.5 / dt))
    if not np.any(search):
        raise ValueError(f"no frequency between f_lo {f_lo} Hz and f_hi {f_hi} Hz at dt {dt} s")
    pk = _peaks(spec, ref_psd, search, min_amp_deg)
    amp = pk["amp_deg"]
    yes = ((amp >= min_amp_deg) & (pk["peak_frac"] >= min_peak_frac)
           & (pk["held_frac"] >= min_held_frac))                                # (R, 2)
    # per run the axis that oscillates, else the stronger peak (x when they tie)
    pick = (yes[:, 1] > yes[:, 0]) | ((yes[:, 1] == yes[:, 0]) & (amp[:, 1] > amp[:, 0]))
    pick = pick.astype(int)
    rows = np.arange(pick.size)
    best = {key: v[rows, pick].tolist() for key, v in {**pk, "yes": yes}.items()}
    n_win = int(spec.windows.shape[-1])
    half = spec.window_s / 2.0
    out = []
    for r, i in enumerate(pick.tolist()):
        onset = best["onset"][r]
        peak = dict(axis=AXES[i], freq_hz=best["freq_hz"][r], amp_deg=best["amp_deg"][r],
                    peak_frac=best["peak_frac"][r], held_frac=best["held_frac"][r], windows=n_win,
                    onset_s=None if onset == n_win else onset * half)
        out.append(_verdict(peak, best["yes"][r], min_amp_deg, min_peak_frac, min_held_frac))
    return out if tilt.ndim == 3 else out[0]


def _peaks(spec: TiltSpectrum, ref_psd: np.ndarray, search: np.ndarray, min_amp_deg: float) -> dict:
    """The numbers of :func:`oscillation`'s rule (module docstring, steps 1-4) for each run and
    axis of a stacked spectrum.

    Parameters
    ----------
    spec : TiltSpectrum
        Of R runs: ``psd`` (R, F, 2), ``windows`` (R, F, 2, W), rad^2/Hz.
    ref_psd : ndarray, shape (F, 2)
        The reference's PSD, rad^2/Hz (zeros without a reference).
    search : ndarray of bool, shape (F,)
        The searched band, ``f_lo`` to ``f_hi``.
    min_amp_deg : float
        Amplitude a window's band must reach to count as held, deg.

    Returns
    -------
    dict of ndarray, each shape (R, 2)
        ``freq_hz`` (the peak, Hz), ``amp_deg`` (its band's amplitude, deg), ``peak_frac`` (the
        band's share of the excess power over ``search`` and the band), ``held_frac`` (0 when
        not held to the end), ``onset`` (first window reaching ``min_amp_deg``; W if none).

    Notes
    -----
    All runs at once; each sum runs along the frequency axis, made the last (contiguous) one,
    over the bins up to the highest the band of a searched peak can reach (bins outside a band
    or the searched band add zeros), so a run's numbers do not depend on the other runs.
    """
    f = spec.f
    df = float(f[1] - f[0])
    lobe = _LOBE / spec.window_s
    m = min(f.size, int(np.flatnonzero(search)[-1]) + int(math.ceil(lobe / df)) + 2)
    ref = ref_psd[:m].T                                                          # (2, m)
    # C order: the frequency axis last and contiguous (numpy keeps the input's order otherwise)
    excess = np.ascontiguousarray(
        np.maximum(np.moveaxis(spec.psd[:, :m], 1, -1) - ref, 0.0))                # (R, 2, m)
    excess_w = np.ascontiguousarray(
        np.maximum(np.moveaxis(spec.windows[:, :m], 1, -1) - ref[:, None, :], 0.0))  # (R, 2, W, m)
    cols = np.flatnonzero(search[:m])
    k = cols[np.argmax(excess[..., cols], axis=-1)]                             # (R, 2)
    band = np.abs(f[:m] - f[k][..., None]) <= lobe                               # (R, 2, m)
    p_band = np.sum(np.where(band, excess, 0.0), axis=-1) * df
    p_all = np.sum(np.where(band | search[:m], excess, 0.0), axis=-1) * df
    p_win = np.sum(np.where(band[:, :, None, :], excess_w, 0.0), axis=-1) * df  # (R, 2, W)
    reached = np.degrees(np.sqrt(2.0 * p_win)) >= min_amp_deg
    n_win = reached.shape[-1]
    onset = np.where(reached.any(axis=-1), np.argmax(reached, axis=-1), n_win)
    span = n_win - onset
    # held: from its onset to the end of the leg, over at least two windows, ending held (every
    # window reaching it is at or after the onset)
    held = (span >= 2) & reached[..., -1]
    held_frac = np.where(held, np.sum(reached, axis=-1) / np.maximum(span, 1), 0.0)
    peak_frac = np.divide(p_band, p_all, out=np.zeros_like(p_band), where=p_all > 0)
    return dict(freq_hz=f[k], amp_deg=np.degrees(np.sqrt(2.0 * p_band)), peak_frac=peak_frac,
                held_frac=held_frac, onset=onset)


def _verdict(peak: dict, yes: bool, min_amp_deg: float, min_peak_frac: float,
             min_held_frac: float) -> dict:
    """:func:`oscillation`'s dict of one run from its chosen peak (axis, freq_hz, amp_deg,
    peak_frac, held_frac, windows, onset_s) and whether it is a sustained oscillation: the
    peak's entries, ``oscillation`` and the ``reason``."""
    if yes:
        reason = (f"sustained oscillation: {peak['axis']} {peak['freq_hz']:.2f} Hz, "
                  f"+-{peak['amp_deg']:.1f} deg")
    else:
        why = [w for w, bad in (
            (f"amplitude {peak['amp_deg']:.1f} < {min_amp_deg:g} deg", peak["amp_deg"] < min_amp_deg),
            (f"not narrow (peak {peak['peak_frac']:.2f} of the band's power)", peak["peak_frac"] < min_peak_frac),
            ("not sustained (no window reaches it)" if peak["onset_s"] is None else
             f"not sustained (held in {peak['held_frac']:.2f} of the windows from its onset to the end)",
             peak["held_frac"] < min_held_frac),
        ) if bad]
        reason = (f"no sustained oscillation: strongest peak {peak['axis']} {peak['freq_hz']:.2f} Hz, "
                  f"+-{peak['amp_deg']:.1f} deg; " + ", ".join(why))
    return {**peak, "oscillation": yes, "reason": reason}


def reference_tilt(trajectory, params, dt: float, duration: float | None = None) -> np.ndarray:
    """The reference's own tilt: the flatness attitude of ``trajectory`` (:func:`world_tilt`) every ``dt`` over
    [0, duration] (``trajectory.full``, :func:`gs_core.flatness.full_reference`).

    Parameters
    ----------
    trajectory : gs_core.reference.Trajectory
        Anything with ``duration`` (s) and ``full(t, params) -> (16,)``.
    params : gs_core.params.Params
    dt : float
        Sample period, s.
    duration : float, optional
        Time span, s (default ``trajectory.duration``; past it the trajectory holds its end).

    Returns
    -------
    ndarray, shape (M, 2)
        Tilt (x, y) of :func:`world_tilt`, rad.
    """
    from .model import IPHI, IPSI, ITHETA

    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0 s, got {dt!r}")
    duration = float(trajectory.duration if duration is None else duration)
    if not (math.isfinite(duration) and duration >= 0):
        raise ValueError(f"duration must be a finite number >= 0 s, got {duration!r}")
    n = int(math.floor(duration / dt + 1e-9)) + 1
    full = np.array([trajectory.full(k * dt, params) for k in range(n)])
    return world_tilt(full[:, [ITHETA, IPHI, IPSI]])
