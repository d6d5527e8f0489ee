"""Cycle metrics on constructed signals with known open quotient, phase, ASI and PAI."""

import numpy as np
import pytest

from vfensemble.analysis import cycle_metrics, error_variables
from vfensemble.waveform import channel_names

FS = 2000.0
T = np.arange(512) / FS
TH = 2 * np.pi * 191.5 * T


def wave(e_left, e_right):
    return np.stack([-e_left] * 3 + [e_right] * 3, axis=1)


def test_open_quotient_clipped_sine():
    s = 0.3  # open while sin θ > s: OQ = 1/2 − arcsin(s)/π
    e = 0.05 * np.maximum(0.0, np.sin(TH) - s)
    m = cycle_metrics(wave(0.8 * e, e), FS, channel_names(3))
    seg = m.segments["medial"]
    assert seg["open_quotient"] == pytest.approx(0.5 - np.arcsin(s) / np.pi, abs=0.01)
    assert seg["closed_quotient"] == pytest.approx(1 - seg["open_quotient"])
    assert seg["contact_fraction"] == pytest.approx(seg["closed_quotient"], abs=0.01)
    assert seg["asi"] == pytest.approx(0.8, abs=1e-9)
    assert seg["pai"] == 0.0
    assert seg["amplitude_ratio_lr"] == pytest.approx(0.8, abs=1e-9)
    assert m.f0_hz == pytest.approx(191.5, abs=0.1)
    assert seg["cycles"] >= 45


def test_phase_asi_pai():
    dphi = np.radians(30.0)
    e_r = 0.05 * np.cos(TH) + 0.06
    e_l = 0.04 * np.cos(TH + dphi) + 0.06
    seg = cycle_metrics(wave(e_l, e_r), FS, channel_names(3)).segments["dorsal"]
    assert seg["phase_lr_deg"] == pytest.approx(30.0, abs=0.5)  # left leads
    assert seg["asi"] == pytest.approx(0.10 / 0.11, abs=0.01)
    assert seg["pai"] == pytest.approx(30.0 / 360.0, abs=0.01)
    assert seg["open_quotient"] == 1.0  # never closes


def test_error_variables_known_differences():
    def make(n, f, a, d=0.0):
        th = 2 * np.pi * f * (np.arange(n) - d) / FS
        e = a * np.maximum(0, np.sin(th) - 0.2) + 0.2 * a * np.sin(2 * th)
        return wave(0.9 * e, e)

    exp = make(512, 191.5, 0.05)
    same = error_variables(exp, make(560, 191.5, 0.05, 2.3), FS, n_fft=512)
    assert abs(same["f_tilde_hz"]) < 0.02
    assert np.max(np.abs(same["h_tilde"])) < 2e-4
    assert np.max(np.abs(same["a_tilde"])) < 2e-4
    assert same["delay_ms"] == pytest.approx(2.3 / 2, abs=0.03)
    scaled = error_variables(exp, np.stack([make(560, 191.5, 0.04, 1.0)] * 2), FS, n_fft=512)
    # Amplitudes scale linearly: Ã = A_exp (1 − 0.8) and h̃ = h_exp (1 − 0.8).
    assert scaled["a_tilde"].shape == (2, 6)
    assert np.allclose(scaled["a_tilde"], 0.2 * scaled["exp_a0"], rtol=0.01)
    assert np.allclose(scaled["h_tilde"], 0.2 * scaled["exp_h"], rtol=0.02)
