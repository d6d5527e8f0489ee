"""Interpolated FFT (docs/model.md, eqs. 5.1-5.4) on tones at off-bin frequencies."""

import numpy as np
import pytest

from vfensemble.analysis import amplitude_spectrum, interpolate_peak, interpolated_fft

FS = 2000.0
FREQS = np.linspace(100.0, 300.0, 41) + 0.123  # off-bin


@pytest.mark.parametrize("n", [128, 512])
def test_barycenter_exact_for_complex_exponential(n):
    t = np.arange(n)
    for f in FREQS:
        z = 1.3 * np.exp(1j * (2 * np.pi * f * t / FS + 0.7))
        spec = np.fft.fft(z)
        k = int(np.argmax(np.abs(spec)))
        d, mag, ph = interpolate_peak(spec, np.array(k), "rect", n)
        assert abs((k + d) * FS / n - f) / f < 1e-9
        assert abs(mag / n - 1.3) / 1.3 < 1e-9
        assert abs(np.angle(np.exp(1j * (ph - 0.7)))) < 1e-9


def test_hann_complex_exponential_within_documented_bound():
    n = 512
    t = np.arange(n)
    w = 0.5 - 0.5 * np.cos(2 * np.pi * t / n)
    for f in FREQS:
        spec = np.fft.fft(1.3 * np.exp(1j * 2 * np.pi * f * t / FS) * w)
        k = int(np.argmax(np.abs(spec)))
        d, mag, _ = interpolate_peak(spec, np.array(k), "hann", n)
        assert abs((k + d) * FS / n - f) / f < 1e-11
        assert abs(mag / w.sum() - 1.3) / 1.3 < 1e-9


def test_real_tones_bias_bounds():
    """Real tones: the negative-frequency image biases the rectangular scheme (documented:
    up to about 0.1 Hz and 0.3 %); the Hann path stays within 1e-3 Hz and 1e-4."""
    n = 512
    t = np.arange(n) / FS
    x = np.stack([0.05 * np.cos(2 * np.pi * f * t + 0.7) + 0.3 for f in FREQS])
    rect = interpolated_fft(x, FS)
    hann = interpolated_fft(x, FS, window="hann")
    assert np.max(np.abs(rect.f0_hz - FREQS)) < 0.1
    assert np.max(np.abs(rect.a0 / 0.05 - 1)) < 0.005
    assert np.max(np.abs(hann.f0_hz - FREQS)) < 1e-3
    assert np.max(np.abs(hann.a0 / 0.05 - 1)) < 1e-4
    # Phase sign φ_k − πδ: the wrong sign errs by up to 180°, the right one by a few degrees.
    err = np.abs(np.angle(np.exp(1j * (rect.phi0 - 0.7))))
    assert np.degrees(err.max()) < 5.0


def test_harmonics_and_min_frequency():
    n = 512
    t = np.arange(n) / FS
    # A slow drift far larger than the tone must not be taken for the first harmonic.
    x = 0.5 * t + 0.05 * np.cos(2 * np.pi * 191.3 * t) + 0.02 * np.cos(2 * np.pi * 382.6 * t)
    h = interpolated_fft(x, FS, window="hann", harmonics=2, fmin_hz=50)
    assert abs(h.freq_hz[0] - 191.3) < 0.05
    assert abs(h.freq_hz[1] - 382.6) < 0.1
    assert abs(h.amplitude[1] / 0.02 - 1) < 0.02


def test_zero_padding_and_too_short():
    t = np.arange(300)
    z = np.exp(1j * 2 * np.pi * 0.0937 * t)  # complex: the padded DTFT peak is exact
    x = np.real(z)
    h = interpolated_fft(np.stack([x, x]), FS, n_fft=512, window="hann")
    assert h.n_fft == 512
    assert np.all(np.abs(h.f0_hz - 0.0937 * FS) < 0.01)
    # 30 samples with 2 cycles: the resolution cannot resolve it, say so (NaN, flagged).
    short = np.cos(2 * np.pi * 2 * np.arange(30) / 30)
    hs = interpolated_fft(short, 4000.0, fmin_hz=50)
    assert hs.too_short and np.isnan(hs.f0_hz)
    with pytest.raises(ValueError, match="shorter than the window"):
        interpolated_fft(np.ones(600), FS, n_fft=512)


def test_amplitude_spectrum_units():
    n = 512
    t = np.arange(n) / FS
    f0 = 20 * FS / n  # on a bin
    f, a, _ = amplitude_spectrum(0.04 * np.sin(2 * np.pi * f0 * t) + 1.0, FS)
    assert f[20] == pytest.approx(f0)
    assert a[20] == pytest.approx(0.04, rel=1e-12)
    assert a[0] < 1e-12  # mean removed
