"""The real-clip posterior (`clip30_perfold`; `clip30` under the second prior) and the
camera settings (vfensemble/posterior/settings.py):
clip features on 30 frames, probes along the glottis, the estimator chosen from the
waveform's frame rate and length, and a healthy 30-frame clip that the classes cannot be
told from."""

from __future__ import annotations

import numpy as np
import pytest

from vfensemble.errors import WaveformError
from vfensemble.posterior.observe import (
    camera_at,
    clip_features,
    feature_names,
    mirror,
    mirror_features,
    probe_edges,
    probe_weights,
)


def clip(f_hz: float = 210.0, fs: float = 4000.0, n: int = 30, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    amp = np.array([0.03, 0.05, 0.04, 0.035, 0.055, 0.045])
    ph = rng.uniform(0, 0.5, 6)
    x = amp * np.maximum(np.sin(2 * np.pi * f_hz * t[:, None] + ph), -0.2)
    x[:, :3] *= -1.0
    return x


def test_clip_features_read_f0_on_30_frames_and_mirror_exactly():
    names = feature_names("clip")
    x = clip()
    f = clip_features(x[None], 4000.0)
    assert f.shape == (1, len(names)) and np.isfinite(f).all()
    assert np.exp(f[0, names.index("log_f0")]) == pytest.approx(210.0, rel=0.03)
    assert np.exp(f[0, names.index("log_fs")]) == pytest.approx(4000.0)
    assert f[0, names.index("cycles")] == pytest.approx(210.0 * 30 / 4000.0, rel=0.03)
    # The mirrored larynx's features are the features' mirror image.
    assert np.allclose(mirror_features(f, names), clip_features(mirror(x)[None], 4000.0))
    # Neither the absolute amplitude nor an FFT f0 per channel is read from 30 frames.
    assert "log_g1" not in names and not any(n.endswith("_df0") for n in names)
    assert np.isnan(clip_features(np.zeros((1, 30, 6)), 4000.0)).all()


def test_probes_interpolate_the_three_segments_and_keep_them_at_25_50_75():
    assert np.array_equal(probe_weights(3), np.eye(3))
    w7 = probe_weights(7)  # at 1/8 .. 7/8: every other probe is one of the three
    assert np.allclose(w7[[1, 3, 5]], np.eye(3)) and np.allclose(w7[0], [0.5, 0, 0])
    y = np.random.default_rng(0).normal(size=(2, 10, 6))
    p5 = probe_edges(y, 5)
    assert p5.shape == (2, 10, 10) and np.allclose(p5[..., 2], y[..., 1])
    assert len(feature_names("harmonic", 5)) == 2 + 10 * 10 + 5


def test_camera_at_samples_exactly_on_whole_steps_and_interpolates_between():
    fine = np.tile(np.arange(4000.0)[None, :, None], (2, 1, 6)) * 1e-5  # a ramp, 20 kHz
    rng = np.random.default_rng(0)
    kw = dict(frames=20, start_ms=np.array([10.0, 10.0]), glottal_px=np.array([1e5, 1e5]),
              noise_px=np.zeros(2), glottal_length_cm=1.2, rng=rng)
    y = camera_at(fine, 20000.0, np.array([4000.0, 3000.0]), **kw)
    # 4 kHz: every 5th fine sample from sample 200; 3 kHz: 6.67 samples apart (a ramp
    # interpolates exactly), within the 1.2e-5 cm pixel.
    assert np.allclose(y[0, :, 0], (200 + 5 * np.arange(20)) * 1e-5, atol=1.3e-5)
    assert np.allclose(y[1, :, 0], (200 + 20000 / 3000 * np.arange(20)) * 1e-5, atol=1.3e-5)


def test_the_estimator_is_chosen_from_the_frame_rate_and_length():
    from vfensemble.posterior.api import select_estimator

    clip = select_estimator(4000.0, 30)
    assert clip.meta["name"] == "clip30_perfold" and clip.meta["prior"] == "population_perfold"
    # It reads the clip features, 30 frames, over the rate range it was trained on.
    assert clip.meta["features"] == list(feature_names("clip"))
    assert clip.meta["frames"] == 30 and clip.meta["frame_rate_hz"] == [3000.0, 8000.0]
    assert 0.0 < clip.meta["separation_min"] < 1.0
    assert select_estimator(3000.0, 64).meta["name"] == "clip30_perfold"
    assert select_estimator(2000.0, 512).meta["name"] == "population_perfold"
    # Under the second prior, its own two.
    assert select_estimator(4000.0, 30, prior="population").meta["name"] == "clip30"
    assert select_estimator(2000.0, 512, prior="population").meta["name"] == "population"
    msg = (r"frame rate 10000 Hz, 30 frames \(3 ms\); the posterior estimators support "
           r"2000 Hz with 512 frames \(256 ms\) or more \(population_perfold\) or 3000-8000 Hz "
           r"with 30 frames or more \(clip30_perfold\)")
    with pytest.raises(WaveformError, match=msg):
        select_estimator(10000.0, 30)
    with pytest.raises(WaveformError, match=r"frame rate 2000 Hz, 300 frames"):
        select_estimator(2000.0, 300)
    with pytest.raises(WaveformError, match=r"4000 Hz, 20 frames"):
        select_estimator(4000.0, 20)


def test_every_shipped_estimator_was_trained_under_its_prior_file_as_shipped():
    """An estimator's training patients (and its check's bank, which regenerates them by
    id) were drawn from the prior file that ships beside it, byte for byte."""
    from vfensemble.posterior.api import PRIORS, SHIPPED
    from vfensemble.posterior.check import load_bank, prior_sha256
    from vfensemble.posterior.estimator import load_estimator

    assert {load_estimator(n).meta["prior"] for n in SHIPPED} == set(PRIORS)
    for name in SHIPPED:
        meta = load_estimator(name).meta
        bank = load_bank(name).meta
        assert bank["prior"] == meta["prior"] and bank["prior_sha256"] == prior_sha256(
            meta["prior"]), name
        if "generator" in meta:  # a camera setting's (tools/simulate_settings.py)
            assert meta["generator"]["prior_sha256"] == bank["prior_sha256"], name


@pytest.fixture(scope="module")
def healthy_clip():
    """30 frames at 4000 frames/s of the healthy Appendix A set H1 in sustained
    phonation (250 ms after the start from rest), 1 px noise at 120 px per glottis."""
    from vfensemble.kernels import init
    from vfensemble.model.params import subject
    from vfensemble.posterior.settings import CLIP30, FINE_HZ
    from vfensemble.run.simulate import simulate

    init("cpu", None)
    res = simulate(subject("H1"), duration_ms=290.0, fs_hz=FINE_HZ, progress=False)
    cam = {"frame_rate_hz": np.array([4000.0]), "start_ms": np.array([250.0]),
           "glottal_px": np.array([120.0])}
    return CLIP30.observe(res.edges, cam, np.random.default_rng(3))[0]


def test_a_healthy_clip_gets_no_confident_pathology(healthy_clip):
    from vfensemble.posterior import posterior

    post = posterior((healthy_clip, 4000.0), samples=3000)
    assert post.estimator.meta["name"] == "clip30_perfold"
    probs = post.class_probabilities
    assert sum(probs.values()) == pytest.approx(1.0)
    assert max(p for c, p in probs.items() if c != "healthy") < 0.8
    d = post.to_dict()
    assert d["estimator"] == "clip30_perfold" and isinstance(d["separates_classes"], bool)
    assert d["class_information"] == pytest.approx(post.class_information)
    # A longer clip is read over its first 30 frames, said in the notes.
    longer = posterior((np.concatenate([healthy_clip, healthy_clip]), 4000.0), samples=500)
    assert any("first 30 of 60 frames" in n for n in longer.notes)


def test_the_answer_block_of_a_clip_runs_its_predictive_check(healthy_clip):
    from vfensemble.posterior.report import posterior_answer, posterior_lines
    from vfensemble.waveform import Waveform

    wf = Waveform(np.arange(30) / 4.0, healthy_clip,
                  ("left_ventral", "left_medial", "left_dorsal", "right_ventral",
                   "right_medial", "right_dorsal"), 4000.0, "cm")
    post, block = posterior_answer(wf)
    assert post is not None and block["estimator"] == "clip30_perfold"
    chk = block["predictive_check"]
    assert chk["sustained_replicates"] >= 20 and 0.0 <= chk["p_value"] <= 1.0
    lines = posterior_lines(block)
    assert lines[0].startswith("  posterior 50% region")
    if not block["separates_classes"]:
        assert any("cannot separate the classes" in ln for ln in lines)


def test_the_population_answer_is_the_prior_on_the_plane():
    """The answer where the plane cannot be read (`posterior.unread`): the estimator's
    training population on the plane. Its draws' classes give back the base rates it states
    (within sampling error of 4000 draws), its class information is 0, and the mixture
    fitted for its regions puts the level's mass in them (pieces within 0.02)."""
    import numpy as np

    from vfensemble.plane.classify import default_classifier
    from vfensemble.posterior.estimator import load_estimator
    from vfensemble.posterior.unread import population_posterior

    est = load_estimator("clip30_perfold")
    pop = population_posterior(est)
    assert pop.class_probabilities == est.meta["class_base_rates"]
    assert pop.class_information == 0.0 and not pop.separates
    labels = default_classifier().predict(pop.samples[:, 0], pop.samples[:, 1]).labels
    for c, rate in est.meta["class_base_rates"].items():
        assert abs(np.mean(labels.astype(str) == c) - rate) < 0.02, c
    for level, region in pop.regions.items():
        mass = sum(p["mass"] for p in region.pieces)
        assert abs(mass - level) < 0.02, (level, mass)
        inside = np.mean(pop.log_density >= region.log_threshold)
        assert abs(inside - level) < 0.01
