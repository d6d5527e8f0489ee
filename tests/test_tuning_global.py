"""Global search: the hand-over from the thesis stages, the search
space, determinism, restarts and the portfolio of starts.

Measured, not asserted (docs/tuning.md): the tuned Q_lr of the polyp and paralysis twins
is not within 0.05 of the generating sets' for every seed; that question stays open.
"""

from __future__ import annotations

import numpy as np
import pytest

from vfensemble.model.params import nominal
from vfensemble.tuning.objective import Tracker
from vfensemble.tuning.space import reflect, space
from vfensemble.tuning.spec import FitSpec, SearchSpec
from vfensemble.tuning.tune import tune
from vfensemble.tuning.twins import SYNTHETIC_DIR
from vfensemble.waveform import read_waveform


@pytest.fixture(scope="module")
def u1_tuned():
    wf = read_waveform(SYNTHETIC_DIR / "U1.csv")
    return tune(wf, nominal(), method="both", budget=2200, seed=1)


def test_u1_twin_thesis_stages_hand_over_to_the_global_search(u1_tuned):
    names = [s["name"] for s in u1_tuned.report["stages"]]
    # The thesis' sigma iterations cannot fit U1's per-segment amplitudes: handed over.
    assert names == ["coarse", "fine", "global"]
    assert any("hand over" in a for a in u1_tuned.report["stages"][1]["actions"])
    assert u1_tuned.report["members_evaluated"] <= 2200
    g = u1_tuned.report["stages"][2]
    assert g["objective"] < u1_tuned.report["stages"][1]["objective"]
    unc = u1_tuned.report["uncertainty"]
    assert unc["members"] >= 1
    assert unc["Q_lr"]["min"] <= u1_tuned.report["Q_lr"] <= unc["Q_lr"]["max"]


def test_space_centre_is_the_base_set_and_bounds_hold():
    base = nominal()
    sp = space(base)
    assert sp.dim == 6 + 6 + 8 + 6 + 6 + 6 + 1
    ens = sp.ensemble(np.array([np.full(sp.dim, 0.5), np.ones(sp.dim)]))
    assert np.allclose(ens.values[0], base.to_vector())
    assert np.allclose(ens["m"][1], 2.0 * base.m)
    assert np.allclose(ens["d"][1], base.d + 0.02)
    assert np.allclose(reflect(np.array([-0.2, 1.3, 0.4, 2.5])), [0.2, 0.7, 0.4, 0.5])
    # Bounds that would not centre the base are refused.
    with pytest.raises(ValueError, match="do not centre the base"):
        space(base, (("c", "log", 0.125, 3.0),))


def test_global_search_is_deterministic_for_a_seed():
    from vfensemble.tuning.global_search import global_search
    from vfensemble.tuning.objective import COARSE

    wf = read_waveform(SYNTHETIC_DIR / "H1.csv")
    runs = [global_search(wf, nominal(), Tracker(), FitSpec(COARSE), budget=49, seed=7)
            for _ in range(2)]
    assert np.array_equal(runs[0].best.to_vector(), runs[1].best.to_vector())
    assert runs[0].members == 49
    assert runs[0].row["objective"] <= runs[0].objective.archive()[1][0]


def test_stalled_runs_restart_with_a_doubled_population_within_the_budget():
    from vfensemble.tuning.global_search import global_search
    from vfensemble.tuning.objective import COARSE

    wf = read_waveform(SYNTHETIC_DIR / "H1.csv")
    # No local phase, so the whole budget is CMA-ES's; with a one-generation stall rule the
    # first run stalls long before 600 members (its best would have to improve in every
    # generation otherwise), whatever the floating-point path of this machine.
    res = global_search(wf, nominal(), Tracker(), FitSpec(COARSE),
                        SearchSpec(stall_generations=1, polish_fraction=0.0), budget=600,
                        seed=7)
    runs = [r for r in res.records if r["kind"] == "cma"]
    assert res.members <= 600
    pops = [r["population"] for r in runs]
    # Every run but the last stalled (or stopped by its own criteria) and was followed by
    # one with twice the population; the last ended because what was left could not hold
    # another.
    assert len(runs) >= 2
    assert pops == [16 * 2**i for i in range(len(runs))]
    assert all("member budget" not in r["reason"] for r in runs[:-1])
    assert sum(r["members"] for r in runs) + 1 == res.members
    # Each restart starts from the best so far: the best J never rises over the runs.
    js = [r["best_objective"] for r in runs]
    assert all(b <= a for a, b in zip(js, js[1:], strict=False))
    assert res.row["objective"] == min(res.objective.archive()[1])


def test_wide_space_holds_d_per_layer_and_damping_and_points_read_back():
    from vfensemble.tuning.space import WIDE_DIMENSIONS, point_of

    base = nominal()
    sp = space(base, WIDE_DIMENSIONS)
    assert sp.dim == 6 + 6 + 8 + 6 + 6 + 12 + 1 + 2
    ens = sp.ensemble(np.ones((1, sp.dim)))
    assert np.allclose(ens["d"][0], base.d + 0.06)
    assert np.allclose(ens["zeta_closed"][0], 2.5 * base.zeta_closed)
    x = np.random.default_rng(0).uniform(0, 1, sp.dim)
    assert np.allclose(point_of(sp, sp.ensemble(x[None]).member(0)), x)


def test_portfolio_keeps_the_start_with_the_lowest_objective_within_the_budget():
    wf = read_waveform(SYNTHETIC_DIR / "H1.csv")
    seen: list[float] = []
    res = tune(wf, nominal(), method="global", budget=240, seed=4, starts=3,
               on_improve=lambda ps, row, stage: seen.append(row["objective"]))
    rep = res.report
    assert rep["members_evaluated"] <= 240
    g = rep["stages"][-1]
    starts = [r for r in res.stages[-1].records if r["kind"] == "start"]
    assert len(starts) == 3 and sum(r["kept"] for r in starts) == 1
    js = [r["objective"] for r in starts]
    kept = next(i for i, r in enumerate(starts) if r["kept"])
    assert js[kept] == min(js)
    # The starts are judged on the set simulated itself: the final report's J.
    assert js[kept] == pytest.approx(rep["final"]["objective"], rel=1e-3)
    assert rep["members_evaluated"] == g["members"]
    # What the tune hands on (params.toml in the CLI) only ever gets better, whichever
    # start is running.
    assert all(b < a for a, b in zip(seen, seen[1:], strict=False))
    assert seen[-1] <= g["objective"] + 1e-12
