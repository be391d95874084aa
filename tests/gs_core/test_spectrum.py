"""gs_core.spectrum: the tilt command's spectrum and the verdict on sustained oscillation, on
synthetic signals with known content and on the thesis' own references."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gs_core.params import Params
from gs_core.reference import make_scenario
from gs_core.spectrum import MIN_AMP_DEG, oscillation, reference_tilt, tilt_spectrum, world_tilt

DT = 0.01
T = np.arange(0.0, 20.0, DT)


def _sine(amp_deg, f_hz, t=T, axis=0):
    x = np.zeros((t.size, 2))
    x[:, axis] = math.radians(amp_deg) * np.sin(2 * math.pi * f_hz * t)
    return x


@pytest.mark.parametrize("amp_deg,f_hz,axis", [(20.0, 0.34, 0), (5.0, 0.34, 1), (4.0, 1.3, 0)])
def test_a_sustained_sinusoid_is_found_with_its_frequency_and_amplitude(amp_deg, f_hz, axis):
    noise = np.random.default_rng(1).normal(0.0, math.radians(0.3), (T.size, 2))
    v = oscillation(_sine(amp_deg, f_hz, axis=axis) + noise, DT)
    assert v["oscillation"] is True, v
    assert v["axis"] == ("x", "y")[axis]
    assert v["freq_hz"] == pytest.approx(f_hz, abs=0.05)
    assert v["amp_deg"] == pytest.approx(amp_deg, rel=0.15)
    assert v["held_frac"] == 1.0 and v["onset_s"] == 0.0 and v["windows"] == 5
    assert "sustained oscillation" in v["reason"]


def test_a_small_oscillation_is_not_one():
    v = oscillation(_sine(0.6 * MIN_AMP_DEG, 0.34), DT)
    assert v["oscillation"] is False and v["amp_deg"] < MIN_AMP_DEG
    assert "amplitude" in v["reason"]


def test_a_decaying_transient_is_not_sustained():
    x = _sine(25.0, 0.5) * np.exp(-T / 2.0)[:, None]  # the approach's correction, a kick
    v = oscillation(x, DT)
    assert v["oscillation"] is False, v
    assert "not sustained" in v["reason"]


def test_a_transient_in_the_middle_of_the_leg_is_not_sustained():
    t = np.arange(0.0, 30.0, DT)  # the Lissajous' z step at 10 s, decaying
    x = np.where((t >= 10.0)[:, None], _sine(20.0, 0.5, t) * np.exp(-(t - 10.0) / 1.5)[:, None], 0.0)
    v = oscillation(x, DT)
    assert v["oscillation"] is False and v["onset_s"] is not None, v


def test_a_growing_oscillation_holds_from_its_onset():
    x = _sine(1.0, 0.4) * np.exp(T / 5.0)[:, None]  # 1 deg growing to 55 deg: a loop going unstable
    v = oscillation(x, DT)
    assert v["oscillation"] is True and v["onset_s"] > 0.0, v
    assert v["freq_hz"] == pytest.approx(0.4, abs=0.05)


def test_broadband_noise_is_not_a_narrow_peak():
    x = np.random.default_rng(2).normal(0.0, math.radians(6.0), (T.size, 2))
    v = oscillation(x, DT)
    assert v["oscillation"] is False and v["peak_frac"] < 0.5, v


def test_below_the_searched_band_nothing_is_called_an_oscillation():
    v = oscillation(_sine(20.0, 0.05), DT)  # the thesis' circle: 0.05 Hz
    assert v["oscillation"] is False, v


def test_the_references_own_tilt_is_not_an_oscillation():
    p = Params()
    for name, over in (("circle", {}), ("lissajous", {"z_levels": [2.0, 6.0, 10.0]})):
        ref = reference_tilt(make_scenario(name, **over), p, DT)
        assert oscillation(ref, DT, reference=ref)["amp_deg"] < 0.1
        assert oscillation(ref, DT)["oscillation"] is False
    # the same oscillation on top of the Lissajous' tilt is still found, the tilt subtracted
    ref = reference_tilt(make_scenario("lissajous", z_levels=[2.0, 6.0, 10.0]), p, DT)
    t = np.arange(ref.shape[0]) * DT
    v = oscillation(ref + _sine(8.0, 0.34, t), DT, reference=ref)
    assert v["oscillation"] is True and v["amp_deg"] == pytest.approx(8.0, rel=0.15)


def test_the_circles_reference_tilt_is_its_centripetal_acceleration_whatever_the_yaw():
    p = Params()
    for name in ("circle", "circle-tangent"):
        ref = reference_tilt(make_scenario(name), p, DT)
        tilt = np.degrees(np.hypot(ref[:, 0], ref[:, 1]))
        # 5 m at 20 s: 0.49 m/s^2, atan(0.49 / 9.81) = 2.9 deg
        assert tilt == pytest.approx(math.degrees(math.atan(5.0 * (2 * math.pi / 20) ** 2 / p.g)), abs=0.05)


def test_world_tilt_turns_pitch_and_roll_by_the_yaw():
    th, ph = 0.2, -0.1
    assert world_tilt([[th, ph, 0.0]])[0] == pytest.approx([th, ph])
    # at yaw pi/2 the nose points to world +y: pitching forward tilts the thrust towards +y,
    # which is world tilt y = -pitch; rolling (towards body -y = world +x) is tilt x = +roll
    assert world_tilt([[th, 0.0, math.pi / 2]])[0] == pytest.approx([0.0, -th], abs=1e-12)
    assert world_tilt([[0.0, ph, math.pi / 2]])[0] == pytest.approx([ph, 0.0], abs=1e-12)


def test_a_leg_shorter_than_two_windows_has_no_verdict():
    v = oscillation(_sine(20.0, 0.34)[:800], DT)
    assert v["oscillation"] is None and "shorter" in v["reason"]
    assert tilt_spectrum(np.zeros((800, 2)), DT) is None


def test_spectrum_density_integrates_to_the_variance():
    x = _sine(10.0, 0.5)
    s = tilt_spectrum(x, DT)
    power = np.sum(s.psd[:, 0]) * (s.f[1] - s.f[0])
    assert power == pytest.approx(0.5 * math.radians(10.0) ** 2, rel=0.1)
    assert s.windows.shape[1:] == (2, 5) and s.window_s == pytest.approx(6.0)


@pytest.mark.parametrize("bad,match", [(np.zeros((100, 3)), "shape"), (np.zeros(100), "shape"),
                                       (np.full((2000, 2), np.nan), "finite")])
def test_bad_input_is_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        oscillation(bad, DT)


def test_bad_parameters_are_refused():
    x = np.zeros((2000, 2))
    with pytest.raises(ValueError, match="dt"):
        oscillation(x, 0.0)
    with pytest.raises(ValueError, match="f_lo"):
        oscillation(x, DT, f_lo=2.0, f_hi=1.0)
    with pytest.raises(ValueError, match="reference"):
        oscillation(x, DT, reference=np.zeros((100, 2)))
    with pytest.raises(ValueError, match="att"):
        world_tilt(np.zeros((3, 2)))


def _runs(n: int, length: int) -> np.ndarray:
    """``n`` tilt commands of ``length`` samples: sinusoids (some held, some decaying) in noise."""
    rng = np.random.default_rng(7)
    t = np.arange(length) * DT
    out = []
    for i in range(n):
        amp = math.radians(rng.uniform(0.5, 12.0)) * np.exp(-t * rng.choice([0.0, 0.3]))
        x = rng.normal(0.0, math.radians(0.3), (length, 2))
        x[:, i % 2] += amp * np.sin(2 * math.pi * rng.uniform(0.2, 2.0) * t + rng.uniform(0, 6))
        out.append(x)
    return np.stack(out)


@pytest.mark.parametrize("length", [2000, 1999, 1501, 900, 899])
def test_runs_stacked_equal_one_call_per_run_bit_for_bit(length):
    """A leading run axis gives each run's own result exactly (np.array_equal, ==): the
    spectra (detrended run by run, FFTs together), the verdicts, the world tilt."""
    runs = _runs(6, length)
    ref = reference_tilt(make_scenario("lissajous"), Params(), DT, 12.0)
    s = tilt_spectrum(runs, DT)
    if length < 900:
        assert s is None and all(tilt_spectrum(x, DT) is None for x in runs)
    else:
        for x, psd, win in zip(runs, s.psd, s.windows):
            one = tilt_spectrum(x, DT)
            assert np.array_equal(psd, one.psd) and np.array_equal(win, one.windows)
            assert psd.shape == one.psd.shape and win.shape == one.windows.shape
    for kw in ({}, {"reference": ref}):
        stacked = oscillation(runs, DT, **kw)
        assert stacked == [oscillation(x, DT, **kw) for x in runs]
    if length >= 900:
        assert {v["oscillation"] for v in oscillation(runs, DT)} == {True, False}
    att = np.random.default_rng(3).uniform(-1.0, 1.0, (5, length, 3))
    w = world_tilt(att)
    assert w.shape == (5, length, 2)
    assert all(np.array_equal(wi, world_tilt(a)) for wi, a in zip(w, att))


def test_the_linear_detrend_is_the_least_squares_line_of_each_segment_alone():
    """_detrend_linear: scipy's linear detrend to within rounding, and each segment's bits its
    own whatever else is stacked with it (scipy's one lstsq call over all segments is not)."""
    from scipy.signal import detrend

    from gs_core.spectrum import _detrend_linear

    rng = np.random.default_rng(4)
    n = 600
    # 130 runs of (2 axes, 9 windows of 600 samples): a 30 s leg at 100 Hz
    trend = rng.normal(0.0, 1.0, (130, 2, 9, 1)) * np.arange(n) / n
    d = rng.normal(0.0, 0.05, (130, 2, 9, n)) + trend
    out = _detrend_linear(d)
    assert np.allclose(out, detrend(d, type="linear", axis=-1), rtol=0.0, atol=1e-13)
    assert np.max(np.abs(np.mean(out, axis=-1))) < 1e-14
    for r in (1, 5, 64, 129):
        assert np.array_equal(_detrend_linear(d[:r]), out[:r])
    assert all(np.array_equal(_detrend_linear(d[j]), out[j]) for j in (0, 17, 129))
    # an odd segment length, from a strided view (as spectrogram passes it)
    x = rng.normal(size=(3, 2, 1000))
    x0 = x.copy()
    view = np.lib.stride_tricks.sliding_window_view(x, 301, axis=-1)[..., ::150, :]
    assert np.allclose(_detrend_linear(view), detrend(view, type="linear", axis=-1), atol=1e-13)
    assert np.array_equal(_detrend_linear(view)[1], _detrend_linear(view[1]))
    assert np.array_equal(x, x0)  # the signal under the view is left as it was


def test_stacks_of_any_size_give_each_run_its_own_spectrum_and_verdict():
    """R = 1, 64 or 200 runs at once (sinusoids held and decaying in noise, the sustained
    sinusoids of the tests above, a slow one below the band, silence): every run's spectrum
    np.array_equal and its verdict == its own call's, with and without the reference."""
    length = 1501
    t = np.arange(length) * DT
    noise = np.random.default_rng(1).normal(0.0, math.radians(0.3), (length, 2))
    known = [_sine(20.0, 0.34, t) + noise, _sine(5.0, 0.34, t, axis=1) + noise,
             _sine(4.0, 1.3, t) + noise, _sine(20.0, 0.05, t), np.zeros((length, 2))]
    runs = np.concatenate([np.stack(known), _runs(195, length)])
    ref = reference_tilt(make_scenario("lissajous"), Params(), DT, 16.0)
    one = [tilt_spectrum(x, DT) for x in runs]
    for r in (1, 64, 200):
        s = tilt_spectrum(runs[:r], DT)
        assert all(np.array_equal(s.psd[j], one[j].psd)
                   and np.array_equal(s.windows[j], one[j].windows) for j in range(r))
    for kw in ({}, {"reference": ref}):
        single = [oscillation(x, DT, **kw) for x in runs]
        assert oscillation(runs, DT, **kw) == single
        assert oscillation(runs[64:128], DT, **kw) == single[64:128]
        assert {v["oscillation"] for v in single} == {True, False}
        assert [v["oscillation"] for v in single[:4]] == [True, True, True, False]
