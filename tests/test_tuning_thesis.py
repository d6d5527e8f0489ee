"""Thesis stages on the H1 twin (issue 5 sections 2 and 4) and the twins' camera model."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vfensemble.params import nominal, subject
from vfensemble.tuning.objective import Tolerances
from vfensemble.tuning.report import tune
from vfensemble.tuning.twins import SYNTHETIC_DIR, make_twin, pixel_cm
from vfensemble.waveform import read_waveform


@pytest.fixture(scope="module")
def h1_tuned():
    wf = read_waveform(SYNTHETIC_DIR / "H1.csv")
    return tune(wf, nominal(), method="thesis")


def test_h1_twin_from_nominal_meets_the_thesis_tolerances(h1_tuned):
    f = h1_tuned.report["final"]
    # The thesis reached 0.220 Hz, 0.0099 cm, 0.0089 cm on its H1 data (MODEL.md section 4).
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
    from vfensemble.ensemble import Ensemble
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
