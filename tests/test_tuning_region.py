"""The region of the (Q_lr, Q_ap) plane a waveform allows:
profile likelihood on the calibration twins (made at the tuning model's own RK4 step, so
only the camera separates them from the model), the pieces of a multimodal profile, and
bad input. Budgets are small (m and k only, 4-6 LM iterations); benchmarks/
region_calibration.py runs the full region after a full tune."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from vfensemble.errors import SpecError
from vfensemble.model.ensemble import Ensemble
from vfensemble.tuning.objective import Objective, Tracker
from vfensemble.tuning.region import down_to_symmetry, grid, profile_region
from vfensemble.tuning.region_result import (
    ProfilePoints,
    RegionContext,
    crossing,
    shortfall,
    summarize,
)
from vfensemble.tuning.scoring import SETTLED, Tolerances
from vfensemble.tuning.spec import FitSpec, Noise, RegionSpec
from vfensemble.tuning.twins import CALIBRATION_DIR, calibration_sets, pixel_cm
from vfensemble.waveform import read_waveform

MK = (("m", "log", 0.5, 2.0), ("k", "log", 0.5, 2.0))
# Level 0.95, noise 0.005 cm, best-fit chi2 1000, the seven-mass model.
CONTEXT = RegionContext(0.95, 0.005, "test", 1000.0, (3, "moving", "global"), iterations=1)


def region_of(name: str, n_lr: int, n_ap: int, iterations: int):
    wf = read_waveform(CALIBRATION_DIR / f"{name}.csv")
    truth = calibration_sets()[name][0]
    # The profiles start 3 % off the truth in the right fold's masses.
    seed = truth.replace(m=truth.m * np.array([1.0, 1.03])[:, None, None])
    reg = profile_region(wf, [seed], RegionSpec(n_lr=n_lr, n_ap=n_ap, n_joint=0,
                                                max_iterations=iterations), FitSpec(dims=MK))
    return wf, reg


@pytest.fixture(scope="module")
def healthy():
    return region_of("C_healthy_1", 7, 5, 6)


@pytest.fixture(scope="module")
def paralysis():
    return region_of("C_paralysis_1", 5, 0, 4)


@pytest.fixture(scope="module")
def polyp():
    return region_of("C_polyp_1", 5, 5, 5)


def covers(interval: list[float], q: float) -> bool:
    return bool(interval) and interval[0] <= q <= interval[1]


def test_calibration_twins_carry_their_generating_set_and_true_q():
    names = sorted(p.stem for p in CALIBRATION_DIR.glob("*.csv"))
    assert names == sorted(calibration_sets())
    groups = [json.loads((CALIBRATION_DIR / f"{n}.json").read_text())["class"] for n in names]
    assert sorted(groups) == sorted(["healthy", "nodule", "polyp", "paralysis"] * 2)
    side = json.loads((CALIBRATION_DIR / "C_polyp_1.json").read_text())
    assert side["synthetic"] is True and side["regime_280ms"] == "periodic"
    assert side["simulation"]["dt_ms"] == 0.01
    assert side["Q_lr"] > 1.15 and side["Q_ap"] > 1.5


def test_the_likelihood_fits_the_truth_at_the_camera_noise_on_the_same_samples():
    """The generating set's squared difference per sample, in units of the twin's noise
    variance, is the camera's (1 px Gaussian and the pixel grid's 1/12 px²: 1.08, ± 0.03
    for 3072 samples), with the delay of least squares found between samples from the
    oversampled trajectory: at the camera's rate alone its interpolation added up to 0.2
    (1.30 on this twin). Every member, at any delay, is compared on the same 512 samples of
    the data, so that their misfits differ by the model only."""
    wf = read_waveform(CALIBRATION_DIR / "C_healthy_2.csv")
    truth = calibration_sets()["C_healthy_2"][0]
    sigma = wf.meta["noise_px_rms"] * wf.meta["pixel_cm"]
    obj = Objective(wf, SETTLED, Tolerances(), Tracker(), fit_f0=True)
    others = [truth.replace(m=truth.m * f) for f in (1.02, 0.97)]
    ev = obj(Ensemble.from_sets([truth] + others), "test", residuals=True)
    per_sample = ev.misfit_cm2 / (obj.lengths.n_fft * obj.exp.shape[1]) / sigma ** 2
    assert 1.0 < per_sample[0] < 1.15
    assert (per_sample[1:] > per_sample[0]).all()
    assert ev.misfit_window.tolist() == [512] * 3
    assert np.allclose(np.sum(ev.misfit_residual ** 2, axis=1), ev.misfit_cm2)


def test_the_region_covers_the_truth_on_two_twins(healthy, paralysis, polyp):
    """Measured from 3 % off the truth: C_polyp_1 Q_lr 1.210-1.245 (true 1.214), Q_ap
    1.609-1.769 (1.700); C_healthy_1 Q_lr 1.010-1.047 (1.016), Q_ap 1.021-1.217 (1.078);
    C_paralysis_1 Q_lr 1.303-1.322 (1.320: too close to an end to assert on any machine),
    Q_ap 1.061-1.133 (1.078)."""
    for name, (_, r) in (("C_polyp_1", polyp), ("C_healthy_1", healthy)):
        q = json.loads((CALIBRATION_DIR / f"{name}.json").read_text())
        assert covers(r.q_lr, q["Q_lr"]) and covers(r.q_ap, q["Q_ap"]), name
    q = json.loads((CALIBRATION_DIR / "C_paralysis_1.json").read_text())
    assert covers(paralysis[1].q_ap, q["Q_ap"])
    reg = healthy[1]
    # Noise from the data: the residual of the best fit is the camera's (1 px rms plus
    # quantization, 1.04 px) to within 10 %, and white (lag-1 autocorrelation near 0).
    for r in (reg, paralysis[1], polyp[1]):
        assert r.noise_cm == pytest.approx(np.sqrt(1 + 1 / 12) * pixel_cm(), rel=0.1)
        assert r.noise_source.startswith("residual of the best")
    assert reg.complete and reg.level == 0.95
    assert reg.threshold_1d == pytest.approx(3.841, abs=1e-3)


def test_a_sharp_optimum_gives_a_narrow_region(healthy, paralysis):
    # Measured: Q_lr widths 0.037 (C_healthy_1) and 0.019 (C_paralysis_1); Q_ap 0.20 on
    # C_healthy_1: the edges pin Q_lr better than Q_ap.
    for _, reg in (healthy, paralysis):
        assert reg.q_lr[1] - reg.q_lr[0] < 0.05
    assert paralysis[1].class_probabilities["paralysis"] > 0.9
    assert healthy[1].class_probabilities["healthy"] > 0.5
    assert sum(healthy[1].class_probabilities.values()) == pytest.approx(1.0)
    # The point reported lies inside the region, and is its least asymmetric member.
    q = healthy[1].parsimonious_q
    assert covers(healthy[1].q_lr, q["Q_lr"])
    assert q["delta_chi2_judged"] <= healthy[1].threshold_1d
    frame = healthy[1].frame()
    assert {"Q_lr", "Q_ap", "chi2", "delta_chi2", "weight", "complete"} <= set(frame.columns)


def test_two_basins_are_two_pieces_not_one_interval():
    # A Q_lr profile with two minima and a barrier (Δχ² 40) between: two pieces, and the
    # hull spans both.
    q = np.array([1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6])
    chi = 1000 + np.array([30.0, 2.0, 0.0, 40.0, 1.0, 3.0, 25.0])
    n = q.size
    vals = np.tile(calibration_sets()["C_healthy_1"][0].to_vector(), (n, 1))
    reg = summarize(ProfilePoints(np.array(["Q_lr"] * n), q, np.full(n, np.nan), q,
                                  np.full(n, 1.1), chi, vals), CONTEXT)
    pieces = [p for p in reg.pieces if p["axis"] == "Q_lr"]
    assert len(pieces) == 2
    assert pieces[0]["interval"][1] < 1.3 < pieces[1]["interval"][0]
    assert reg.q_lr[0] == pieces[0]["interval"][0] and reg.q_lr[1] == pieces[1]["interval"][1]
    # Ends by the quadratic through a kept value and its rejected neighbour.
    assert pieces[0]["interval"][1] == pytest.approx(crossing(1.2, 0.0, 1.3, 40.0,
                                                              reg.threshold_1d))
    assert not pieces[0]["open"] and not pieces[1]["open"]


def test_the_optimizer_shortfall_comes_from_starts_that_reached_the_same_constraint():
    # Grid point 0: two reached starts 12 apart; point 1: one start did not reach its
    # constraint (its χ² says nothing about the constrained optimum); point 2: 4 apart.
    chi = np.array([100.0, 112.0, 50.0, 500.0, 80.0, 84.0])
    reached = np.array([True, True, True, False, True, True])
    problem = np.array([0, 0, 1, 1, 2, 2])
    s, pairs = shortfall(chi, reached, problem)
    # Two runs: the spread estimates μ, the lower run's 95 % quantile is μ ln(20) / 2.
    assert pairs == 2 and s == pytest.approx(np.log(20) / 2 * (12.0 + 4.0) / 2)
    assert shortfall(chi, np.zeros(6, bool), problem) == (0.0, 0)
    # Three runs: the range of three estimates 1.5 μ, the lowest run's quantile μ ln(20) / 3.
    s3, pairs3 = shortfall(np.array([100.0, 109.0, 103.0]), np.ones(3, bool), np.zeros(3))
    assert pairs3 == 1 and s3 == pytest.approx(9.0 / 1.5 * np.log(20) / 3)


def test_the_shortfall_quantile_holds_for_exponential_runs():
    # Simulated starts with exponential shortfalls of mean 10: the lowest of three lies
    # above the stated shortfall in about 5 % of grid points.
    rng = np.random.default_rng(0)
    runs = rng.exponential(10.0, size=(4000, 3))
    s, _ = shortfall(runs.ravel(), np.ones(runs.size, bool), np.repeat(np.arange(4000), 3))
    assert np.mean(runs.min(axis=1) > s) == pytest.approx(0.05, abs=0.01)


def test_the_shortfall_widens_the_region_by_what_the_search_may_have_missed():
    # A point Δχ² 10 above the optimum is outside at level 0.95 (3.84), and inside once the
    # profile values may lie 8 above their constrained optima; the table keeps the raw Δχ².
    q = np.array([1.0, 1.1, 1.2, 1.3])
    chi = 1000 + np.array([30.0, 10.0, 0.0, 30.0])
    vals = np.tile(calibration_sets()["C_healthy_1"][0].to_vector(), (q.size, 1))
    pts = ProfilePoints(np.array(["Q_lr"] * q.size), q, np.full(q.size, np.nan), q,
                        np.full(q.size, 1.1), chi, vals)
    plain = summarize(pts, CONTEXT)
    wide = summarize(pts, replace(CONTEXT, shortfall=8.0))
    assert plain.q_lr[0] > 1.1 and wide.q_lr[0] < 1.1
    assert wide.shortfall_chi2 == 8.0 and wide.to_json()["optimizer_shortfall_chi2"] == 8.0
    grid_rows = wide.points["profile"] == "Q_lr"
    assert np.allclose(np.sort(wide.points["delta_chi2"][grid_rows]), [0.0, 10.0, 30.0, 30.0])
    assert np.allclose(np.sort(wide.points["delta_chi2_judged"][grid_rows]), [0, 2, 22, 22])
    # The likelihood weights follow the judged values.
    w = wide.points["weight"][grid_rows][np.argsort(q)]
    assert w[1] == pytest.approx(np.exp(-1.0))


def test_grid_is_dense_near_the_best_fit_and_stops_at_one():
    g = grid(1.2, 7)
    assert g.min() == pytest.approx(1.0) and 1.2 in g
    steps = np.diff(np.log(g))
    assert steps[-1] > 3 * steps[len(steps) // 2]


def test_grids_continue_down_to_symmetry():
    g0 = grid(2.0, 7)  # stops at 2.0 exp(-0.3) = 1.48
    g = down_to_symmetry(g0)
    assert g.min() == pytest.approx(1.0) and set(g0) <= set(g)
    assert np.all(np.diff(np.log(g[g <= g0.min()])) <= 0.1 + 1e-9)
    near = grid(1.05, 7)
    assert np.array_equal(down_to_symmetry(near), near)


@pytest.mark.parametrize("make, needle", [
    (lambda: RegionSpec(level=1.0), "--level"), (lambda: RegionSpec(level=0.0), "--level"),
    (lambda: RegionSpec(max_iterations=0), "--region-iterations"),
    (lambda: RegionSpec.of_grid(1), "--region-grid"),
    (lambda: Noise(0.0), "--noise-cm"), (lambda: Noise(float("nan")), "--noise-cm")])
def test_bad_region_options(make, needle):
    with pytest.raises(SpecError, match=needle):
        make()


def test_the_path_to_symmetry_starts_from_a_symmetric_set_of_the_same_scale():
    from vfensemble.tuning.region import asymmetry_prior, symmetrized
    from vfensemble.tuning.region_result import lower_envelope
    from vfensemble.tuning.report import q_factors as factors
    from vfensemble.tuning.space import point_of, space

    ps = calibration_sets()["C_polyp_1"][0]
    sym = symmetrized(ps)
    q = factors(sym)
    assert q["Q_lr"] == pytest.approx(1.0) and q["Q_ap"] == pytest.approx(1.0)
    for f in ("m", "k"):  # the geometric mean per layer, which sets f0, is kept
        a, b = np.log(getattr(ps, f)), np.log(getattr(sym, f))
        assert np.allclose(a.mean(axis=(0, 2)), b.mean(axis=(0, 2)))
    sp = space(sym, MK)
    prior = asymmetry_prior(sp, 0.1)
    x = np.vstack([np.full(sp.dim, 0.5), point_of(sp, ps)])
    r = prior(x)
    assert np.allclose(r[0], 0.0)
    # The heavy segment (right fold, medial, m x 1.7) is the prior's largest residual.
    j = int(np.argmax(np.abs(r[1])))
    assert sp.names[[i for i, f in enumerate(sp.fields) if f == "m"][j]] == "m_R_2"
    # The envelope keeps the lowest point of each 1 % bin, in order of Q.
    qv = np.array([1.0, 1.001, 1.2, 1.1, 1.102])
    d = np.array([5.0, 1.0, 0.0, 9.0, 2.0])
    assert list(lower_envelope(qv, d)) == [1, 4, 2]


def test_the_path_priors_on_one_factor_leave_the_other_free():
    """`along="ap"` penalizes the segments' spread within each fold, not a whole fold's
    detuning (a paralysis); `along="lr"` the reverse; "both" either."""
    from vfensemble.tuning.region import asymmetry_prior, symmetrized
    from vfensemble.tuning.space import point_of, space

    base = symmetrized(calibration_sets()["C_healthy_1"][0])
    sp = space(base, MK)
    detuned = base.replace(m=base.m * np.array([1.0, 1.4])[:, None, None])  # a whole fold
    graded = base.replace(m=base.m * np.array([1.3, 1.0, 0.8])[None, None, :])  # A/P
    x = np.vstack([point_of(sp, detuned), point_of(sp, graded)])
    norms = {a: np.abs(asymmetry_prior(sp, 0.1, a)(x)).max(axis=1) for a in ("both", "ap", "lr")}
    assert norms["ap"][0] < 1e-9 and norms["ap"][1] > 1.0
    assert norms["lr"][1] < 1e-9 and norms["lr"][0] > 1.0
    assert (norms["both"] > 1.0).all()
    with pytest.raises(ValueError, match="along"):
        asymmetry_prior(sp, 0.1, "dv")
