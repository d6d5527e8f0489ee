"""The plane classifier: regularized QDA on (log Q_lr, log Q_ap), thesis section 5.3."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from vfensemble.errors import VfError
from vfensemble.model.ensemble import Ensemble
from vfensemble.model.params import apply_q, nominal, read_subjects, subject
from vfensemble.plane.classify import (
    ClassifierError,
    PlaneClassifier,
    classify,
    default_classifier,
    read_points_csv,
    subject_points,
)


@pytest.fixture(scope="module")
def clf() -> PlaneClassifier:
    return default_classifier()


def test_default_training_set_is_the_14_subjects(clf):
    assert clf.classes == ("healthy", "nodule", "polyp", "paralysis")
    assert len(clf.train_labels) == 14
    assert clf.train_names[:4] == ("H1", "H2", "H3", "H4")
    q_lr, q_ap, labels, names = subject_points()
    np.testing.assert_allclose(clf.train_q_lr, q_lr, rtol=1e-12)
    # Table 5.1: U4 Q_lr 1.667, N2 Q_ap 1.849.
    assert q_lr[names.index("U4")] == pytest.approx(1.667, abs=1.5e-3)
    assert q_ap[names.index("N2")] == pytest.approx(1.849, abs=1.5e-3)
    assert labels.count("nodule") == 4 and labels.count("polyp") == 2


def test_thesis_layout_of_the_plane(clf):
    # docs/model.md §5: healthy near (1, 1); paralysis right of it (large l/r, normal
    # a/p); nodules above it (large a/p, little l/r); polyps above Q_lr = Q_ap's healthy
    # corner and right of the nodules.
    pts = {(1.0, 1.0): "healthy", (1.4, 1.02): "paralysis", (1.6, 1.05): "paralysis",
           (1.05, 1.8): "nodule", (1.02, 1.4): "nodule", (1.25, 1.7): "polyp"}
    q = np.array(list(pts))
    pred = clf.predict(q[:, 0], q[:, 1])
    assert list(pred.labels) == list(pts.values())
    # Along Q_ap at Q_lr = 1.05 the nodule region is entered from healthy, not from polyp.
    col = clf.predict(np.full(50, 1.05), np.linspace(1.0, 2.0, 50))
    first_other = col.labels[np.argmax(col.labels != "healthy")]
    assert col.labels[0] == "healthy" and first_other == "nodule"


def test_resubstitution_and_leave_one_out(clf):
    pred = clf.predict(clf.train_q_lr, clf.train_q_ap)
    wrong = [n for n, p, t in zip(clf.train_names, pred.labels, clf.train_labels,
                                  strict=True) if p != t]
    # N1 (Q_lr 1.133, Q_ap 1.233) lies among the healthy subjects (H3: 1.111, 1.207).
    assert wrong == ["N1"]
    loo = clf.leave_one_out()
    assert loo.accuracy == pytest.approx(10 / 14)
    wrong = {n: p for n, p, t in zip(loo.names, loo.predicted, loo.truth, strict=True)
             if p != t}
    assert wrong == {"P1": "nodule", "N1": "healthy", "N2": "polyp", "U1": "healthy"}
    assert np.all((loo.confidence > 0.25) & (loo.confidence <= 1.0))


def test_leave_one_out_matches_refitting_by_hand(clf):
    # P2 left out leaves P1 the only polyp: the class takes the pooled covariance.
    keep = np.array(clf.train_names) != "P2"
    by_hand = PlaneClassifier.fit(clf.train_q_lr[keep], clf.train_q_ap[keep],
                                  clf.train_labels[keep])
    i = clf.train_names.index("P2")
    p = by_hand.predict(clf.train_q_lr[i:i + 1], clf.train_q_ap[i:i + 1])
    loo = clf.leave_one_out()
    assert loo.predicted[i] == p.labels[0]
    assert loo.confidence[i] == pytest.approx(p.confidence[0])


def test_probabilities_vectorized_and_normalized(clf):
    rng = np.random.default_rng(7)
    q = 1.0 + rng.random((2, 100_000))
    pred = clf.predict(q[0], q[1])
    assert pred.probabilities.shape == (100_000, 4)
    np.testing.assert_allclose(pred.probabilities.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(pred.index, np.argmax(pred.probabilities, axis=1))
    np.testing.assert_allclose(pred.confidence, pred.probabilities.max(axis=1))
    assert np.all(pred.margin >= 0) and np.all(pred.confidence >= 0.25)
    # Point by point equals the batch.
    for j in (0, 17, 99_999):
        pj = clf.predict_proba(q[0, j], q[1, j])
        np.testing.assert_allclose(pj, pred.probabilities[j], rtol=1e-12)


def test_grid_regions_and_boundaries(clf):
    g = clf.grid((1.0, 1.8), (1.0, 2.0), (80, 60))
    assert g.index.shape == (80, 60) and g.probabilities.shape == (80, 60, 4)
    assert g.q_lr[0] == pytest.approx(1.0 + 0.8 / 120) and g.q_ap[-1] < 2.0
    # Every class owns a region of this window.
    assert set(np.unique(g.index)) == {0, 1, 2, 3}
    # The margin is small wherever the label changes between neighbouring cells.
    change = g.index[:, 1:] != g.index[:, :-1]
    border = np.minimum(g.margin[:, 1:], g.margin[:, :-1])[change]
    assert border.size > 0 and border.max() < 0.6 * np.median(g.margin)
    same = clf.predict(g.q_lr[None, :], g.q_ap[:, None])
    np.testing.assert_array_equal(same.index, g.index)


def test_equal_gaussians_split_at_the_midpoint():
    # Two mirror-image classes in log space: the boundary passes through the midpoint.
    rng = np.random.default_rng(3)
    z = rng.normal(0.0, 0.02, (40, 2))
    a = np.exp(np.c_[0.1 + z[:, 0], 0.3 + z[:, 1]])
    b = np.exp(np.c_[0.3 - z[:, 0], 0.3 - z[:, 1]])
    clf = PlaneClassifier.fit(np.r_[a[:, 0], b[:, 0]], np.r_[a[:, 1], b[:, 1]],
                              ["a"] * 40 + ["b"] * 40, alpha=0.0)
    p = clf.predict_proba(np.exp(0.2), np.exp(0.3))
    assert p == pytest.approx([0.5, 0.5], abs=1e-9)
    assert clf.predict(np.exp(0.15), np.exp(0.3)).labels == "a"


def test_refit_with_labeled_sets_and_points(clf, tmp_path):
    # A new class far from the others takes its own region after refitting.
    csv = tmp_path / "extra.csv"
    pd.DataFrame({"Q_lr": [1.70, 1.75, 1.72], "Q_ap": [1.90, 1.85, 1.95],
                  "label": ["other"] * 3, "name": ["x1", "x2", "x3"]}).to_csv(csv, index=False)
    pts = read_points_csv(csv, require_label=True)
    new = default_classifier(extra_sets=[(apply_q(nominal(), q_right=1.3), "paralysis")],
                             extra_points=pts)
    assert new.classes == ("healthy", "nodule", "polyp", "paralysis", "other")
    assert len(new.train_labels) == 18 and new.train_names[-1] == "x3"
    assert new.predict(1.72, 1.9).labels == "other"
    assert clf.predict(1.72, 1.9).labels == "polyp"
    again = clf.refit(pts["Q_lr"], pts["Q_ap"], pts["label"])
    assert again.classes[-1] == "other" and len(again.train_labels) == 17


def test_classify_sets_and_ensembles(clf):
    p = classify(subject("U4"), clf)
    assert p.labels[0] == "paralysis" and p.confidence[0] > 0.9
    ens = Ensemble.from_factors(read_subjects())
    pe = classify(ens, clf)
    assert pe.labels.shape == (14,)
    np.testing.assert_array_equal(pe.labels, clf.predict(clf.train_q_lr, clf.train_q_ap).labels)


def test_bad_points_and_training_data(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("Q_lr,Q_ap\n1.1,1.2\n0.5,1.0\n")
    with pytest.raises(ClassifierError, match=r"bad.csv: row 3 column 'Q_lr' = .*0.5"):
        read_points_csv(bad)
    bad.write_text("Q_lr,Q_ap\n1.1,abc\n")
    with pytest.raises(ClassifierError, match="row 2 column 'Q_ap'"):
        read_points_csv(bad)
    bad.write_text("Q_lr,Q_ap\n1.1,1.2\n")
    with pytest.raises(ClassifierError, match="missing column 'label'"):
        read_points_csv(bad, require_label=True)
    with pytest.raises(ClassifierError, match="no such file"):
        read_points_csv(tmp_path / "none.csv")
    with pytest.raises(ClassifierError, match="at least 2 classes"):
        PlaneClassifier.fit([1.1, 1.2], [1.0, 1.1], ["a", "a"])
    with pytest.raises(ClassifierError, match="3 labels for 2 points"):
        PlaneClassifier.fit([1.1, 1.2], [1.0, 1.1], ["a", "b", "c"])
    with pytest.raises(VfError, match=r"Q_ap\[1\] = .*nan"):
        default_classifier().predict([1.1, 1.2], [1.0, np.nan])


def test_training_span(clf):
    span = clf.span()
    assert span.contains(clf.train_q_lr, clf.train_q_ap).all()
    # The symmetric corner and points with less asymmetry than a subject in one direction.
    assert span.contains([1.0, 1.25, 1.0], [1.0, 1.0, 1.8]).all()
    assert span.q_lr_range == (1.0, pytest.approx(1.667, abs=1e-3))
    assert span.q_ap_range == (1.0, pytest.approx(1.849, abs=1e-3))
    assert span.outside_note(1.1, 1.2) is None
    assert "Q_ap 3.000 is beyond the 1.000-1.849" in span.outside_note(1.0, 3.0)
    assert "convex hull" in span.outside_note(1.6, 1.8)
    # Vectorized over any shape.
    g = span.contains(np.full((3, 4), 1.1), np.linspace(1.0, 3.0, 12).reshape(3, 4))
    assert g.shape == (3, 4) and g[0, 0] and not g[-1, -1]
