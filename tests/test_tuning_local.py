"""The least-squares form of the objective and the Levenberg-Marquardt polish, and the
alignment the objective uses for subharmonic waveforms."""

from __future__ import annotations

import numpy as np
import pytest

from vfensemble.model.ensemble import Ensemble
from vfensemble.model.params import nominal, subject
from vfensemble.tuning.global_search import polish
from vfensemble.tuning.objective import SETTLED, Objective, Tolerances, Tracker, pixel_cm_of
from vfensemble.tuning.space import WIDE_DIMENSIONS, space
from vfensemble.tuning.twins import SYNTHETIC_DIR
from vfensemble.waveform import read_waveform


@pytest.fixture(scope="module")
def u1_objective():
    wf = read_waveform(SYNTHETIC_DIR / "U1.csv")
    return Objective(wf, SETTLED, Tolerances(), Tracker())


def test_squared_residual_norm_is_the_objective_and_non_vibrating_rows_are_nan(u1_objective):
    sets = [subject("U1"), subject("H1"), nominal(), nominal().replace(Ps=0.0005)]
    ev = u1_objective(Ensemble.from_sets(sets), residuals=True)
    assert ev.sustained.tolist() == [True, True, True, False]
    norm2 = np.sum(ev.residual[:3] ** 2, axis=1)
    assert np.allclose(norm2, ev.objective[:3], rtol=1e-12)
    assert np.isnan(ev.residual[3]).all()
    # Without the request nothing extra is kept.
    assert u1_objective(Ensemble.from_sets(sets[:1])).residual is None


def test_subharmonic_twin_aligned_by_its_largest_correlation_reaches_the_noise_floor(
        u1_objective):
    # U1 vibrates with period 2: the correlation peak nearest zero lag is half a pattern off
    # (J 3.87 there); the largest peak gives its own generating set J near the 1-pixel floor.
    j = u1_objective(Ensemble.from_sets([subject("U1")])).objective[0]
    floor = u1_objective.noise_floor(pixel_cm_of(read_waveform(SYNTHETIC_DIR / "U1.csv")))
    assert j < 1.6 * floor


def test_polish_descends_from_a_perturbed_set_within_its_budget():
    wf = read_waveform(SYNTHETIC_DIR / "H3.csv")
    tracker = Tracker()
    obj = Objective(wf, SETTLED, Tolerances(), tracker)
    sp = space(subject("H3"), WIDE_DIMENSIONS)
    x0 = np.full(sp.dim, 0.5)
    x0[sp.names.index("m_R_1")] = 0.56  # right ventral mass 8 % heavier
    x0[sp.names.index("k_L_2")] = 0.45
    j_truth = obj(sp.ensemble(np.full((1, sp.dim), 0.5))).objective[0]
    j0 = obj(sp.ensemble(x0[None])).objective[0]
    before = tracker.members
    j, x, used, why = polish(obj, sp, x0, budget=600)
    assert tracker.members - before == used <= 600
    assert j <= j0
    # J is the squared norm of the residual the polish minimizes: re-evaluated at its x.
    assert obj(sp.ensemble(x[None])).objective[0] == pytest.approx(j, rel=1e-9)
    # Most of the way back to the generating set's own J.
    assert j - j_truth < 0.2 * (j0 - j_truth), why
    again = polish(Objective(wf, SETTLED, Tolerances(), Tracker()), sp, x0, budget=600)
    assert np.array_equal(again[1], x)


def test_f0_profile_compares_a_member_at_the_mass_scale_that_matches_the_experiment():
    # All masses × a² stretch the trajectory in time by a (f0 / a) and change nothing else:
    # under the f0 profile that member is compared, and reported, at the generating masses.
    wf = read_waveform(SYNTHETIC_DIR / "H3.csv")
    truth = subject("H3")
    a = 1.04
    slow = truth.replace(m=truth.m * a * a, m_body=truth.m_body * a * a)
    plain = Objective(wf, SETTLED, Tolerances(), Tracker())
    prof = Objective(wf, SETTLED, Tolerances(), Tracker(), fit_f0=True)
    j_truth = plain(Ensemble.from_sets([truth])).objective[0]
    assert plain(Ensemble.from_sets([slow])).objective[0] > 20 * j_truth
    ev = prof(Ensemble.from_sets([slow, truth]))
    assert ev.stretch[0] == pytest.approx(a, rel=2e-3)
    assert ev.stretch[1] == pytest.approx(1.0, abs=2e-3)
    assert ev.objective[0] == pytest.approx(j_truth, rel=0.15)
    back = prof.best_set if prof.best_j == ev.objective[0] else None
    m_scaled = ev.values[0][Ensemble.from_sets([truth]).layout.slices["m"]]
    assert np.allclose(m_scaled, truth.m.ravel(), rtol=5e-3)
    assert back is None or np.allclose(back.m, truth.m, rtol=5e-3)


def test_f0_profile_in_chunks_gives_the_same_evaluation(monkeypatch):
    # A region's profiles launch thousands of members at once; the f0 profile simulates
    # them in chunks of bounded memory, with results identical to one launch.
    import vfensemble.tuning.objective as objective

    wf = read_waveform(SYNTHETIC_DIR / "H1.csv")
    sp = space(subject("H1"))
    x = np.clip(0.5 + 0.05 * np.random.default_rng(0).normal(size=(12, sp.dim)), 0, 1)
    whole = Objective(wf, SETTLED, Tolerances(), Tracker(), fit_f0=True)(
        sp.ensemble(x), residuals=True)
    monkeypatch.setattr(objective, "STRETCH_CHUNK_MB", 1.0)  # a few members per chunk
    parts = Objective(wf, SETTLED, Tolerances(), Tracker(), fit_f0=True)(
        sp.ensemble(x), residuals=True)
    assert np.array_equal(whole.objective, parts.objective, equal_nan=True)
    assert np.array_equal(whole.misfit_cm2, parts.misfit_cm2, equal_nan=True)
    assert np.array_equal(whole.stretch, parts.stretch)
