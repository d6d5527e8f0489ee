"""One computation for the search and the report: a member's error
variables do not depend on the batch it was evaluated in, the report's final numbers are the
search's numbers for the same set, and `reached_tolerances` follows the printed numbers."""

from __future__ import annotations

import numpy as np
import pytest

from vfensemble.analysis import error_variables
from vfensemble.model.ensemble import Ensemble
from vfensemble.model.params import nominal, subject
from vfensemble.run.simulate import simulate
from vfensemble.tuning.objective import FINE, PEAK_FRACTION, Objective, Tolerances, Tracker
from vfensemble.tuning.tune import tune
from vfensemble.tuning.twins import SYNTHETIC_DIR
from vfensemble.waveform import read_waveform

KEYS = ("objective", "f_err_hz", "h_err_max_cm", "A_err_max_cm")


def met(final: dict, tol: Tolerances) -> bool:
    return bool(final["sustained"] and abs(final["f_err_hz"]) <= tol.f_hz
                and final["h_err_max_cm"] <= tol.h_cm and final["A_err_max_cm"] <= tol.a_cm)


@pytest.fixture(scope="module")
def bagls_cm():
    from vfensemble.hsv.extract import extract

    # Stated scale: the fitted glottal length of clip0 is 1.2 cm (px -> cm by 1.2 / length_px).
    wf = extract("datasets/bagls/clip0.mp4", glottal_length_cm=1.2).waveform
    assert wf.units == "cm" and wf.data.shape[0] == 30
    return wf


def test_bagls_best_member_of_the_search_equals_its_report(bagls_cm):
    res = tune(bagls_cm, nominal(), method="global", budget=97, seed=3)
    rep = res.report
    assert rep["short_clip"] is True
    search, final = rep["stages"][-1], rep["final"]
    assert search["name"] == "global"
    for key in KEYS:
        assert final[key] == pytest.approx(search[key], rel=1e-9, abs=1e-12), key
    assert final["reached_tolerances"] == met(final, Tolerances())


def test_a_members_numbers_do_not_depend_on_its_batch(bagls_cm):
    # Four vibrating members with different aligned windows and one that does not vibrate.
    sets = [nominal(), subject("H1"), subject("P1").replace(Ps=0.6 * subject("P1").Ps),
            subject("U1"), subject("N2")]
    obj = Objective(bagls_cm, FINE, Tolerances(), Tracker())
    together = obj(Ensemble.from_sets(sets))
    assert together.sustained.sum() == 4 and np.unique(together.window).size >= 3
    for i, ps in enumerate(sets):
        alone = obj(Ensemble.from_sets([ps]))
        assert alone.window[0] == together.window[i]
        for key in KEYS:
            assert alone.row(0)[key] == pytest.approx(together.row(i)[key], rel=1e-9,
                                                      nan_ok=True), (i, key)


def test_h1_final_numbers_are_the_thesis_error_variables_and_decide_the_tolerances():
    wf = read_waveform(SYNTHETIC_DIR / "H1.csv")
    tol = Tolerances()
    res = tune(wf, nominal(), method="thesis", tol=tol)
    final = res.report["final"]
    assert final["n_fft"] == 512
    assert final["reached_tolerances"] == met(final, tol)
    # The fine stage's own row for its best set is the final row.
    fine = res.report["stages"][-1]
    for key in KEYS:
        assert final[key] == pytest.approx(fine[key], rel=1e-9), key
    # analysis.error_variables (docs/model.md §4, 512-point FFT) on that member alone.
    obj = res.final_objective
    sim = simulate([res.best], duration_ms=obj.lengths.sim_ms, fs_hz=obj.fs)
    tv = error_variables(obj.exp, sim.edges[0, obj.skip:], obj.fs, n_fft=512,
                         peak_fraction=PEAK_FRACTION)
    assert final["f_err_hz"] == pytest.approx(float(tv["f_tilde_hz"]), abs=1e-9)
    assert np.allclose(final["h_err_cm"], tv["h_tilde"], atol=1e-12)
    assert np.allclose(final["A_err_cm"], tv["a_tilde"], atol=1e-12)
    # Tighter tolerances than the numbers reached: the same numbers, reported as not met.
    strict = Tolerances(abs(final["f_err_hz"]) / 2, final["h_err_max_cm"] / 2, 1.0)
    again = tune(wf, res.best, method="thesis", tol=strict, budget=1)
    assert again.report["final"]["reached_tolerances"] is False
    assert again.report["final"]["f_err_hz"] == pytest.approx(final["f_err_hz"], rel=1e-9)


def test_the_report_uses_the_noise_the_user_gave_not_one_pixel():
    """The near-optimal members (the uncertainty) lie within J_best plus the noise floor:
    the J that the camera noise alone gives. With `--noise-px 3` that floor is three
    pixels', not one pixel's (the report used one pixel whatever the user said)."""
    from vfensemble.tuning.objective import pixel_cm_of
    from vfensemble.tuning.report import finish
    from vfensemble.tuning.spec import Noise, TuneSpec
    from vfensemble.tuning.stage import StageResult

    wf = read_waveform(SYNTHETIC_DIR / "H1.csv")
    px = pixel_cm_of(wf)
    obj = Objective(wf, FINE, Tolerances(), Tracker())
    sets = [subject("H1"), subject("H1").replace(m=subject("H1").m * 1.01), nominal()]
    ev = obj(Ensemble.from_sets(sets))
    stage = StageResult("global", sets[0], ev.row(0), 3, 0.0, True, [], obj)
    reps = {k: finish(wf, sets[0], [stage], Tracker(), TuneSpec(noise=noise)).report
            for k, noise in (("one", Noise()), ("three", Noise.of_options(wf, noise_px=3.0)))}
    one, three = reps["one"], reps["three"]
    assert one["noise"]["cm"] == pytest.approx(px)
    assert "1 pixel" in one["noise"]["source"]
    assert three["noise"]["cm"] == pytest.approx(3.0 * px)
    assert "--noise-px 3" in three["noise"]["source"]
    assert three["noise"]["objective"] == pytest.approx(obj.noise_floor(3.0 * px))
    assert three["uncertainty"]["noise_objective"] == three["noise"]["objective"]
    # Three pixels of noise hide more than one pixel does.
    assert three["noise"]["objective"] > 2.0 * one["noise"]["objective"] > 0.0
