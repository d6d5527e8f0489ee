"""Short-clip f0: 30 samples at 4000 Hz, 1.5 to 3 cycles, within 2 %."""

import numpy as np

from vfensemble.analysis import short_clip_f0

FS = 4000.0
N = 30


def glottal(t, f, ph):
    s = np.sin(2 * np.pi * f * t + ph)
    return 0.1 * (np.maximum(s, -0.4) + 0.3 * np.sin(4 * np.pi * f * t + 2 * ph + 0.5)) + 0.05


def test_short_clips_within_two_percent():
    rng = np.random.default_rng(7)
    t = np.arange(N) / FS
    truth, clips = [], []
    for cycles in np.linspace(1.5, 3.0, 13):
        f = cycles * FS / N
        for ph in np.linspace(0, 2 * np.pi, 6, endpoint=False):
            truth += [f, f, f]
            clips += [np.sin(2 * np.pi * f * t + ph), glottal(t, f, ph),
                      glottal(t, f, ph) + 0.002 * rng.standard_normal(N)]
    f0, unc = short_clip_f0(np.array(clips), FS)  # vectorized over the leading axis
    truth = np.array(truth)
    assert f0.shape == truth.shape
    assert np.max(np.abs(f0 / truth - 1)) < 0.02
    assert np.all(unc >= 0) and np.all(np.isfinite(unc))
    assert np.all(unc[1::3] > 0)  # a glottal clip does not fit a sum of 3 harmonics exactly


def test_scalar_and_constant():
    t = np.arange(N) / FS
    f0, unc = short_clip_f0(np.cos(2 * np.pi * 250.0 * t), FS)
    assert isinstance(f0, float) and abs(f0 - 250.0) < 1e-4
    f0c, uncc = short_clip_f0(np.full(N, 3.0), FS)
    assert np.isnan(f0c) and np.isinf(uncc)


def test_a_waveform_with_too_few_cycles_is_refused_naming_the_file():
    import pytest

    from vfensemble.analysis.f0 import require_cycles
    from vfensemble.errors import WaveformError
    from vfensemble.waveform import Waveform

    t = np.arange(N) / FS
    chans = ["left_ventral", "left_medial", "left_dorsal", "right_ventral", "right_medial",
             "right_dorsal"]
    data = np.stack([glottal(t, 2.1 * FS / N, 0.3) * (1 + 0.1 * c) for c in range(6)], axis=1)
    wf = Waveform(time_ms=1e3 * t, data=data, channels=chans, fs_hz=FS, units="cm",
                  source="clip", path="clip.csv")
    assert require_cycles(wf, 1.25) == pytest.approx(2.1, rel=0.02)
    with pytest.raises(WaveformError, match=r"clip.csv: rows 1-30: the total glottal gap "
                                            r"holds fewer than 3 cycles"):
        require_cycles(wf, 3.0)
