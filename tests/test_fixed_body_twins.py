"""The fixed-body twins and the body-vs-fixed benchmark."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from vfensemble.model.ensemble import Ensemble
from vfensemble.model.params import subject, subject_ids
from vfensemble.tuning.objective import FINE, Objective, Tolerances, Tracker
from vfensemble.tuning.twins import FIXED_BODY_DIR, fixed_body_set, make_twin, pixel_cm, sustains
from vfensemble.waveform import read_waveform

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
import body_vs_fixed  # noqa: E402


def test_shipped_fixed_body_twins_are_the_sustaining_subjects_and_regenerate():
    ids = subject_ids()
    ok, _ = sustains([fixed_body_set(s) for s in ids])
    shipped = sorted(p.stem for p in FIXED_BODY_DIR.glob("*.csv"))
    assert shipped == sorted(s for s, o in zip(ids, ok, strict=True) if o)
    assert shipped  # the comparison needs some
    side = json.loads((FIXED_BODY_DIR / "H1.json").read_text())
    assert side["synthetic"] is True and side["simulation"]["body"] == "fixed"
    wf = read_waveform(FIXED_BODY_DIR / "H1.csv")
    again = make_twin(fixed_body_set("H1"), side["seed"])
    assert np.allclose(again.data, wf.data, atol=1e-9)


def test_fixed_body_generating_set_is_at_the_noise_floor_and_the_moving_one_is_not():
    wf = read_waveform(FIXED_BODY_DIR / "H1.csv")
    obj = Objective(wf, FINE, Tolerances(), Tracker())
    fixed, moving = (obj(Ensemble.from_sets([ps])) for ps in (fixed_body_set("H1"),
                                                                subject("H1")))
    # The generating set (body fixed) meets the tolerances, its time-domain error is the
    # 1 px camera noise; the same set with the body moving (the thesis' H1) does not.
    assert fixed.within(Tolerances()).tolist() == [True]
    assert moving.within(Tolerances()).tolist() == [False]
    assert 0.8 * pixel_cm() < fixed.time_rms_cm[0] < 1.5 * pixel_cm()
    assert fixed.objective[0] < moving.objective[0]
    # The benchmark's "J truth" column is this number.
    assert body_vs_fixed.truth_j("fixed_twin", "H1") == pytest.approx(fixed.objective[0])


def test_benchmark_record_and_summary_on_a_tiny_budget(tmp_path):
    rec = body_vs_fixed.run_one("fixed_twin", "H1", 24, 0, tmp_path)
    assert {"waveform", "kind", "budget", "seed", "moving", "fixed"} <= set(rec)
    for body in ("moving", "fixed"):
        assert np.isfinite(rec[body]["J"]) and rec[body]["J"] > 0
        assert set(body_vs_fixed.ERRORS) <= set(rec[body])

    def fake(seed, jm, jf):
        errs = dict.fromkeys(body_vs_fixed.ERRORS, -0.5)
        return {"waveform": "H1", "kind": "fixed_twin", "budget": 24, "seed": seed,
                "moving": {"J": jm, **errs}, "fixed": {"J": jf, **errs}}

    (row,) = body_vs_fixed.summary([fake(0, 1.0, 2.0), fake(1, 5.0, 3.0), fake(2, 2.0, 4.0)])
    assert row["seeds"] == [0, 1, 2] and row["moving_lower"] == 2
    assert row["moving"]["f_err_hz"] == [0.5] * 3  # |f~|
    line = body_vs_fixed.table([fake(0, 1.0, 2.0), fake(1, 5.0, 3.0), fake(2, 2.0, 4.0)])
    assert "| H1 (fixed twin) | 24 | 3 | - | 2 [1, 5] | 3 [2, 4] | 2/3 |" in line
    tot = body_vs_fixed.totals([fake(0, 1.0, 2.0), fake(1, 5.0, 3.0), fake(2, 2.0, 4.0)])
    # 2 of 3 lower: sign test p = 1; ratios 0.5, 1.67, 0.5.
    assert "| fixed twins | 24 | 3 | 2 | 1 | 0.5 |" in tot
    line = body_vs_fixed.table([fake(0, 1.0, 2.0)], {("fixed_twin", "H1"): 0.4567})
    assert "| H1 (fixed twin) | 24 | 1 | 0.457 | 1 | 2 | 1/1 |" in line


def test_benchmark_runs_the_honest_waveforms_first():
    names = {"twin": ["H1"], "fixed_twin": ["H1"], "clip": ["clip0"]}
    js = body_vs_fixed.jobs([1000, 4000], [0, 1], names)
    assert len(js) == 3 * 2 * 2 and len(set(js)) == len(js)
    kinds = [j[0] for j in js]
    assert kinds == ["fixed_twin", "clip"] * 4 + ["twin"] * 4
