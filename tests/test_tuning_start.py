"""The data-driven start (tuning/start.py): rest positions, scalings, ζ_closed and Ps from
the waveform alone, checked against the twins' generating sets (which the start never
reads)."""

from __future__ import annotations

import numpy as np
import pytest

from vfensemble.model.ensemble import Ensemble
from vfensemble.model.params import nominal, subject, subject_ids
from vfensemble.tuning.objective import (
    FINE,
    SETTLED,
    Objective,
    Tolerances,
    Tracker,
    pixel_cm_of,
)
from vfensemble.tuning.space import WIDE_DIMENSIONS
from vfensemble.tuning.start import (
    C_FACTORS,
    ITERATIONS,
    PS_FACTORS,
    ZETA_CLOSED_FACTORS,
    data_driven_start,
    edge_stats,
)
from vfensemble.tuning.tune import tune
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
    return wf, data_driven_start(wf, nominal(), Tracker(), lengths=SETTLED)


def test_p1_rest_positions_from_the_waveform_are_near_the_generating_set(p1_start):
    _, st = p1_start
    true_d = subject("P1").d
    err = np.abs(st.best.d - true_d).max()
    nominal_err = np.abs(nominal().d - true_d).max()
    # The start shifts both layers together, so the layer difference of P1 (up to
    # 0.016 cm) stays; nominal is 0.053 cm off.
    assert err < 0.02 and err < 0.5 * nominal_err


def test_p1_start_meets_the_tolerances_and_the_generating_set_is_at_the_noise_floor(p1_start):
    """The start meets the thesis tolerances. The generating set's J is within 1.5 × the
    1-pixel noise floor on both windows (measured 0.64 with 20 ms of onset dropped, 0.62
    with 60 ms, floor 0.49; 2.59 on the first window while the objective aligned by the
    thesis' first correlation peak) and far below the start's."""
    wf, st = p1_start
    assert st.reached and st.row["sustained"]
    truth = Ensemble.from_sets([subject("P1")])
    fine = Objective(wf, FINE, Tolerances(), Tracker())
    settled = Objective(wf, SETTLED, Tolerances(), Tracker())
    floor = settled.noise_floor(pixel_cm_of(wf))
    j_fine = float(fine(truth).objective[0])
    j_settled = float(settled(truth).objective[0])
    assert max(j_fine, j_settled) <= 1.5 * floor
    assert j_settled + floor < st.row["objective"]


def test_tune_with_data_start_runs_the_start_then_the_search_within_budget():
    wf = read_waveform(SYNTHETIC_DIR / "H1.csv")
    start = len(ZETA_CLOSED_FACTORS) * len(PS_FACTORS) * len(C_FACTORS) * (ITERATIONS + 1)
    res = tune(wf, nominal(), method="global", budget=start + 48, seed=3, data_start=True)
    rep = res.report
    assert [s["name"] for s in rep["stages"]] == ["start", "global"]
    assert rep["stages"][1]["members"] >= 16  # the search ran
    assert rep["final"]["n_fft"] == SETTLED.n_fft and res.final_objective.lengths == SETTLED
    assert rep["members_evaluated"] <= start + 48
    # The search's set replaces the start's only when no worse.
    assert rep["final"]["objective"] <= rep["stages"][0]["objective"] + 1e-9


def test_cli_data_start_writes_the_start_stage_and_refuses_method_thesis(tmp_path):
    import json

    from typer.testing import CliRunner

    from vfensemble.cli import app

    h1 = str(SYNTHETIC_DIR / "H1.csv")
    res = CliRunner().invoke(app, ["tune", h1, "--method", "global", "--data-start",
                                   "--budget", "129", "--no-region", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "report.json").read_text())
    assert [s["name"] for s in rep["stages"]] == ["start", "global"]
    assert rep["members_evaluated"] == sum(s["members"] for s in rep["stages"]) <= 129
    bad = CliRunner().invoke(app, ["tune", h1, "--method", "thesis", "--data-start",
                                   "--out", str(tmp_path / "x")])
    assert bad.exit_code != 0 and "--data-start" in bad.output


def test_from_some_start_candidate_the_search_reaches_every_appendix_a_collision_stiffness():
    # The global search moves c within its WIDE_DIMENSIONS factors of the start; with the
    # start's candidates ×1 and ×1/3 of nominal, every Appendix A set's c (1/6 to 1 of
    # nominal) is inside for at least one candidate.
    lo, hi = next((a, b) for f, _, a, b in WIDE_DIMENSIONS if f == "c")
    for sid in subject_ids():
        ratio = np.unique(subject(sid).c / nominal().c)
        assert any(all(lo * f <= r <= hi * f for r in ratio) for f in C_FACTORS), sid
