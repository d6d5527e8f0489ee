"""classification.rrd: the plane classifier's regions with each classified input, on a
blueprint.

The plane is drawn in Q coordinates (x = Q_lr, y = Q_ap, in a 3-D view looking straight
down: `_plane` module docstring). Entity layout:

- `plane` ViewCoordinates (y up); `plane/classes` AnnotationContext of the classes;
  `plane/classes/regions` the class on a grid (Boxes3D, class ids; label: (Q_lr, Q_ap),
  class and probabilities; AnyValues
  `Q_lr`, `Q_ap`, `p_<class>`), `plane/classes/legend`;
- `plane/overlay/boundaries` the region boundaries, `plane/overlay/span` the region the
  training points span (outside it labels extrapolate), `plane/overlay/training` the
  training points, `plane/overlay/frame` border and ticks;
- `plane/inputs` one point per input (labelled by its path or name with its label;
  AnyValues `input`, `label`, `confidence`, `extrapolated`, `p_<class>`);
- `results` Markdown: the table `vfensemble classify` prints, with its notes.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ._core import recording_file, send_markdown
from ._plane import (
    Frame,
    annotation,
    send_cells,
    send_frame,
    send_labelled_points,
    send_legend,
    send_lines,
    view_coordinates,
)

GRID = 120  # region cells per side
SPAN_RGB = (120, 120, 120)
INPUT_RGB = (255, 255, 255)


def plane_window(clf, results: Sequence[dict[str, Any]]) -> tuple[tuple[float, float],
                                                                   tuple[float, float]]:
    """(Q_lr, Q_ap) ranges: from the symmetric corner to 8 % beyond the farthest training
    point or input."""
    q_lr = np.r_[clf.train_q_lr, [r["Q_lr"] for r in results]]
    q_ap = np.r_[clf.train_q_ap, [r["Q_ap"] for r in results]]
    return ((1.0, 1.0 + 1.08 * max(float(q_lr.max()) - 1.0, 0.05)),
            (1.0, 1.0 + 1.08 * max(float(q_ap.max()) - 1.0, 0.05)))


def classification_blueprint(frame: Frame) -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            frame.view("/plane", "classifier regions and inputs (Q_lr, Q_ap)", "$origin/**"),
            rrb.TextDocumentView(origin="/results", name="results"),
            column_shares=[3, 2]),
        collapse_panels=True)


def write_classification_recording(path: str | Path, clf, results: Sequence[dict[str, Any]],
                                   table: str) -> Path:
    """Write the classifier `clf` (classify.PlaneClassifier) and the classified points
    (`classify.point_rows`) to `path` atomically; `table` is the printed result."""
    from ..plane.classify import class_colors

    lr, ap = plane_window(clf, results)
    frame = Frame(lr, ap, "Q_lr", "Q_ap")
    colors = class_colors(clf.classes)
    with recording_file(path, classification_blueprint(frame),
                        recording_name="classification") as rec:
        view_coordinates(rec, "plane")
        annotation(rec, "plane/classes", clf.classes, colors)
        g = clf.grid(lr, ap, (GRID, GRID))
        gx, gy = np.meshgrid(g.q_lr, g.q_ap)
        prob = g.probabilities.reshape(-1, len(clf.classes))
        idx = g.index.ravel()
        hover = [f"Q_lr {a:.4g}, Q_ap {b:.4g}: {clf.classes[i]} ("
                 + ", ".join(f"{c} {p:.2f}" for c, p in zip(clf.classes, ps, strict=True))
                 + ")" for a, b, i, ps in zip(gx.ravel(), gy.ravel(), idx, prob, strict=True)]
        send_cells(rec, "plane/classes/regions", frame, gx.ravel(), gy.ravel(),
                   0.5 * (g.q_lr[1] - g.q_lr[0]), 0.5 * (g.q_ap[1] - g.q_ap[0]),
                   class_ids=idx, hover=hover,
                   values={"Q_lr": gx.ravel(), "Q_ap": gy.ravel(),
                           **{f"p_{c}": prob[:, k] for k, c in enumerate(clf.classes)}})
        send_legend(rec, "plane/classes/legend", frame, list(clf.classes),
                    class_ids=list(range(len(clf.classes))), title="classifier region")
        send_lines(rec, "plane/overlay/boundaries", frame, clf.boundaries(lr, ap),
                   "classifier boundary")
        hull = clf.span().hull
        send_lines(rec, "plane/overlay/span", frame, [np.vstack([hull, hull[:1]])],
                   "training points' span (outside: extrapolated)", rgb=SPAN_RGB,
                   width_pt=0.8)
        send_labelled_points(rec, "plane/overlay/training", frame, clf.train_q_lr,
                             clf.train_q_ap, list(clf.train_names),
                             class_ids=[clf.classes.index(t) for t in clf.train_labels],
                             radius_pt=3.0)
        send_frame(rec, "plane/overlay/frame", frame)
        labels = [f"{r['input']}: {r['label']} "
                  + ("(extrapolated)" if r["extrapolated"] else f"{r['confidence']:.2f}")
                  for r in results]
        send_labelled_points(rec, "plane/inputs", frame, [r["Q_lr"] for r in results],
                             [r["Q_ap"] for r in results], labels, colors=[INPUT_RGB],
                             radius_pt=5.0)
        rec.log("plane/inputs", rr.AnyValues(
            input=[r["input"] for r in results], label=[r["label"] for r in results],
            confidence=np.array([r["confidence"] for r in results]),
            extrapolated=np.array([r["extrapolated"] for r in results]),
            **{f"p_{c}": np.array([r["probabilities"][c] for r in results])
               for c in clf.classes}), static=True)
        send_markdown(rec, "results", "# classification\n\n```\n" + table + "\n```\n\n"
                      "Plane classifier: regularized QDA on (log Q_lr, log Q_ap) "
                      f"fitted to {len(clf.train_labels)} training points. Outside the "
                      "grey line (the points' span) a label extrapolates.")
    return Path(path)


__all__ = ["classification_blueprint", "write_classification_recording"]
