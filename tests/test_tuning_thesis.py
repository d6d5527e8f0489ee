"""Thesis stages on the H1 twin and the twins' camera model."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vfensemble.model.params import nominal, subject
from vfensemble.tuning.objective import Tolerances
from vfensemble.tuning.tune import tune
from vfensemble.tuning.twins import SYNTHETIC_DIR, make_twin, pixel_cm
from vfensemble.waveform import read_waveform


@pytest.fixture(scope="module")
def h1_tuned():
    wf = read_waveform(SYNTHETIC_DIR / "H1.csv")
    return tune(wf, nominal(), method="thesis")


def test_h1_twin_from_nominal_meets_the_thesis_tolerances(h1_tuned):
    f = h1_tuned.report["final"]
    # The thesis reached 0.220 Hz, 0.0099 cm, 0.0089 cm on its H1 data (docs/model.md §4).
    assert abs(f["f_err_hz"]) <= 1.0
    assert f["h_err_max_cm"] <= 0.01
    assert f["A_err_max_cm"] <= 0.01
    assert f["reached_tolerances"]
    assert f["n_fft"] == 512
    names = [s["name"] for s in h1_tuned.report["stages"]]
    assert names == ["coarse", "fine"]
    # Nominal starts ~30 Hz too low against H1 (164 Hz): the coarse stage moved it.
    assert abs(h1_tuned.stages[0].row["f_err_hz"]) < 3.0


def test_objective_of_the_generating_set_is_at_the_noise_floor(h1_tuned):
    from vfensemble.model.ensemble import Ensemble
    from vfensemble.tuning.objective import FINE, Objective, Tracker

    wf = read_waveform(SYNTHETIC_DIR / "H1.csv")
    obj = Objective(wf, FINE, Tolerances(), Tracker())
    ev = obj(Ensemble.from_sets([subject("H1"), nominal()]))
    assert ev.within(Tolerances()).tolist() == [True, False]
    # 1 px rms noise of 0.0047 cm bounds the time-domain error from below.
    assert 0.8 * pixel_cm() < ev.time_rms_cm[0] < 1.5 * pixel_cm()
    assert ev.objective[0] < ev.objective[1]


def test_twin_files_are_marked_synthetic_and_regenerate_bitwise():
    side = json.loads((SYNTHETIC_DIR / "H1.json").read_text())
    assert side["synthetic"] is True and "SYNTHETIC" in side["source"]
    assert side["params_absolute"]["Ps"] == subject("H1").Ps
    wf = read_waveform(SYNTHETIC_DIR / "H1.csv")
    assert wf.data.shape == (512, 6) and wf.fs_hz == 2000.0
    # Quantized to the pixel of 1.2 cm / 256 px.
    px = wf.data / pixel_cm()
    assert np.allclose(px, np.rint(px), atol=1e-6)
    again = make_twin(subject("H1"), side["seed"])
    assert np.allclose(again.data, wf.data, atol=1e-9)


def test_tolerances_must_be_positive():
    from vfensemble.errors import SpecError

    with pytest.raises(SpecError, match="h_cm"):
        Tolerances(1.0, 0.0, 0.01)


@pytest.fixture(scope="module")
def h1_fine_from_eq_5_7():
    from vfensemble.model.params import DATASETS
    from vfensemble.tuning.objective import Tracker
    from vfensemble.tuning.thesis import fine_stage

    wf = read_waveform(SYNTHETIC_DIR / "H1.csv")
    coarse = subject("H1_coarse", path=DATASETS / "wei2012" / "h1_coarse.csv")
    return wf, coarse, fine_stage(wf, coarse, Tolerances(), Tracker())


def _errors(wf, sets):
    from vfensemble.model.ensemble import Ensemble
    from vfensemble.tuning.objective import FINE, Objective, Tracker

    ev = Objective(wf, FINE, Tolerances(), Tracker())(Ensemble.from_sets(sets))
    return [ev.row(i) for i in range(len(sets))]


def test_thesis_fine_stage_from_eq_5_7_recovers_rho_and_keeps_in_tolerance_sigmas_at_one(
        h1_fine_from_eq_5_7):
    """The H1 twin is made by Appendix A's H1 = eq. 5.9 (ρ = 0.9853 on every m, k, κ; σ 1.046
    on the left dorsal segment only), so the fine stage from eq. 5.7 has a known answer."""
    wf, coarse, res = h1_fine_from_eq_5_7
    assert res.reached
    total = next(r for r in res.records if r["kind"] == "total")
    assert total["rho"] == pytest.approx(0.9853, rel=0.01)
    h1 = subject("H1")
    for f in ("m", "k", "kappa"):
        ratio = np.asarray(getattr(res.best, f)) / np.asarray(getattr(h1, f))
        # Every factor of eq. 5.9 within 1 %, except the left dorsal segment's m, k, κ_4.
        keep = np.ones(ratio.shape, bool)
        keep[0, :, -1] = False
        assert np.allclose(ratio[keep], 1.0, atol=0.01), f


def test_why_the_thesis_sigma_and_40_percent_cut_do_not_reproduce_on_the_twin(
        h1_fine_from_eq_5_7):
    """The thesis' claim (max|h̃|, max|Ã| cut by >= 40 %, σ 1.046 on the left dorsal segment)
    does not reproduce on the twin, for two measured reasons stated here as properties:
    against the twin, eq. 5.7 already meets ε_h and ε_A (the thesis' 0.0171 / 0.0147 cm are
    errors against its recording, not against eq. 5.9), so the σ step never runs and σ stays
    1 (left dorsal factors 4.4 % off eq. 5.9); and the generating set's own max|h̃| (the
    1-pixel noise bias of a peak-to-peak) is above 60 % of eq. 5.7's, so no set can cut
    max|h̃| by 40 %. With ε_A tightened below eq. 5.7's left dorsal |Ã| the σ step moves
    that segment alone, upwards as eq. 5.9 does."""
    from vfensemble.tuning.objective import Tracker
    from vfensemble.tuning.thesis import fine_stage

    wf, coarse, res = h1_fine_from_eq_5_7
    start, truth = _errors(wf, [coarse, subject("H1")])
    assert start["h_err_max_cm"] <= 0.01 and start["A_err_max_cm"] <= 0.01
    assert truth["h_err_max_cm"] > 0.6 * start["h_err_max_cm"]
    assert not [r for r in res.records if r["kind"] == "sigma"]
    left_dorsal = abs(start["A_err_cm"][2])
    assert left_dorsal == pytest.approx(start["A_err_max_cm"])
    tight = fine_stage(wf, coarse, Tolerances(1.0, 0.01, 0.9 * left_dorsal), Tracker())
    sigma = np.array(next(r for r in tight.records if r["kind"] == "total")["sigma"])
    assert sigma[0, 2] > 1.02
    others = np.ones_like(sigma, bool)
    others[0, 2] = False
    assert np.all(sigma[others] == 1.0)


def test_thesis_start_switches_damping_in_contact():
    from vfensemble.tuning.thesis import THESIS_ZETA_CLOSED, segment_factors, thesis_start

    st = thesis_start(nominal())
    assert np.allclose(st.zeta_open, 0.4) and np.allclose(st.zeta_closed, THESIS_ZETA_CLOSED)
    assert thesis_start(subject("P1")) is not None
    assert np.array_equal(thesis_start(subject("P1")).zeta_closed, subject("P1").zeta_closed)
    sig = np.ones((1, 2, 3))
    sig[0, 0, 2] = 1.046
    mk, kap = segment_factors(sig)
    assert mk[0, 0, 0, 2] == 1.046 and kap[0, 0, 0, 3] == 1.046 and kap[0, 0, 0, 2] == 1.0
    assert np.sum(kap != 1.0) == 1
