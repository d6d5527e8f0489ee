"""The posterior room: prior, camera and features, the numpy mixture, the public API and
the prior sweep (vfensemble/posterior, sweep sampling = "prior")."""

from __future__ import annotations

import numpy as np
import pytest

from vfensemble.errors import SpecError, WaveformError
from vfensemble.posterior.estimator import Mixture, credibility, hdr_threshold
from vfensemble.posterior.observe import (
    FEATURES,
    camera_frames,
    features,
    mirror,
    mirror_features,
)
from vfensemble.posterior.prior import load_prior


def sines(f_hz: float = 173.0, n: int = 512, fs: float = 2000.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    amp = np.array([0.03, 0.05, 0.04, 0.035, 0.055, 0.045])
    ph = rng.uniform(0, 0.5, 6)
    x = amp * np.maximum(np.sin(2 * np.pi * f_hz * t[:, None] + ph), -0.2)
    x[:, :3] *= -1.0  # left fold negative
    return x


def test_prior_draws_are_seeded_and_asymmetric_where_the_toml_says():
    pr = load_prior("population")
    a, la = pr.sample(2000, np.random.default_rng([1, 2]))
    b, lb = pr.sample(2000, np.random.default_rng([1, 2]))
    assert a.equals(b) and all(np.array_equal(la[k], lb[k]) for k in la)
    # The large spread of the whole-fold scaling is drawn with probability p_large.
    large = np.abs(la["fold_log_m"]) > 0.15
    assert 0.2 < large.mean() < 0.45
    lo, hi = pr.camera.glottal_px
    assert la["glottal_px"].min() >= lo and la["glottal_px"].max() <= hi
    assert la["start_ms"].min() >= pr.camera.start_ms[0]
    # Levels around the 14 Appendix A sets: median Ps near their 0.0105.
    assert 0.007 < np.median(a["Ps"]) < 0.015


def test_prior_toml_errors_name_file_and_field(tmp_path):
    from vfensemble.posterior.prior import PRIORS_DIR

    text = (PRIORS_DIR / "population.toml").read_text().replace("widen = 1.25", "widen = -1")
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(SpecError, match=r"bad.toml: \[levels\] widen = -1"):
        load_prior(str(p))
    with pytest.raises(SpecError, match="no shipped prior"):
        load_prior("nonexistent")
    good = (PRIORS_DIR / "population.toml").read_text()
    p.write_text(good.replace('source = "appendix_a_symmetrized"', 'source = "mirror"'))
    with pytest.raises(SpecError, match=r"\[shape\] source = 'mirror'; supported: "
                                        r"'appendix_a_symmetrized', 'appendix_a'"):
        load_prior(str(p))


def _settings(text: str) -> list[str]:
    return [ln.split("#")[0].strip() for ln in text.splitlines()
            if ln.split("#")[0].strip()]


def test_the_shape_source_keeps_or_averages_each_sets_folds():
    from vfensemble.posterior.prior import PRIORS_DIR

    sym = load_prior("population")
    per = load_prior("population_perfold")
    # The shipped per-fold prior is the population prior but for its name and shape source.
    a = _settings((PRIORS_DIR / "population.toml").read_text())
    b = _settings((PRIORS_DIR / "population_perfold.toml").read_text())
    assert [(x, y) for x, y in zip(a, b, strict=True) if x != y] == [
        ('name = "population"', 'name = "population_perfold"'),
        ('source = "appendix_a_symmetrized"', 'source = "appendix_a"')]
    for f in ("m", "k", "kappa_s", "kappa", "d_lo"):
        assert np.array_equal(sym.shapes[f][:, 0], sym.shapes[f][:, 1])
        np.testing.assert_allclose(per.shapes[f].mean(axis=1), sym.shapes[f][:, 0],
                                   atol=1e-12)
    # The paralysis sets' folds differ: per fold, their left/right pattern is kept.
    assert np.abs(per.shapes["k"][:, 0] - per.shapes["k"][:, 1]).max() > 0.1


def test_camera_quantizes_to_the_pixel_and_starts_where_drawn():
    pr = load_prior("population_perfold")
    cam = pr.camera
    fs = cam.frame_rate_hz * cam.oversample
    n_fine = int(cam.simulate_ms * fs / 1000)
    fine = np.tile(np.arange(n_fine, dtype=float)[None, :, None], (2, 1, 6)) * 1e-4
    px = np.array([256.0, 200.0])
    frames = camera_frames(fine, fs, cam, px, np.zeros(2), np.array([20.0, 30.1]),
                           np.random.default_rng(0))
    assert frames.shape == (2, cam.frames, 6)
    cm = cam.glottal_length_cm / px
    assert np.allclose(frames / cm[:, None, None], np.rint(frames / cm[:, None, None]))
    # First frame at 20 ms (sample 200 of 10 kHz) and 30.1 ms (sample 301), within a pixel.
    assert abs(frames[0, 0, 0] - 200e-4) <= cm[0] / 2 + 1e-12
    assert abs(frames[1, 0, 0] - 301e-4) <= cm[1] / 2 + 1e-12


def test_features_read_f0_and_mirror_exactly():
    x = sines()
    f = features(x[None], 2000.0)
    assert f.shape == (1, len(FEATURES))
    assert np.exp(f[0, FEATURES.index("log_f0")]) == pytest.approx(173.0, rel=2e-3)
    g = features(mirror(x)[None], 2000.0)
    assert np.allclose(mirror_features(f), g, atol=1e-9)
    # A flat waveform has no first harmonic: its row is NaN.
    assert np.isnan(features(np.zeros((1, 512, 6)), 2000.0)).all()
    # More harmonics per channel: named alike, mirrored alike, and the clipped sines'
    # higher harmonics are there (they are not a sinusoid).
    from vfensemble.posterior.observe import feature_names

    names = feature_names("harmonic", 3, 8)
    f8 = features(x[None], 2000.0, harmonics=8)
    assert f8.shape == (1, len(names)) == (1, 125)
    assert np.allclose(mirror_features(f8, names), features(mirror(x)[None], 2000.0, 8),
                       atol=1e-9)
    assert abs(f8[0, names.index("right_medial_h4_re")]) > 1e-3


def one_gaussian(mu=(-2.3, -1.2), sd=(0.4, 0.2), rho=0.5) -> Mixture:
    chol = np.array([[sd[0], 0.0], [rho * sd[1], np.sqrt(1 - rho ** 2) * sd[1]]])
    return Mixture(np.array([[0.3, 0.7]]), np.array([[mu, (mu[0] + 1.0, mu[1] - 0.5)]]),
                   np.array([[chol, chol * 0.5]]), 0.005)


def test_mixture_samples_follow_its_density():
    mix = one_gaussian()
    rng = np.random.default_rng(3)
    q = mix.sample(40000, rng)
    assert (q > 1.0 - mix.eps).all()
    # The fraction of draws in a box equals the density's integral over it (grid sum in t).
    t = np.log(q[0] - 1 + mix.eps)
    box = (t[:, 0] < -2.0) & (t[:, 1] > -1.5)
    g0, g1 = np.linspace(-8, -2.0, 300), np.linspace(-1.5, 4, 300)
    tt = np.stack(np.meshgrid(g0, g1, indexing="ij"), -1).reshape(1, -1, 2)
    mass = np.exp(mix.log_density_t(tt)).sum() * (g0[1] - g0[0]) * (g1[1] - g1[0])
    assert box.mean() == pytest.approx(mass, abs=0.01)


def test_hdr_credibility_of_draws_is_uniform():
    """Draws of the mixture itself are covered by its level-a HDR a of the time: the HDR
    code (density on the plane, thresholds from draws) is calibrated by construction."""
    mix = one_gaussian()
    rng = np.random.default_rng(5)
    q = mix.sample(4000, rng)
    ld = mix.log_density_q(q)
    truths = mix.sample(2000, rng)
    ld_truth = mix.log_density_q(truths)[0]  # (2000,)
    cred = credibility(np.broadcast_to(ld[0], (ld_truth.size, ld.shape[1])), ld_truth)
    for a in (0.5, 0.8, 0.95):
        assert (cred < a).mean() == pytest.approx(a, abs=0.03)
    assert hdr_threshold(ld, 0.5)[0] > hdr_threshold(ld, 0.95)[0]


PRIOR_SPEC = {"name": "p", "sampling": "prior", "prior": "population", "members": 6,
              "seed": 3, "duration_ms": 317.0, "fs_hz": 2000.0, "tail_ms": 128.0,
              "shard_members": 3}


def test_prior_spec_refusals_name_the_field():
    from vfensemble.sweep.spec import spec_from_mapping

    spec = spec_from_mapping(dict(PRIOR_SPEC), "p.toml")
    assert spec.n_shards == 2 and spec.prior == "population" and spec.axes == ()
    bad = [({"axes": [{"key": "Q_R", "lo": 0.8, "hi": 1.0}]}, "remove the \\[\\[axes\\]\\]"),
           ({"fs_hz": 4000.0}, "fs_hz = 4000 must be the camera's frame rate"),
           ({"duration_ms": 200.0}, "duration_ms = 200 is shorter than the camera needs"),
           ({"prior": "nope"}, "prior 'nope': no such file"),
           ({"base": "H1"}, "builds its members on the nominal set")]
    for change, msg in bad:
        with pytest.raises(SpecError, match=msg):
            spec_from_mapping({**PRIOR_SPEC, **change}, "p.toml")
    # A grid spec's fingerprint does not change with the new field.
    grid = spec_from_mapping({"axes": [{"key": "Q_R", "lo": 0.8, "hi": 1.0, "count": 2}]},
                             "g.toml")
    assert "prior" not in grid.to_dict() or grid.to_dict()["prior"] == ""


def test_prior_shard_is_reproducible_and_holds_features(tmp_path):
    from vfensemble.sweep.members import PRIOR_COLUMNS
    from vfensemble.sweep.run import read_members, run_shard, run_sweep
    from vfensemble.sweep.shards import shard_columns
    from vfensemble.sweep.spec import spec_from_mapping

    spec = spec_from_mapping(dict(PRIOR_SPEC), "p.toml")
    a = run_shard(spec, 1).table
    b = run_shard(spec, 1).table
    assert list(a.columns) == shard_columns(spec)
    assert a.equals(b)
    assert a["member"].tolist() == [3, 4, 5]
    assert set(PRIOR_COLUMNS) <= set(a.columns) and set(FEATURES) <= set(a.columns)
    ok = a["sustained"].to_numpy()
    assert np.isfinite(a.loc[ok, list(FEATURES)].to_numpy()).all()
    assert np.isnan(a.loc[~ok, list(FEATURES)].to_numpy()).all()
    run_sweep(spec, tmp_path / "s", progress=False)
    df = read_members(tmp_path / "s")
    assert len(df) == 6 and df.iloc[3:].reset_index(drop=True).equals(a)


@pytest.fixture(scope="module")
def twin():
    from vfensemble.tuning.twins import CALIBRATION_DIR
    from vfensemble.waveform import read_waveform

    return read_waveform(CALIBRATION_DIR / "C_paralysis_1.csv")


def test_posterior_of_a_twin_has_nested_regions_and_class_probabilities(twin):
    from vfensemble.posterior import posterior

    post = posterior(twin, samples=3000)
    r50, r95 = post.regions[0.5], post.regions[0.95]
    assert r95.q_lr[0] <= r50.q_lr[0] <= r50.q_lr[1] <= r95.q_lr[1]
    assert r95.q_ap[0] <= r50.q_ap[0] <= r50.q_ap[1] <= r95.q_ap[1]
    assert r95.pieces and sum(p["mass"] for p in r95.pieces) == pytest.approx(0.95, abs=0.05)
    assert sum(post.class_probabilities.values()) == pytest.approx(1.0)
    assert (post.samples >= 1.0 - post.mixture.eps).all()
    # The shipped estimator pools its networks: every one's components, equal weights.
    est = post.estimator
    k = int(est.meta["components"])
    assert post.mixture.weights.shape[1] == k * (1 + len(est.meta.get("ensemble", ())))
    assert post.mixture.weights.sum() == pytest.approx(1.0)
    d = post.to_dict()
    assert set(d["regions"]) == {"0.5", "0.95"} and "population" in d["prior"]
    # The same seed gives the same answer.
    again = posterior(twin, samples=3000)
    assert np.array_equal(post.samples, again.samples)


def test_the_per_fold_prior_is_the_default_and_the_second_prior_answers_on_request(twin):
    from pathlib import Path

    from vfensemble.posterior import posterior
    from vfensemble.posterior.api import PRIORS, select_estimator
    from vfensemble.sweep.spec import load_spec

    assert PRIORS == ("population_perfold", "population")
    est = select_estimator(2000.0, 512)
    assert est.meta["name"] == est.meta["prior"] == "population_perfold"
    assert est.meta["prior_file"] == "priors/population_perfold.toml"
    # Trained on the repository's 10^6-member sweep of the shipped prior file as it is.
    spec = Path(__file__).resolve().parent.parent / "benchmarks/specs/population_perfold_1e6.toml"
    assert est.meta["sweep_fingerprint"] == load_spec(spec).fingerprint
    assert est.meta["sweep_members"] == 1_000_000
    post = posterior(twin, samples=3000)
    assert post.estimator is est and "population_perfold (" in post.to_dict()["prior"]
    # The second prior answers with its own estimator, and its answer is its own.
    other = posterior(twin, prior="population", samples=3000)
    assert other.estimator.meta["name"] == other.estimator.meta["prior"] == "population"
    assert other.to_dict()["prior"].startswith("population (")
    assert not np.array_equal(post.samples, other.samples)
    for p in (post, other):
        r50, r95 = p.regions[0.5], p.regions[0.95]
        assert r95.q_lr[0] <= r50.q_lr[0] <= r50.q_lr[1] <= r95.q_lr[1]
        assert r95.q_ap[0] <= r50.q_ap[0] <= r50.q_ap[1] <= r95.q_ap[1]
        assert sum(p.class_probabilities.values()) == pytest.approx(1.0)
    with pytest.raises(WaveformError, match=r"10000 Hz, 30 frames \(3 ms\); the posterior "
                       r"estimators under the prior population support 2000 Hz with "
                       r"512 frames \(256 ms\) or more \(population\) or 3000-8000 Hz with "
                       r"30 frames or more \(clip30\)"):
        select_estimator(10000.0, 30, prior="population")
    with pytest.raises(SpecError, match=r"prior 'nope': no shipped estimator answers under "
                                        r"it \(shipped: population_perfold, population\)"):
        select_estimator(2000.0, 512, prior="nope")


def test_the_per_fold_map_spec_draws_the_training_sweeps_first_members():
    """`map --spec population_perfold` maps the first 10^5 members of the estimator's
    training sweep: the same draws, shard by shard."""
    from pathlib import Path

    from vfensemble.sweep.members import prior_members
    from vfensemble.sweep.spec import load_spec

    shipped = load_spec("population_perfold")
    root = Path(__file__).resolve().parent.parent
    training = load_spec(root / "benchmarks/specs/population_perfold_1e6.toml")
    assert shipped.load_prior().name == training.load_prior().name == "population_perfold"
    assert (shipped.n_shards, training.n_shards) == (200, 2000)
    for index in (0, 199):
        a, lat_a, ids_a = prior_members(shipped, index)
        b, lat_b, ids_b = prior_members(training, index)
        assert np.array_equal(ids_a, ids_b) and np.array_equal(lat_a, lat_b)


def test_posterior_refuses_what_it_was_not_trained_for(twin):
    from vfensemble.posterior import posterior

    with pytest.raises(WaveformError, match="frame rate 4000 Hz; the posterior estimator "
                                            "population supports 2000 Hz only"):
        posterior((twin.data, 4000.0), estimator="population")
    with pytest.raises(WaveformError, match="300 frames .* support 2000 Hz with 512 frames"):
        posterior((twin.data[:300], 2000.0))
    with pytest.raises(WaveformError, match="outside the .* of the training population"):
        posterior((twin.data * 100.0, 2000.0))
    with pytest.raises(WaveformError, match="no first harmonic"):
        posterior((np.zeros((512, 6)), 2000.0))
    long = posterior((np.concatenate([twin.data, twin.data[:100]]), 2000.0), samples=500)
    assert any("first 512 of 612 frames" in n for n in long.notes)


def test_an_edited_prior_is_another_sweep(tmp_path):
    from vfensemble.posterior.prior import PRIORS_DIR
    from vfensemble.sweep.spec import spec_from_mapping

    a = tmp_path / "a.toml"
    b = tmp_path / "b.toml"
    text = (PRIORS_DIR / "population.toml").read_text()
    a.write_text(text)
    b.write_text(text.replace("widen = 1.25", "widen = 1.5"))
    fa = spec_from_mapping({**PRIOR_SPEC, "prior": str(a)}, "p.toml").fingerprint
    fb = spec_from_mapping({**PRIOR_SPEC, "prior": str(b)}, "p.toml").fingerprint
    assert fa != fb
    assert spec_from_mapping({**PRIOR_SPEC, "prior": str(a)}, "p.toml").fingerprint == fa
    a.write_text(text.replace("widen = 1.25", "widen = 1.5"))  # the same file, edited
    assert spec_from_mapping({**PRIOR_SPEC, "prior": str(a)}, "p.toml").fingerprint != fa


def test_answer_block_passes_on_a_twin_and_refuses_another_rate(twin, tmp_path):
    import pyarrow.parquet as pq

    from vfensemble.kernels import init
    from vfensemble.posterior.report import (
        posterior_answer,
        posterior_lines,
        posterior_markdown,
        write_samples,
    )
    from vfensemble.waveform import Waveform

    init("cpu", None)
    post, block = posterior_answer(twin)
    assert block["predictive_check"]["passed"] is True
    assert set(block["regions"]) == {"0.5", "0.95"}
    for r in block["regions"].values():
        assert r["Q_lr"][0] <= r["Q_lr"][1] and r["pieces"]
    assert set(block["class_probabilities"]) == {"healthy", "nodule", "polyp", "paralysis"}
    assert posterior_lines(block)[0].startswith("  posterior 50% region: Q_lr [")
    assert "| 95% |" in posterior_markdown(block)
    t = pq.read_table(write_samples(tmp_path / "region.parquet", post))
    assert t.column_names == ["Q_lr", "Q_ap", "log_density", "label"]
    assert t.num_rows == post.samples.shape[0]
    fast = Waveform(twin.time_ms, twin.data, twin.channels, 10000.0, "cm")
    none, refused = posterior_answer(fast)
    assert none is None and refused["predictive_check"]["passed"] is False
    assert "support 2000 Hz with 512 frames (256 ms) or more (population_perfold)" in refused[
        "refused"]
    assert "refused" in posterior_lines(refused)[0]


def test_the_check_of_features_alone_has_no_time_domain_misfit(twin):
    from vfensemble.kernels import init
    from vfensemble.posterior import load_estimator
    from vfensemble.posterior.check import predictive_check

    init("cpu", None)
    est = load_estimator("population_perfold")
    f = features(twin.data[None, :512], 2000.0)[0]
    c = predictive_check(None, est, k=40, feats=f)
    assert c["passed"] and "best_misfit_px" not in c and c["replicates"] == 40
    full = predictive_check(twin.data[:512], est, k=40)
    assert full["p_value"] == c["p_value"] and full["best_misfit_px"] > 0
