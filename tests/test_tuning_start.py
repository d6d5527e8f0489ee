"""The data-driven start (tuning/start.py): rest positions, scalings, ζ_closed and Ps from
the waveform alone, checked against the twins' generating sets (which the start never
reads)."""

from __future__ import annotations

import numpy as np
import pytest

from vfensemble.ensemble import Ensemble
from vfensemble.params import nominal, subject
from vfensemble.tuning.objective import FINE, Objective, Tolerances, Tracker, pixel_cm_of
from vfensemble.tuning.report import tune
from vfensemble.tuning.start import data_driven_start, edge_stats
from vfensemble.tuning.twins import SYNTHETIC_DIR
from vfensemble.waveform import read_waveform


def test_edge_stats_of_known_sinusoids():
    fs = 2000.0
    t = np.arange(2048) / fs
    right = 0.05 + 0.02 * np.sin(2 * np.pi * 180.0 * t)
    y = np.stack([-right] * 3 + [right] * 3, axis=-1)[None]  # left fold: y = −e
    st = edge_stats(y, fs)
    assert np.allclose(st.mean_edge_cm, 0.05, atol=1e-4)
    assert np.allclose(st.ptp_cm, 0.04, rtol=0.02)
    assert abs(st.f0_hz[0] - 180.0) < 0.5


@pytest.fixture(scope="module")
def p1_start():
    wf = read_waveform(SYNTHETIC_DIR / "P1.csv")
    return wf, data_driven_start(wf, nominal(), Tracker())


def test_p1_rest_positions_from_the_waveform_are_near_the_generating_set(p1_start):
    _, st = p1_start
    true_d = subject("P1").d
    err = np.abs(st.best.d - true_d).max()
    nominal_err = np.abs(nominal().d - true_d).max()
    # The start shifts both layers together, so the layer difference of P1 (up to
    # 0.016 cm) stays; nominal is 0.053 cm off.
    assert err < 0.02 and err < 0.5 * nominal_err


def test_p1_start_fits_as_well_as_the_generating_set(p1_start):
    """J at the start is within the 1-pixel noise floor of the generating set's J, and the
    thesis tolerances are met (measured: J 2.56 against 2.58, at Q_lr 1.025 against the
    true 1.167: the waveform does not pin P1's Q_lr)."""
    wf, st = p1_start
    assert st.reached and st.row["sustained"]
    obj = Objective(wf, FINE, Tolerances(), Tracker())
    j_true = float(obj(Ensemble.from_sets([subject("P1")])).objective[0])
    assert st.row["objective"] <= j_true + obj.noise_floor(pixel_cm_of(wf))


def test_tune_with_data_start_runs_the_start_then_the_search_within_budget():
    wf = read_waveform(SYNTHETIC_DIR / "H1.csv")
    res = tune(wf, nominal(), method="global", budget=81 + 48, seed=3, data_start=True)
    rep = res.report
    assert [s["name"] for s in rep["stages"]] == ["start", "global"]
    assert rep["members_evaluated"] <= 81 + 48
    assert rep["stages"][1]["objective"] <= rep["stages"][0]["objective"]
