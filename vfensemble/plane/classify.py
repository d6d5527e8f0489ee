"""The classifier of the asymmetry plane (docs/model.md §5, thesis section 5.3).

Points are (Q_lr, Q_ap) of eqs. 5.11-5.14. The default training set is the 14 thesis
subjects (Appendix A, errata applied) labeled by subjects.csv's `group`: healthy, nodule,
polyp, paralysis; a user may add labeled parameter sets or points and refit. Method:
regularized quadratic discriminant analysis on (log Q_lr, log Q_ap) with equal priors; a
point outside the region the training points span (`PlaneClassifier.span()`) is reported as
extrapolated. Why this method, its leave-one-out accuracy and the [choice] of the span:
docs/analysis.md, "The plane classifier".
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import VfError
from .asymmetry import asymmetry_factors

#: Class order used whenever these labels occur (stable colours and indices in maps).
CANONICAL_CLASSES = ("healthy", "nodule", "polyp", "paralysis")
# Okabe-Ito, colour-blind friendly: one colour per class in every figure and recording.
CLASS_COLORS = {"healthy": (0, 158, 115), "nodule": (230, 159, 0), "polyp": (204, 121, 167),
                "paralysis": (0, 114, 178)}
EXTRA_CLASS_COLORS = ((86, 180, 233), (213, 94, 0), (240, 228, 66), (120, 120, 120))
DEFAULT_ALPHA = 0.5
DEFAULT_RIDGE = 1e-4  # (0.01 in log Q)²


class ClassifierError(VfError, ValueError):
    """Training points, labels or a points CSV that cannot be used."""


@dataclass(frozen=True)
class Prediction:
    """Per point: label, its class index, confidence (largest posterior) and the margin
    log p_top - log p_second (0 on a region boundary); probabilities (N, K)."""

    labels: np.ndarray
    index: np.ndarray
    confidence: np.ndarray
    margin: np.ndarray
    probabilities: np.ndarray
    classes: tuple[str, ...]


@dataclass(frozen=True)
class PlaneGrid:
    """Classifier evaluated on a regular grid of the plane (cell centres, linear in Q).

    `index[i, j]` is the class index at (q_ap[i], q_lr[j]); `probabilities` (ny, nx, K);
    `margin` (ny, nx) is 0 on region boundaries (contour it at 0 to draw them)."""

    q_lr: np.ndarray
    q_ap: np.ndarray
    index: np.ndarray
    probabilities: np.ndarray
    confidence: np.ndarray
    margin: np.ndarray
    classes: tuple[str, ...]


@dataclass(frozen=True)
class TrainingSpan:
    """The region the training points span on the plane (docs/analysis.md, "The plane
    classifier"): `hull`, the vertices (Q_lr, Q_ap) of the convex hull of the points and
    their projections on the edges Q = 1 (and (1, 1)), counter-clockwise, and the ranges
    it covers in Q_lr, Q_ap."""

    hull: np.ndarray
    q_lr_range: tuple[float, float]
    q_ap_range: tuple[float, float]

    def contains(self, q_lr: Any, q_ap: Any) -> np.ndarray:
        """True where (q_lr, q_ap) lies in the hull (on its edge included)."""
        x, y = np.broadcast_arrays(np.asarray(q_lr, float), np.asarray(q_ap, float))
        v = self.hull
        e = np.roll(v, -1, axis=0) - v
        # Left of (or on) every counter-clockwise edge, with a relative tolerance of 1e-9.
        cross = (e[:, 0] * (y[..., None] - v[:, 1]) - e[:, 1] * (x[..., None] - v[:, 0]))
        return np.all(cross >= -1e-9 * np.hypot(e[:, 0], e[:, 1]), axis=-1)

    def outside_note(self, q_lr: float, q_ap: float) -> str | None:
        """None inside the span; else which way the point leaves it, in words."""
        if bool(self.contains(q_lr, q_ap)):
            return None
        out = [f"{name} {q:.3f} is beyond the {lo:.3f}-{hi:.3f} the training points reach"
               for name, q, (lo, hi) in (("Q_lr", q_lr, self.q_lr_range),
                                         ("Q_ap", q_ap, self.q_ap_range))
               if not lo <= q <= hi]
        where = "; ".join(out) if out else (
            f"({q_lr:.3f}, {q_ap:.3f}) is outside the convex hull of the training points")
        return (f"extrapolated: {where}, so the label comes from the Gaussian tails and its "
                f"confidence means nothing")


@dataclass(frozen=True)
class LeaveOneOut:
    """Leave-one-out result: each training point predicted by a classifier fitted to the
    others (same alpha, ridge, priors)."""

    accuracy: float
    predicted: np.ndarray
    confidence: np.ndarray
    truth: np.ndarray
    names: tuple[str, ...]


@dataclass(frozen=True)
class PlaneClassifier:
    """Regularized QDA on (log Q_lr, log Q_ap); build with `PlaneClassifier.fit`.

    The method, and why: docs/analysis.md, "The plane classifier"; `default_classifier()`
    is the one fitted to the thesis subjects. Points are (Q_lr, Q_ap) of docs/model.md,
    eqs. 5.11-5.14 (dimensionless, >= 1); evaluation broadcasts over any shape of points.

    Attributes:
        classes: Class names, in the order of every per-class axis.
        means: (K, 2) class means in log Q.
        covariances: (K, 2, 2) regularized class covariances in log Q.
        log_priors: (K,) log prior per class (equal by default).
        alpha: Shrinkage of each class covariance towards the pooled one (0..1).
        ridge: Added to every covariance's diagonal (log units²).
        train_q_lr: Q_lr of the training points.
        train_q_ap: Q_ap of the training points.
        train_labels: Their labels.
        train_names: Their names.
    """

    classes: tuple[str, ...]
    means: np.ndarray  # (K, 2) in log Q
    covariances: np.ndarray  # (K, 2, 2) in log Q
    log_priors: np.ndarray  # (K,)
    alpha: float
    ridge: float
    train_q_lr: np.ndarray = field(repr=False)
    train_q_ap: np.ndarray = field(repr=False)
    train_labels: np.ndarray = field(repr=False)
    train_names: tuple[str, ...] = field(repr=False, default=())

    @classmethod
    def fit(cls, q_lr: Sequence[float] | np.ndarray, q_ap: Sequence[float] | np.ndarray,
            labels: Sequence[str], *, names: Sequence[str] | None = None,
            alpha: float = DEFAULT_ALPHA, ridge: float = DEFAULT_RIDGE,
            classes: Sequence[str] | None = None) -> PlaneClassifier:
        """Fit to labeled points.

        Args:
            q_lr: Q_lr of each point (>= 1).
            q_ap: Q_ap of each point (>= 1).
            labels: One class label per point.
            names: One name per point (default `point0`, ...).
            alpha: Shrinkage of each class covariance towards the pooled one, in [0, 1].
            ridge: Added to every covariance's diagonal (> 0, log units²).
            classes: Class order (default: healthy, nodule, polyp, paralysis, then others
                alphabetically, as present).

        Raises:
            ClassifierError: Points below 1 or not finite, a label count that differs
                from the point count, fewer than 2 classes, a class without points, a
                label that is not a class, or `alpha`, `ridge` out of range.
        """
        z = _log_points(q_lr, q_ap, "training points")
        labels = np.asarray([str(x) for x in labels], dtype=object)
        if labels.shape != (len(z),):
            raise ClassifierError(f"training points: {len(labels)} labels for {len(z)} points")
        if not 0.0 <= alpha <= 1.0:
            raise ClassifierError(f"alpha = {alpha!r}: expected 0 <= alpha <= 1")
        if not ridge > 0.0:
            raise ClassifierError(f"ridge = {ridge!r}: expected > 0")
        found = set(labels)
        if classes is None:
            classes = [c for c in CANONICAL_CLASSES if c in found]
            classes += sorted(found - set(CANONICAL_CLASSES))
        classes = tuple(classes)
        if len(classes) < 2:
            raise ClassifierError(f"training points: need at least 2 classes, got "
                                  f"{list(classes)}")
        missing = [c for c in classes if c not in found]
        if missing:
            raise ClassifierError(f"training points: no point labeled {missing[0]!r}")
        unknown = sorted(found - set(classes))
        if unknown:
            raise ClassifierError(f"training points: label {unknown[0]!r} is not a class")
        means, scatters, counts = [], [], []
        for c in classes:
            zc = z[labels == c]
            mu = zc.mean(axis=0)
            d = zc - mu
            means.append(mu)
            scatters.append(d.T @ d)
            counts.append(len(zc))
        counts = np.array(counts)
        dof = max(len(z) - len(classes), 1)
        pooled = np.sum(scatters, axis=0) / dof
        covs = []
        for s, nk in zip(scatters, counts, strict=True):
            # A single point has no scatter: it takes the pooled covariance alone.
            own = s / (nk - 1) if nk > 1 else pooled
            covs.append(alpha * own + (1.0 - alpha) * pooled + ridge * np.eye(2))
        return cls(classes=classes, means=np.array(means), covariances=np.array(covs),
                   log_priors=np.full(len(classes), -np.log(len(classes))),
                   alpha=float(alpha), ridge=float(ridge),
                   train_q_lr=np.exp(z[:, 0]), train_q_ap=np.exp(z[:, 1]),
                   train_labels=labels,
                   train_names=tuple(names) if names is not None else
                   tuple(f"point{i}" for i in range(len(z))))

    def span(self) -> TrainingSpan:
        """The region the training points span (`TrainingSpan`)."""
        from scipy.spatial import ConvexHull, QhullError

        x, y = self.train_q_lr, self.train_q_ap
        pts = np.vstack([np.c_[x, y], np.c_[x, np.ones_like(y)], np.c_[np.ones_like(x), y],
                         [[1.0, 1.0]]])
        try:
            hull = pts[ConvexHull(pts).vertices]  # counter-clockwise in 2-D
        except QhullError:  # collinear points: no area, so everything off them extrapolates
            hull = pts[np.lexsort((pts[:, 1], pts[:, 0]))][[0, -1]]
        return TrainingSpan(hull=hull,
                            q_lr_range=(float(pts[:, 0].min()), float(pts[:, 0].max())),
                            q_ap_range=(float(pts[:, 1].min()), float(pts[:, 1].max())))

    # -- evaluation -----------------------------------------------------------------

    def log_posterior(self, q_lr: Any, q_ap: Any) -> np.ndarray:
        """Normalized log posteriors, shape (*broadcast shape, K)."""
        z = _log_points(q_lr, q_ap, "points", flatten=False)  # (..., 2)
        inv = np.linalg.inv(self.covariances)  # (K, 2, 2)
        _, logdet = np.linalg.slogdet(self.covariances)
        # Explicit 2×2 quadratic form: 5-10× faster than einsum for 10^6 points.
        dx = z[..., 0, None] - self.means[:, 0]  # (..., K)
        dy = z[..., 1, None] - self.means[:, 1]
        maha = inv[:, 0, 0] * dx * dx + 2.0 * inv[:, 0, 1] * dx * dy + inv[:, 1, 1] * dy * dy
        logp = -0.5 * (maha + logdet) + self.log_priors - np.log(2.0 * np.pi)
        return logp - _logsumexp(logp)

    def predict_proba(self, q_lr: Any, q_ap: Any) -> np.ndarray:
        """Class probabilities (..., K) in the order of `classes`."""
        return np.exp(self.log_posterior(q_lr, q_ap))

    def predict(self, q_lr: Any, q_ap: Any) -> Prediction:
        """Labels, confidence (largest posterior) and margin for every point.

        Args:
            q_lr: Q_lr values, any shape (broadcast against `q_ap`).
            q_ap: Q_ap values.

        Returns:
            The `Prediction`, its arrays of the broadcast shape (probabilities with a
            last axis of K).
        """
        logp = self.log_posterior(q_lr, q_ap)
        top = np.argmax(logp, axis=-1)
        lp_top = np.take_along_axis(logp, top[..., None], -1)[..., 0]
        rest = logp.copy()
        np.put_along_axis(rest, top[..., None], -np.inf, -1)
        lp_second = rest.max(axis=-1)
        return Prediction(labels=np.asarray(self.classes, dtype=object)[top], index=top,
                          confidence=np.exp(lp_top), margin=lp_top - lp_second,
                          probabilities=np.exp(logp), classes=self.classes)

    def grid(self, q_lr_range: tuple[float, float] = (1.0, 1.8),
             q_ap_range: tuple[float, float] = (1.0, 2.0),
             shape: tuple[int, int] = (200, 200)) -> PlaneGrid:
        """Evaluate on `shape` = (ny, nx) cell centres spanning the ranges (linear in Q)."""
        ny, nx = shape
        for name, (lo, hi) in (("q_lr_range", q_lr_range), ("q_ap_range", q_ap_range)):
            if not (1.0 <= lo < hi and np.isfinite(hi)):
                raise ClassifierError(f"{name} = {(lo, hi)}: expected 1 <= low < high")
        if nx < 1 or ny < 1:
            raise ClassifierError(f"shape = {shape}: expected positive sizes")
        q_lr = _centres(*q_lr_range, nx)
        q_ap = _centres(*q_ap_range, ny)
        pred = self.predict(q_lr[None, :], q_ap[:, None])
        return PlaneGrid(q_lr=q_lr, q_ap=q_ap, index=pred.index,
                         probabilities=pred.probabilities, confidence=pred.confidence,
                         margin=pred.margin, classes=self.classes)

    def boundaries(self, q_lr_range: tuple[float, float], q_ap_range: tuple[float, float],
                   shape: tuple[int, int] = (240, 240)) -> tuple[np.ndarray, ...]:
        """The region boundaries in the window as polylines (N, 2) of (Q_lr, Q_ap), from the
        grid `shape` (`boundary_lines`)."""
        g = self.grid(q_lr_range, q_ap_range, shape)
        return boundary_lines(g.q_lr, g.q_ap,
                              self.log_posterior(g.q_lr[None, :], g.q_ap[:, None]))

    def refit(self, q_lr: Any, q_ap: Any, labels: Sequence[str],
              names: Sequence[str] | None = None) -> PlaneClassifier:
        """A new classifier on this one's training points plus the given ones."""
        q_lr = np.atleast_1d(np.asarray(q_lr, dtype=np.float64))
        names = list(names) if names is not None else [
            f"added{i}" for i in range(q_lr.size)]
        return PlaneClassifier.fit(
            np.concatenate([self.train_q_lr, q_lr]),
            np.concatenate([self.train_q_ap, np.atleast_1d(np.asarray(q_ap, float))]),
            list(self.train_labels) + [str(x) for x in labels],
            names=list(self.train_names) + names, alpha=self.alpha, ridge=self.ridge)

    def leave_one_out(self) -> LeaveOneOut:
        """Leave-one-out accuracy on the training points. A point whose class would be
        left empty counts as wrong (its class cannot be predicted)."""
        n = len(self.train_labels)
        predicted = np.empty(n, dtype=object)
        confidence = np.zeros(n)
        for i in range(n):
            keep = np.arange(n) != i
            labels = self.train_labels[keep]
            classes = [c for c in self.classes if c in set(labels)]
            clf = PlaneClassifier.fit(self.train_q_lr[keep], self.train_q_ap[keep], labels,
                                      alpha=self.alpha, ridge=self.ridge, classes=classes)
            p = clf.predict(self.train_q_lr[i:i + 1], self.train_q_ap[i:i + 1])
            predicted[i] = p.labels[0]
            confidence[i] = p.confidence[0]
        acc = float(np.mean(predicted == self.train_labels))
        return LeaveOneOut(accuracy=acc, predicted=predicted, confidence=confidence,
                           truth=self.train_labels.copy(), names=self.train_names)


def class_colors(classes: Sequence[str]) -> tuple[tuple[int, int, int], ...]:
    """RGB per class: the canonical classes keep theirs, others take the extra ones."""
    extra = iter(EXTRA_CLASS_COLORS)
    return tuple(CLASS_COLORS.get(c) or next(extra, (128, 128, 128)) for c in classes)


def boundary_lines(q_lr: np.ndarray, q_ap: np.ndarray, log_post: np.ndarray
                     ) -> tuple[np.ndarray, ...]:
    """Polylines (Q_lr, Q_ap) where the two largest posteriors are equal, each boundary once.

    `log_post` (ny, nx, K) on the grid `q_ap` x `q_lr`. For each pair of classes (a, b),
    log p_a - log p_b is contoured at 0 where a and b are the two most probable classes."""
    from contourpy import contour_generator

    order = np.argsort(log_post, axis=-1)
    first, second = order[..., -1], order[..., -2]
    lines: list[np.ndarray] = []
    k = log_post.shape[-1]
    for a in range(k):
        for b in range(a + 1, k):
            pair = ((first == a) & (second == b)) | ((first == b) & (second == a))
            # Grow the mask by one cell so a contour between two cells is not cut off.
            grown = pair.copy()
            grown[1:] |= pair[:-1]
            grown[:-1] |= pair[1:]
            grown[:, 1:] |= pair[:, :-1]
            grown[:, :-1] |= pair[:, 1:]
            if not grown.any():
                continue
            z = np.ma.masked_array(log_post[..., a] - log_post[..., b], mask=~grown)
            for line in contour_generator(q_lr, q_ap, z).lines(0.0):
                if len(line) >= 2:
                    lines.append(np.asarray(line, dtype=np.float64))
    return tuple(lines)



# -- training data --------------------------------------------------------------------


def subject_points(errata: bool = True) -> tuple[np.ndarray, np.ndarray, list[str], list[str]]:
    """(Q_lr, Q_ap, labels, names) of the 14 thesis subjects (subjects.csv `group`)."""
    from ..model.ensemble import Ensemble
    from ..model.params import read_subjects

    df = read_subjects(errata=errata)
    q = asymmetry_factors(Ensemble.from_factors(df))
    return q["Q_lr"], q["Q_ap"], [str(g) for g in df["group"]], [str(s) for s in df.index]


def points_of_sets(sets: Sequence[Any]) -> tuple[np.ndarray, np.ndarray]:
    """(Q_lr, Q_ap) of parameter sets (any n of the family)."""
    q = [asymmetry_factors(s) for s in sets]
    return (np.array([float(x["Q_lr"]) for x in q]),
            np.array([float(x["Q_ap"]) for x in q]))


def read_points_csv(path: str | Path, require_label: bool = False):
    """A points CSV: columns Q_lr, Q_ap (>= 1), optional `label` (required for training)
    and `name`. Returns a DataFrame with a `name` column filled in."""
    import pandas as pd

    from ..io import read_csv

    path = Path(path)
    df = read_csv(path, ClassifierError)
    need = ["Q_lr", "Q_ap"] + (["label"] if require_label else [])
    for col in need:
        if col not in df.columns:
            raise ClassifierError(f"{path}: missing column {col!r}")
    if df.empty:
        raise ClassifierError(f"{path}: no rows")
    for col in ("Q_lr", "Q_ap"):
        vals = pd.to_numeric(df[col], errors="coerce").to_numpy(dtype=np.float64)
        bad = ~(np.isfinite(vals) & (vals >= 1.0))
        if bad.any():
            i = int(np.argmax(bad))
            raise ClassifierError(f"{path}: row {i + 2} column {col!r} = {df[col].iloc[i]!r}"
                                  f" must be a number >= 1")
        df[col] = vals
    if "label" in df.columns:
        blank = df["label"].isna() | (df["label"].astype(str).str.strip() == "")
        if require_label and blank.any():
            i = int(np.argmax(blank.to_numpy()))
            raise ClassifierError(f"{path}: row {i + 2} column 'label' is empty")
        df["label"] = df["label"].astype(str).str.strip()
    if "name" not in df.columns:
        df["name"] = [f"{path.stem}:{i + 2}" for i in range(len(df))]
    df["name"] = df["name"].astype(str)
    return df


def default_classifier(extra_sets: Sequence[tuple[Any, str]] = (),
                       extra_points: Any = None, *, alpha: float = DEFAULT_ALPHA,
                       ridge: float = DEFAULT_RIDGE) -> PlaneClassifier:
    """The plane classifier fitted to the 14 thesis subjects and any extra training data.

    Args:
        extra_sets: Labeled parameter sets `(ParameterSet, label)` added to the subjects.
        extra_points: Labeled points added too: a DataFrame with `Q_lr`, `Q_ap`, `label`
            and optionally `name` (e.g. from `read_points_csv`).
        alpha: Covariance shrinkage (0.5, fixed a priori: docs/analysis.md).
        ridge: Covariance ridge in log units².

    Returns:
        The fitted `PlaneClassifier`.

    Raises:
        ClassifierError: As `PlaneClassifier.fit`.
    """
    q_lr, q_ap, labels, names = subject_points()
    q_lr, q_ap = list(q_lr), list(q_ap)
    if extra_sets:
        sets = [s for s, _ in extra_sets]
        a, b = points_of_sets(sets)
        q_lr += list(a)
        q_ap += list(b)
        labels += [str(lab) for _, lab in extra_sets]
        names += [getattr(s, "name", "") or f"set{i}" for i, s in enumerate(sets)]
    if extra_points is not None and len(extra_points):
        q_lr += list(extra_points["Q_lr"])
        q_ap += list(extra_points["Q_ap"])
        labels += [str(x) for x in extra_points["label"]]
        names += [str(x) for x in extra_points["name"]] if "name" in extra_points else [
            f"point{i}" for i in range(len(extra_points))]
    return PlaneClassifier.fit(q_lr, q_ap, labels, names=names, alpha=alpha, ridge=ridge)


def classify(source: Any, classifier: PlaneClassifier | None = None) -> Prediction:
    """Classify parameter sets on the asymmetry plane (`vf.classify_params`).

    Args:
        source: A `ParameterSet`, an `Ensemble`, or anything `asymmetry_factors` takes.
        classifier: The classifier; None: `default_classifier()`.

    Returns:
        The `Prediction` of each set's (Q_lr, Q_ap): arrays of shape (N,) (1 for a set).

    Raises:
        ParameterError: A source without masses and stiffnesses.
    """
    clf = classifier if classifier is not None else default_classifier()
    q = asymmetry_factors(source)
    return clf.predict(np.atleast_1d(q["Q_lr"]), np.atleast_1d(q["Q_ap"]))


def point_rows(clf: PlaneClassifier, names: Sequence[str], q_lr: Sequence[float],
               q_ap: Sequence[float], notes: Sequence[Sequence[str]] | None = None,
               reached: Sequence[bool | None] | None = None) -> list[dict[str, Any]]:
    """One JSON-ready row per point: `input`, `label`, `Q_lr`, `Q_ap`, `confidence`,
    `probabilities` (class -> p), `extrapolated` (outside `clf.span()`), `reached_tolerances`
    (of a tuned set: True/False, None when unknown) and `notes` (sentences saying why the
    label is not to be taken at face value; the extrapolation note first)."""
    q_lr = np.asarray(q_lr, dtype=np.float64)
    q_ap = np.asarray(q_ap, dtype=np.float64)
    pred = clf.predict(q_lr, q_ap)
    span = clf.span()
    rows = []
    for i, name in enumerate(names):
        out = span.outside_note(float(q_lr[i]), float(q_ap[i]))
        rows.append({
            "input": str(name), "label": str(pred.labels[i]), "Q_lr": float(q_lr[i]),
            "Q_ap": float(q_ap[i]), "confidence": float(pred.confidence[i]),
            "probabilities": {c: float(p) for c, p in
                              zip(clf.classes, pred.probabilities[i], strict=True)},
            "extrapolated": out is not None,
            "reached_tolerances": None if reached is None else reached[i],
            "notes": ([out] if out else []) + list(notes[i] if notes is not None else []),
        })
    return rows


def tuned_set_status(path: str | Path, q_lr: float, q_ap: float
                     ) -> tuple[bool | None, list[str]]:
    """(reached_tolerances, notes) of a parameter file written by `vfensemble tune`: read
    from the `report.json` beside a `params.toml` (None, [] for any other file). A report of
    another set (its Q differs: params.toml rewritten since) or a set of an interrupted run
    ([info] stage is not "final") is said in the notes."""
    import json
    import tomllib

    path = Path(path)
    report = path.with_name("report.json")
    if path.name != "params.toml" or not report.is_file():
        return None, []
    try:
        rep = json.loads(report.read_text())
        final = rep["final"]
        reached = bool(final["reached_tolerances"])
        info = tomllib.loads(path.read_text()).get("info", {})
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return None, [f"{report}: not a tune report ({type(exc).__name__}), tolerances unknown"]
    notes = []
    if info.get("stage", "final") != "final":
        notes.append(f"an interrupted tune's best set so far (stage {info['stage']!r}), "
                     f"not its final result")
    if abs(rep.get("Q_lr", q_lr) - q_lr) > 1e-6 or abs(rep.get("Q_ap", q_ap) - q_ap) > 1e-6:
        return None, notes + [f"{report} describes another set (its Q = ({rep['Q_lr']:.3f}, "
                              f"{rep['Q_ap']:.3f})): tolerances unknown"]
    if not reached:
        tol = rep.get("tolerances", {})

        def num(v, fmt):
            return format(v, fmt) if isinstance(v, int | float) else "?"
        notes.append(
            f"the tuned set did not meet its tolerances (f0 error "
            f"{num(final.get('f_err_hz'), '+.3g')} Hz, tolerance {num(tol.get('f_hz'), 'g')}; "
            f"h {num(final.get('h_err_max_cm'), '.3g')} cm, tolerance "
            f"{num(tol.get('h_cm'), 'g')}; A {num(final.get('A_err_max_cm'), '.3g')} cm, "
            f"tolerance {num(tol.get('A_cm'), 'g')}): it does not reproduce the waveform, so "
            f"its region is not the patient's")
    return reached, notes


# -- helpers --------------------------------------------------------------------------


def _log_points(q_lr: Any, q_ap: Any, what: str, flatten: bool = True) -> np.ndarray:
    a = np.asarray(q_lr, dtype=np.float64)
    b = np.asarray(q_ap, dtype=np.float64)
    try:
        a, b = np.broadcast_arrays(a, b)
    except ValueError:
        raise ClassifierError(f"{what}: Q_lr shape {a.shape} and Q_ap shape {b.shape} "
                              f"do not match") from None
    for name, x in (("Q_lr", a), ("Q_ap", b)):
        # Q >= 1 by definition (eq. 5.14); allow rounding just below 1 in typed-in points.
        bad = ~(np.isfinite(x) & (x > 0.999))
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0]) if x.ndim else ()
            raise ClassifierError(f"{what}: {name}{list(idx) if idx else ''} = {x[idx]!r} "
                                  f"must be a finite number >= 1")
    z = np.stack([np.log(np.maximum(a, 1.0)), np.log(np.maximum(b, 1.0))], axis=-1)
    return z.reshape(-1, 2) if flatten else z


def _logsumexp(x: np.ndarray) -> np.ndarray:
    mx = x.max(axis=-1, keepdims=True)
    return mx + np.log(np.exp(x - mx).sum(axis=-1, keepdims=True))


def _centres(lo: float, hi: float, n: int) -> np.ndarray:
    edges = np.linspace(lo, hi, n + 1)
    return 0.5 * (edges[:-1] + edges[1:])
