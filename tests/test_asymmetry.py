"""Asymmetry factors (docs/model.md, eqs. 5.11-5.14) against thesis Table 5.1."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from vfensemble.errors import ParameterError
from vfensemble.model.ensemble import Ensemble
from vfensemble.model.params import (
    DATASETS,
    apply_q,
    nominal,
    preset,
    read_subjects,
    subject,
    subject_ids,
)
from vfensemble.plane.asymmetry import (
    FACTOR_NAMES,
    ap_factor,
    asymmetry_factors,
    factor_rows,
    factors_from_arrays,
    lr_factor,
)

TABLE = pd.read_csv(DATASETS / "wei2012" / "table_5_1.csv").set_index("subject")
TOL = 0.0015  # Table 5.1 prints three decimals; Appendix A factors are rounded too.

# Entries where the printed Table 5.1 disagrees with the printed Appendix A by more than
# TOL (vfensemble/data/wei2012/README.md, errata). For these the test checks the value Appendix A
# implies, written out from the table's factors, and that the disagreement is real.
#   H4 Qm_ap: left masses 0.637, 0.569, 0.676 -> 0.676/0.569 = 1.1880 (right: 0.637/0.549 =
#     1.1603); Table 5.1 prints 1.190 (difference 0.0020).
#   U3 Qm_lr: right masses 0.87+0.87+0.88 over left 3*0.7 = 1.2476, printed 1.241 (0.0066).
#   U3 Qm_ap: 0.88/0.87 = 1.0115, printed 1.015 (0.0035).
#   U3 Qk_ap: 1.54/1.47 = 1.0476, printed 1.050 (0.0024).
#   Q_lr, Q_ap of those subjects are the maxima above and inherit the difference.
# H2 Qk_ap (printed 1.135, Appendix A gives 1.1342) disagrees by 0.0008 < TOL: no exception.
EXCEPTIONS = {
    ("H4", "Qm_ap"): 0.676 / 0.569,
    ("H4", "Q_ap"): 0.676 / 0.569,
    ("U3", "Qm_lr"): (0.87 + 0.87 + 0.88) / (3 * 0.7),
    ("U3", "Q_lr"): (0.87 + 0.87 + 0.88) / (3 * 0.7),
    ("U3", "Qm_ap"): 0.88 / 0.87,
    ("U3", "Qk_ap"): 1.54 / 1.47,
    ("U3", "Q_ap"): 1.54 / 1.47,
}


@pytest.fixture(scope="module")
def computed() -> dict[str, dict[str, float]]:
    return {s: {k: float(v) for k, v in asymmetry_factors(subject(s)).items()}
            for s in subject_ids()}


def test_every_subject_reproduces_table_5_1(computed):
    assert sorted(computed) == sorted(TABLE.index)
    checked = 0
    for s, row in computed.items():
        for col in FACTOR_NAMES:
            printed = TABLE.at[s, col]
            if (s, col) in EXCEPTIONS:
                continue
            assert abs(row[col] - printed) <= TOL, (s, col, row[col], printed)
            checked += 1
    assert checked == 14 * 6 - len(EXCEPTIONS)


@pytest.mark.parametrize(("key", "implied"), sorted(EXCEPTIONS.items()))
def test_table_disagreements_follow_appendix_a(computed, key, implied):
    s, col = key
    assert computed[s][col] == pytest.approx(implied, rel=1e-12)
    # The exception is needed: the printed entry really is outside the tolerance.
    assert abs(computed[s][col] - TABLE.at[s, col]) > TOL


def test_h2_qk_ap_is_within_tolerance_of_both_tables(computed):
    # Errata (data/wei2012/README.md): Table A gives 1.134, Table 5.1 prints 1.135: both within TOL.
    assert computed["H2"]["Qk_ap"] == pytest.approx(1.134, abs=5e-4)
    assert abs(computed["H2"]["Qk_ap"] - 1.135) <= TOL


def test_p2_as_printed_mass_gives_1_430():
    # The errata's evidence: Table A.2 prints m_R_3 = 1.888, which gives Qm_lr 1.430, not
    # Table 5.1's 1.233 (reproduced above with the corrected 1.188).
    printed = asymmetry_factors(subject("P2", errata=False))
    assert float(printed["Qm_lr"]) == pytest.approx(1.430, abs=5e-4)
    assert abs(float(printed["Qm_lr"]) - TABLE.at["P2", "Qm_lr"]) > 0.1


def test_ensemble_is_vectorized_and_equal_to_per_set(computed):
    ens = Ensemble.from_factors(read_subjects())
    q = asymmetry_factors(ens)
    for col in FACTOR_NAMES:
        assert q[col].shape == (14,)
        np.testing.assert_array_equal(q[col], [computed[s][col] for s in ens.names])
    # Raw arrays (N, 2, 2, n) give the same; so does any extra leading axis.
    q2 = factors_from_arrays(ens["m"], ens["k"])
    np.testing.assert_array_equal(q2["Q_ap"], q["Q_ap"])
    q3 = factors_from_arrays(ens["m"].reshape(2, 7, 2, 2, 3), ens["k"].reshape(2, 7, 2, 2, 3))
    np.testing.assert_array_equal(q3["Q_lr"].ravel(), q["Q_lr"])


def test_nominal_is_symmetric_and_q_scaling_is_left_right():
    q = asymmetry_factors(nominal())
    assert all(float(q[k]) == pytest.approx(1.0, abs=1e-15) for k in FACTOR_NAMES)
    # eq. 2.18: right masses / Q, stiffnesses × Q -> Qm_lr = Qk_lr = Q, ap untouched.
    q = asymmetry_factors(apply_q(nominal(), q_right=1.25))
    assert float(q["Qm_lr"]) == pytest.approx(1.25)
    assert float(q["Qk_lr"]) == pytest.approx(1.25)
    assert float(q["Q_ap"]) == pytest.approx(1.0)


def test_definitions_on_hand_made_arrays():
    m = np.ones((2, 2, 4))
    m[1, 0] = [1.0, 2.0, 1.0, 1.0]  # right lower: max/min 2, sum 5 vs left lower 4
    m[0, 1] = [1.0, 1.0, 1.0, 1.5]  # left upper: max/min 1.5
    # Per fold sums: left 4 + 4.5 = 8.5, right 5 + 4 = 9 -> Qm_lr = 9/8.5.
    assert float(lr_factor(m)) == pytest.approx(9.0 / 8.5)
    assert float(ap_factor(m)) == pytest.approx(2.0)
    # Symmetric in the folds: swapping left and right changes nothing.
    assert float(lr_factor(m[::-1])) == pytest.approx(9.0 / 8.5)
    # n = 1 (two-mass model): anterior/posterior factor is 1 by definition.
    two = preset("two-mass", q=0.8)
    q = asymmetry_factors(two)
    assert float(q["Q_ap"]) == 1.0
    assert float(q["Q_lr"]) == pytest.approx(1.25)


def test_factor_rows_for_sets_and_ensembles():
    rows = factor_rows([subject("H1"), subject("U4")])
    assert [r["name"] for r in rows] == ["H1", "U4"]
    assert rows[1]["Qk_lr"] == pytest.approx(1.667, abs=TOL)
    rows_e = factor_rows(Ensemble.from_factors(read_subjects().loc[["H1", "U4"]]))
    assert rows_e == rows


def test_bad_input_names_field_and_value():
    m = np.ones((3, 2, 2, 3))
    m[1, 0, 1, 2] = -0.1
    with pytest.raises(ParameterError, match=r"m\[1, 0, 1, 2\] = .*-0.1"):
        factors_from_arrays(m, np.ones_like(m))
    with pytest.raises(ParameterError, match=r"shape \(\.\.\., 2, 2, n\)"):
        factors_from_arrays(np.ones((3, 2, 3)), np.ones((3, 2, 3)))
    with pytest.raises(ParameterError, match="expected a ParameterSet"):
        asymmetry_factors(42)


def test_random_ensemble_matches_the_definitions_literally():
    # eqs. 5.11-5.13 written with numpy reductions, against the loop-based implementation.
    rng = np.random.default_rng(11)
    m = rng.uniform(0.5, 2.0, (500, 2, 2, 5))
    k = rng.uniform(0.5, 2.0, (500, 2, 2, 5))
    q = factors_from_arrays(m, k)
    for x, lr, ap in ((m, "Qm_lr", "Qm_ap"), (k, "Qk_lr", "Qk_ap")):
        sums = x.sum(axis=(-2, -1))
        np.testing.assert_allclose(q[lr], sums.max(-1) / sums.min(-1), rtol=1e-14)
        np.testing.assert_array_equal(q[ap], (x.max(-1) / x.min(-1)).max(axis=(-2, -1)))
    np.testing.assert_array_equal(q["Q_lr"], np.maximum(q["Qm_lr"], q["Qk_lr"]))
    np.testing.assert_array_equal(q["Q_ap"], np.maximum(q["Qm_ap"], q["Qk_ap"]))
    assert np.all(q["Q_lr"] >= 1.0) and np.all(q["Q_ap"] >= 1.0)


def test_fold_sides_say_which_fold_carries_the_asymmetry():
    from vfensemble.model.params import subject
    from vfensemble.plane.asymmetry import fold_sides

    # U4: the right fold's stiffness is 0.6 of the left's at (almost) equal mass; P1: the
    # right fold is the heavier (ventral cover mass 1.5 ×). Q_lr is 1.667 and 1.167 either
    # way round; the signed ratios tell the side.
    u4 = fold_sides(subject("U4").m, subject("U4").k)
    assert float(u4["k_right_over_left"]) == pytest.approx(0.6, rel=1e-9)
    assert float(u4["m_right_over_left"]) == pytest.approx(1.0, abs=0.01)
    p1 = fold_sides(subject("P1").m, subject("P1").k)
    assert float(p1["m_right_over_left"]) == pytest.approx(7 / 6, rel=1e-9)
    mirrored = fold_sides(subject("P1").m[::-1], subject("P1").k[::-1])
    assert float(mirrored["m_right_over_left"]) == pytest.approx(6 / 7, rel=1e-9)
