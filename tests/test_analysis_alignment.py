"""Alignment (MODEL.md section 3): known fractional delays of either sign."""

import numpy as np
import pytest

from vfensemble.analysis import align

FS = 2000.0
DELAYS = [-3.7, -1.25, -0.4, 0.0, 0.33, 1.5, 2.81]


def glottal(n, f=191.5):
    th = 2 * np.pi * f * n / FS
    e = 0.05 * np.maximum(np.sin(th), -0.3) + 0.01 * np.sin(2 * th + 1) + 0.02  # offset
    return np.stack([-0.9 * e, e], axis=1)


@pytest.mark.parametrize("d", DELAYS)
def test_long_pure_tone(d):
    n = np.arange(8192)
    exp = np.cos(2 * np.pi * 191.5 * n / FS)[:, None]
    model = np.cos(2 * np.pi * 191.5 * (n - d) / FS)[:, None]
    a = align(exp, model, FS)
    assert abs(a.delay_samples - d) < 0.01
    assert a.delay_ms == pytest.approx(a.delay_samples * 1e3 / FS)


@pytest.mark.parametrize("noise", [0.0, 0.001])
def test_glottal_512_with_harmonics_offset_noise(noise):
    rng = np.random.default_rng(3)
    n = np.arange(512)
    for d in DELAYS:
        exp = glottal(n) + noise * rng.standard_normal((512, 2))
        model = glottal(n - d) + noise * rng.standard_normal((512, 2))
        a = align(exp, model, FS)
        assert abs(a.delay_samples - d) < 0.05, d
        assert a.exp.shape == a.model.shape
        # Aligned pair agrees to the cubic interpolation error of a kinked signal.
        assert np.max(np.abs(a.exp - a.model)) < 0.006 + 5 * noise


def test_vectorized_batch_keeps_left_right_phase():
    n = np.arange(512)
    exp = glottal(n)
    batch = np.stack([glottal(n - d) for d in DELAYS])
    a = align(exp, batch, FS)
    assert a.delay_samples.shape == (len(DELAYS),)
    assert np.max(np.abs(a.delay_samples - np.array(DELAYS))) < 0.05


def test_own_window_keeps_each_members_alignment_of_its_own():
    n = np.arange(300)
    exp = glottal(n)
    model = np.stack([glottal(n - d) for d in (-3.7, 0.33, 2.81)])
    own = align(exp, model, FS, own_window=True)
    common = align(exp, model, FS)
    assert common.length.tolist() == [common.exp.shape[-2]] * 3
    assert own.length.max() == own.exp.shape[-2] > common.exp.shape[-2]
    for i in range(3):
        alone = align(exp, model[i], FS)
        li = int(own.length[i])
        assert li == alone.exp.shape[-2]
        assert np.array_equal(own.exp[i, :li], alone.exp)
        assert np.allclose(own.model[i, :li], alone.model, rtol=0, atol=1e-15)
        assert np.isnan(own.model[i, li:]).all() and np.isnan(own.exp[i, li:]).all()
