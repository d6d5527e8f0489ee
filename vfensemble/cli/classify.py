"""`vfensemble classify`: the region of the asymmetry plane a parameter set falls in."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from ._app import app, default_out, echo, fail, guarded, out_help


@app.command()
def classify(
    files: Annotated[list[Path] | None, typer.Argument(
        metavar="[FILE.toml]...",
        help="Parameter files (any n; a tune result's params.toml).")] = None,
    subject: Annotated[list[str] | None, typer.Option(
        "--subject", help="A Wei (2012) subject H1..U4 (case-insensitive, repeatable).")] = None,
    subjects: Annotated[bool, typer.Option(
        "--subjects", help="All 14 Wei (2012) subjects, as in `asymmetry --subjects`.")]
        = False,
    points: Annotated[Path | None, typer.Option(
        "--points", help="CSV of points: Q_lr, Q_ap [, name].")] = None,
    train_points: Annotated[Path | None, typer.Option(
        "--train-points", help="CSV of labeled points (Q_lr, Q_ap, label[, name]) added "
        "to the 14 subjects before fitting.")] = None,
    train: Annotated[list[str] | None, typer.Option(
        "--train", metavar="FILE.toml=LABEL",
        help="A labeled parameter set added to the training points (repeatable).")] = None,
    loo: Annotated[bool, typer.Option(
        "--loo", help="Also report the leave-one-out accuracy on the training points.")]
        = False,
    as_json: Annotated[bool, typer.Option(
        "--json", help="JSON on stdout: one object, or a list for several inputs.")] = False,
    out: Annotated[Path | None, typer.Option(
        "--out", help=out_help("classify", "first input: file stem, subject id or "
                               "'subjects'"))] = None,
    tuned: Annotated[list[Path] | None, typer.Option(
        "--tuned", metavar="TUNE_DIR", help="A `vfensemble tune` folder: the class "
        "probabilities over the region it reports (repeatable).")] = None,
) -> None:
    """Label, (Q_lr, Q_ap) and confidence from the plane classifier (regularized QDA);
    says when a point lies outside the region the training points span (extrapolated) and
    when a tuned set did not meet its tolerances; writes classification.rrd."""
    with guarded():
        if tuned:
            from ..tuning.region import read_tuned

            if files or subject or points or train or train_points or loo:
                raise fail("give --tuned alone (it reads the probabilities tune computed)")
            regions = [read_tuned(d) for d in tuned]
            docs = [{"input": r["folder"], "region": {k: r["region"][k] for k in
                                                     ("level", "Q_lr", "Q_ap", "pieces")},
                     "class_probabilities": r["class_probabilities"], "point": r["point"]}
                    | ({"separation": r["separation"]} if r.get("separation") else {})
                    | ({"unreadable": r["unreadable"]} if r.get("unreadable") else {})
                    for r in regions]
            echo(json.dumps(docs[0] if len(docs) == 1 else docs, indent=2) if as_json
                 else format_tuned(docs))
            return
        from ..model.params import load_toml
        from ..plane.classify import default_classifier, point_rows, read_points_csv

        extra_sets = [_labeled_set(spec, load_toml) for spec in (train or [])]
        extra_points = (read_points_csv(train_points, require_label=True)
                        if train_points is not None else None)
        if subjects and subject:
            raise fail("give either --subjects or --subject ID, not both")
        names, q_lr, q_ap, reached, notes = _inputs(files or [], _subject_ids(subject, subjects),
                                                    points)
        if not names and not loo:
            raise fail("give FILE.toml, --subject ID, --subjects or --points FILE.csv "
                       "(or --loo)")
        from ..io import check_output_folder

        first = (Path(files[0]).stem if files else "subjects" if subjects
                 else subject[0].upper() if subject else Path(points).stem if points
                 else "loo")
        out = default_out(out, "classify", first)
        if names:
            check_output_folder(out, ("classification.rrd",))  # before the work
        clf = default_classifier(extra_sets=extra_sets, extra_points=extra_points)
        results = point_rows(clf, names, q_lr, q_ap, notes, reached) if names else []
        loo_report = _loo(clf) if loo else None
        written = None
        if results:
            from ..recording.classification import write_classification_recording

            written = write_classification_recording(out / "classification.rrd", clf, results,
                                                     format_results(results, None))
        if as_json:
            doc: object = results[0] if len(results) == 1 else results
            if loo_report is not None:
                doc = {"results": results, "leave_one_out": loo_report}
            echo(json.dumps(doc, indent=2))
        else:
            text = format_results(results, loo_report)
            echo(text + (f"\nwrote {written}" if written else ""))


def _subject_ids(subject: list[str] | None, everyone: bool) -> list[str]:
    from ..model.params import subject_ids

    return subject_ids() if everyone else list(subject or [])


def _labeled_set(spec: str, load_toml):
    from ..errors import ParameterError

    path, sep, label = spec.rpartition("=")
    if not sep or not path or not label.strip():
        raise ParameterError(f"--train: expected FILE.toml=LABEL, got {spec!r}")
    return load_toml(Path(path)), label.strip()


def _inputs(files: list[Path], subjects: list[str], points: Path | None):
    """(names, Q_lr, Q_ap, reached_tolerances, notes) of every input, all read and
    validated before any output. A file is named by its path as given."""
    from ..model.params import load_toml
    from ..model.params import subject as make_subject
    from ..plane.asymmetry import asymmetry_factors
    from ..plane.classify import read_points_csv, tuned_set_status

    names: list[str] = []
    q_lr: list[float] = []
    q_ap: list[float] = []
    reached: list[bool | None] = []
    notes: list[list[str]] = []
    sets = [(str(p), p, load_toml(p)) for p in files] + [
        (s, None, make_subject(s)) for s in subjects]
    for name, path, ps in sets:
        q = asymmetry_factors(ps)
        names.append(name)
        q_lr.append(float(q["Q_lr"]))
        q_ap.append(float(q["Q_ap"]))
        ok, why = tuned_set_status(path, q_lr[-1], q_ap[-1]) if path else (None, [])
        reached.append(ok)
        notes.append(why)
    if points is not None:
        df = read_points_csv(points)
        for col in ("Q_lr", "Q_ap"):
            _check_q(points, df["name"], df[col], col)
        names += list(df["name"])
        q_lr += [float(x) for x in df["Q_lr"]]
        q_ap += [float(x) for x in df["Q_ap"]]
        reached += [None] * len(df)
        notes += [[] for _ in range(len(df))]
    return names, q_lr, q_ap, reached, notes


Q_MAX = 100.0  # an asymmetry factor is a ratio of masses or stiffnesses (>= 1 by definition)


def _check_q(path: Path, names, values, column: str) -> None:
    """Refuse a point whose factor exceeds Q_MAX (names file, row, column and value)."""
    from ..errors import ParameterError

    for i, (name, v) in enumerate(zip(names, values, strict=True)):
        if not float(v) <= Q_MAX:
            raise ParameterError(f"{path}: row {i + 2} ({name}) column {column!r} = "
                                 f"{float(v):g} is outside the allowed range 1..{Q_MAX:g}")


def _loo(clf) -> dict:
    res = clf.leave_one_out()
    return {"accuracy": res.accuracy, "n_points": len(res.truth),
            "points": [{"name": n, "label": str(t), "predicted": str(p),
                        "confidence": float(c)}
                       for n, t, p, c in zip(res.names, res.truth, res.predicted,
                                             res.confidence, strict=True)]}


def format_tuned(docs: list[dict]) -> str:
    """One block per tune folder: its region and the class probabilities over it."""
    def iv(v: list) -> str:
        return f"[{v[0]:.3f}, {v[1]:.3f}]" if v else "(empty)"

    lines = []
    for d in docs:
        r = d["region"]
        probs = sorted(d["class_probabilities"].items(), key=lambda kv: -(kv[1] or 0.0))
        what = "the population's region" if d.get("unreadable") else "region"
        lines.append(f"{d['input']}: {what} at level {r['level']:g}: Q_lr {iv(r['Q_lr'])}, "
                     f"Q_ap {iv(r['Q_ap'])} ({len(r['pieces'])} pieces)")
        if d.get("unreadable"):  # no reading of the clip: the population's own answer
            lines.append("  " + d["unreadable"])
        lines.append("  " + ", ".join(f"{k} {v:.3f}" for k, v in probs))
        if d.get("separation"):  # the posterior's word that 30 frames cannot tell
            lines.append("  " + d["separation"])
    return "\n".join(lines)


def format_results(results: list[dict], loo: dict | None) -> str:
    """The table of `classify.point_rows` rows (any row with `input`, `label`, `Q_lr`,
    `Q_ap`, `confidence` and optional `extrapolated`, `reached_tolerances`, `notes`): an
    extrapolated row shows "extrapolated" instead of its confidence, a tuned set that did
    not meet its tolerances is flagged, and the notes follow the table."""
    lines = []
    if results:
        width = max(5, *(len(r["input"]) for r in results))
        lines.append(f"{'input':<{width}}  {'label':<10} {'(Q_lr, Q_ap)':<17} confidence")
        for r in results:
            conf = "extrapolated" if r.get("extrapolated") else f"{r['confidence']:.3f}"
            if r.get("reached_tolerances") is False:
                conf += "  tolerances not met"
            lines.append(f"{r['input']:<{width}}  {r['label']:<10} "
                         f"({r['Q_lr']:.3f}, {r['Q_ap']:.3f})   {conf}")
        lines += [f"note: {r['input']}: {n}" for r in results for n in r.get("notes", [])]
    if loo is not None:
        if lines:
            lines.append("")
        ok = sum(p["label"] == p["predicted"] for p in loo["points"])
        lines.append(f"leave-one-out accuracy {loo['accuracy']:.3f} "
                     f"({ok}/{loo['n_points']})")
        for p in loo["points"]:
            mark = "" if p["label"] == p["predicted"] else "  (wrong)"
            lines.append(f"  {p['name']:<8} {p['label']:<10} -> {p['predicted']:<10} "
                         f"{p['confidence']:.3f}{mark}")
    return "\n".join(lines)
