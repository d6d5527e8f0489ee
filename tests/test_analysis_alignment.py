"""Alignment (docs/model.md §3): known fractional delays of either sign."""

import numpy as np
import pytest

from vfensemble.analysis import align, least_squares_delay
from vfensemble.analysis.alignment import lag_mse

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


def test_lag_mse_is_the_mean_squared_difference_at_each_lag():
    rng = np.random.default_rng(1)
    exp, model = rng.normal(size=(40, 3)), rng.normal(size=(2, 60, 3))
    direct = np.array([[np.mean((exp - model[i, t:t + 40]) ** 2) for t in range(2, 16)]
                       for i in range(2)])
    assert np.allclose(lag_mse(exp, model, 2, 15), direct, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="model samples"):
        lag_mse(exp, model, 0, 30)


@pytest.mark.parametrize("d", [0.0, 0.33, 1.5, 2.81, 7.77])
def test_least_squares_delay_finds_a_fractional_delay_of_a_kinked_edge(d):
    """The closure's kink (a glottal edge clipped at contact, 191.5 Hz at 2 kHz: 10.4
    samples a cycle) sampled in four phases of a sample: the delay within 0.005 sample
    (one phase, the camera samples alone, misses by 0.013), the whole experiment compared
    at every lag."""
    exp = glottal(np.arange(300))
    reach = np.arange(300 + 13)
    phases = [glottal(reach + j / 4 - d)[None] for j in range(4)]
    tau = least_squares_delay(exp, phases, 0, 12)
    assert tau.shape == (1,) and 0 <= tau[0] <= 12
    period = FS / 191.5  # a periodic edge fits a whole period later as well
    off = (tau[0] - d + period / 2) % period - period / 2
    assert abs(off) < 0.005
