"""Maps on a synthetic member table (no kernel): binning, fractions, dominant regime,
classifier label at cell centres, the figure's elements (through matplotlib's artist tree),
files, and map.rrd read back."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

from vfensemble.analysis.regimes import REGIMES
from vfensemble.plane.classify import default_classifier
from vfensemble.recording import read_recording
from vfensemble.recording.maps import write_maps_recording
from vfensemble.sweep import spec_from_mapping
from vfensemble.sweep.maps import (
    BOUNDARY_GID,
    CONTINUOUS,
    Q_LR_LABEL,
    REGIME_COLORS,
    SUBJECT_GID,
    build_maps,
    figure,
    write_maps,
)

DOC = {"base": "nominal", "duration_ms": 80.0, "tail_ms": 40.0,
       "axes": [{"key": "Q_R", "lo": 0.8, "hi": 1.0, "count": 5},
                {"key": "ap", "lo": 1.0, "hi": 2.0, "count": 4}],
       "map": {"bins": [8, 6]}}


@pytest.fixture(scope="module")
def spec():
    return spec_from_mapping(DOC, "m.toml")


@pytest.fixture(scope="module")
def members(spec):
    from vfensemble.sweep import axis_points

    pts = axis_points(spec, 0, spec.members)
    q_lr, q_ap = 1.0 / pts[:, 0], pts[:, 1]
    # Synthetic truth: members sustain when Q_lr < 1.1; regime by a rule of the position.
    sustained = q_lr < 1.1
    regime = np.where(sustained, np.where(q_ap > 1.5, "irregular", "periodic"), "damped")
    return pd.DataFrame({"member": np.arange(len(pts)), "Q_R": pts[:, 0], "ap": pts[:, 1],
                         "Q_lr": q_lr, "Q_ap": q_ap, "regime": regime,
                         "sustained": sustained,
                         "f0_hz": np.where(sustained, 150 + 10 * q_ap, np.nan),
                         "amplitude_cm": np.where(sustained, 0.01 * q_lr, np.nan),
                         "label": "healthy", "confidence": 0.9})


@pytest.fixture(scope="module")
def maps(spec, members):
    return build_maps(members, spec)


def test_plane_cells(maps, members):
    cells = maps.plane.cells
    assert len(cells) == 8 * 6
    assert cells["n_members"].sum() == len(members)
    filled = cells[cells["n_members"] > 0]
    # The synthetic rule is a function of position, so every filled cell is pure.
    assert set(filled["sustained_fraction"]) <= {0.0, 1.0}
    xe, ye = maps.plane.x_edges, maps.plane.y_edges
    # A member on the window's upper edge (the spec's extreme) belongs to the last cell.
    ix = np.floor((members["Q_lr"] - xe[0]) / (xe[1] - xe[0]) + 1e-9).astype(int).clip(0, 7)
    iy = np.floor((members["Q_ap"] - ye[0]) / (ye[1] - ye[0]) + 1e-9).astype(int).clip(0, 5)
    for _, c in filled.iterrows():
        sel = (ix == c["ix"]) & (iy == c["iy"])
        assert sel.sum() == c["n_members"]
        assert c["regime"] == members.loc[sel, "regime"].mode()[0]
        if c["sustained_fraction"] == 1.0:
            assert c["f0_hz"] == pytest.approx(members.loc[sel, "f0_hz"].mean())
    empty = cells[cells["n_members"] == 0]
    assert empty["sustained_fraction"].isna().all() and (empty["regime"] == "").all()
    clf = default_classifier()
    pred = clf.predict(cells["Q_lr"].to_numpy(), cells["Q_ap"].to_numpy())
    np.testing.assert_array_equal(cells["label"], pred.labels.astype(str))
    # The window starts at the symmetric corner and fits the data: the members' (the
    # spec's) range, Q_lr = 1/0.8, not the subjects' 1.667.
    assert maps.q_lr_range == (1.0, pytest.approx(1.25))
    assert maps.q_ap_range == (1.0, pytest.approx(2.0))
    assert set(maps.subjects_inside()["name"]) == set(maps.subjects["name"]) - {"U4"}


def test_plane_window_option_leaves_out_members_outside(spec, members):
    m = build_maps(members, spec, q_lr_range=(1.0, 1.1), q_ap_range=(1.2, 2.0))
    inside = ((members["Q_lr"] <= 1.1) & (members["Q_ap"] >= 1.2)).sum()
    assert m.plane.cells["n_members"].sum() == inside == m.members_in_window < len(members)
    assert m.region_q_lr.max() < 1.1 and m.region_q_ap.min() > 1.2
    from vfensemble.errors import SpecError

    with pytest.raises(SpecError, match=r"q_lr_range = \(1.2, 1.1\)"):
        build_maps(members, spec, q_lr_range=(1.2, 1.1))


def test_boundaries_separate_the_classes(maps):
    clf = default_classifier()
    assert len(maps.boundaries) >= 2
    for line in maps.boundaries:
        # On a boundary the two largest posteriors are equal (to the grid's resolution).
        p = np.sort(clf.predict_proba(line[:, 0], line[:, 1]), axis=-1)
        assert np.abs(np.log(p[:, -1] / p[:, -2])).max() < 0.05


@pytest.fixture(scope="module")
def fig(maps):
    from matplotlib import pyplot as plt

    f = figure(maps)
    yield f
    plt.close(f)


def _overlap(a, b) -> bool:
    return min(a.x1, b.x1) > max(a.x0, b.x0) and min(a.y1, b.y1) > max(a.y0, b.y0)


def test_figure_shows_boundaries_and_legible_labels_on_every_plane_panel(maps, fig):
    plane = [a for a in fig.axes if a.get_xlabel() == Q_LR_LABEL]
    assert len(plane) == 5  # classes, sustained fraction, regime, f0, amplitude
    renderer = fig.canvas.get_renderer()
    names = list(maps.subjects_inside()["name"])
    for a in plane:
        lines = [ln for ln in a.get_lines() if ln.get_gid() == BOUNDARY_GID]
        assert len(lines) == len(maps.boundaries), a.get_title()
        assert all(ln.get_linewidth() <= 1.0 for ln in lines)  # thin
        labels = [t for t in a.texts if t.get_gid() == SUBJECT_GID]
        assert sorted(t.get_text() for t in labels) == sorted(names)
        # A halo (a stroke behind the text) so a label reads on any colour.
        assert all(t.get_path_effects() for t in labels)
        boxes = [t.get_window_extent(renderer) for t in labels]
        for i in range(len(boxes)):
            for j in range(i):
                assert not _overlap(boxes[i], boxes[j]), (a.get_title(), names[i], names[j])


def test_figure_colour_bars_units_and_axis_definitions(fig):
    bars = [a for a in fig.axes if hasattr(a, "_colorbar")]
    labels = {a.get_ylabel() for a in bars}
    assert labels == {label for _, label, _, _ in CONTINUOUS}
    assert "first-harmonic amplitude (cm)" in labels
    texts = " ".join(t.get_text() for t in fig.texts) + " ".join(
        a.get_xlabel() + a.get_ylabel() for a in fig.axes)
    assert not re.search(r"\bmm\b", texts)  # lengths in cm, as everywhere in the CLI
    note = " ".join(t.get_text() for t in fig.texts)
    # Every axis name is defined with its equation: the plane's and the two map axes'.
    assert "Q_lr = max(Q^m_lr, Q^k_lr)" in note and "eqs. 5.11-5.14" in note
    assert "Q_R: right fold m ÷ Q, k × Q (thesis eq. 2.18)" in note
    assert "ap: dorsal/ventral ratio g" in note and "eq. 5.13" in note
    assert "outside the plane's window: U4" in note


def test_axis_cells_use_the_grid_values(maps, members):
    ax = maps.axes
    np.testing.assert_allclose(ax.x_centres, np.linspace(0.8, 1.0, 5))
    np.testing.assert_allclose(ax.y_centres, np.linspace(1.0, 2.0, 4))
    assert (ax.n_members == 1).all()
    frac = ax.sustained_fraction
    np.testing.assert_array_equal(frac[0], (1.0 / ax.x_centres < 1.1).astype(float))
    assert REGIMES[ax.regime_index[0, -1]] == "periodic"


def test_files_and_recording(maps, members, tmp_path):
    paths = write_maps(maps, tmp_path)
    assert {p.name for p in paths} == {"cells.parquet", "axis_cells.parquet", "map.png",
                                       "map.svg"}
    assert (tmp_path / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in (tmp_path / "map.svg").read_bytes()[:400]
    back = pd.read_parquet(tmp_path / "cells.parquet")
    assert {"Q_lr", "Q_ap", "n_members", "sustained_fraction", "label", "regime"} <= set(
        back.columns)
    rrd = write_maps_recording(tmp_path / "map.rrd", maps, members, regime_names=REGIMES,
                               regime_colors=REGIME_COLORS, continuous=CONTINUOUS)
    rec = read_recording(rrd)
    for entity in ("/plane/classifier", "/plane/classifier/regions",
                   "/plane/classifier/legend", "/plane/overlay/subjects",
                   "/plane/overlay/boundaries", "/plane/overlay/frame/ticks",
                   "/plane/regime", "/plane/regime/cells", "/plane/regime/legend",
                   "/plane/sustained_fraction/cells", "/plane/sustained_fraction/scale",
                   "/plane/f0_hz/scale", "/plane/amplitude_cm/scale",
                   "/axes/regime/cells", "/members", "/subjects", "/summary"):
        assert entity in rec, entity
    # Rerun's batcher may split an entity over several chunks (it flushes on time as well
    # as size, so the split depends on the machine's load): read every chunk.
    def with_column(entity, column):
        return [b for b in rec[entity] if column in b.schema.names]

    def first(entity, column):
        return with_column(entity, column)[0].column(column).to_pylist()[0]

    subj = first("/plane/overlay/subjects", "Points3D:labels")
    assert sorted(subj) == sorted(maps.subjects_inside()["name"])
    tables = with_column("/members", "regime")
    assert sum(t.num_rows for t in tables) == len(members)
    assert tables[0].column("regime").to_pylist()[0] == [members["regime"][0]]
    # The plane in Q coordinates: each filled cell is a box at (Q_lr, Q_ap, 0) under a
    # y-up view; its label and values give (Q_lr, Q_ap) and the quantity.
    assert any("ViewCoordinates:xyz" in b.schema.names for b in rec["/plane"])
    cells = maps.plane.cells[maps.plane.cells["n_members"] > 0]
    centres = np.asarray(first("/plane/sustained_fraction/cells", "Boxes3D:centers"))
    np.testing.assert_allclose(centres, np.c_[cells["Q_lr"], cells["Q_ap"],
                                              np.zeros(len(cells))], rtol=1e-6)
    np.testing.assert_allclose(first("/plane/sustained_fraction/cells", "sustained_fraction"),
                               cells["sustained_fraction"])
    hover = first("/plane/sustained_fraction/cells", "Boxes3D:labels")
    row = cells.iloc[0]
    assert hover[0].startswith(f"Q_lr {row['Q_lr']:.4g}, Q_ap {row['Q_ap']:.4g}: "
                               f"sustained fraction {row['sustained_fraction']:.4g}")
    # Classes and regimes: annotation contexts (names, colours) and their legends.
    ctx = str(first("/plane/regime", "AnnotationContext:context"))
    assert all(r in ctx for r in REGIMES)
    assert first("/plane/classifier/legend", "Boxes3D:labels") == list(maps.classes)
    scale = first("/plane/sustained_fraction/scale/names", "Points3D:labels")
    assert scale[0] == "sustained fraction" and scale[1] == "1" and scale[-1] == "0"
    assert first("/plane/amplitude_cm/scale/names", "Points3D:labels")[0] == \
        "first-harmonic amplitude (cm)"
    assert len(first("/plane/overlay/boundaries", "LineStrips3D:strips")) == \
        len(maps.boundaries)


def test_map_cli_refuses_a_bad_window(tmp_path):
    from typer.testing import CliRunner

    from vfensemble.cli import app

    r = CliRunner().invoke(app, ["map", str(tmp_path), "--q-lr", "1.2", "1.1",
                                 "--out", str(tmp_path / "o")], env={"COLUMNS": "120"})
    assert r.exit_code == 2 and "--q-lr 1.2 1.1: expected 1 <= LO < HI" in r.stderr
    assert not (tmp_path / "o").exists()
