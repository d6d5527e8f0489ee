"""Maps on a synthetic member table (no kernel): binning, fractions, dominant regime,
classifier label at cell centres, files, and map.rrd read back."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from vfensemble.analysis.regimes import REGIMES
from vfensemble.classify import default_classifier
from vfensemble.recording import read_recording
from vfensemble.recording.maps import write_maps_recording
from vfensemble.sweep import spec_from_mapping
from vfensemble.sweep.maps import REGIME_COLORS, build_maps, write_maps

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
    ix = np.floor((members["Q_lr"] - xe[0]) / (xe[1] - xe[0]) + 1e-9).astype(int)
    iy = np.floor((members["Q_ap"] - ye[0]) / (ye[1] - ye[0]) + 1e-9).astype(int)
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
    # The plane starts at the symmetric corner and reaches every thesis subject (U4: 1.667).
    assert maps.plane.x_edges[0] == 1.0 and maps.plane.x_edges[-1] > 1.667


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
                               regime_colors=REGIME_COLORS)
    rec = read_recording(rrd)
    for entity in ("/plane/classifier", "/plane/classifier/regions",
                   "/plane/classifier/subjects", "/plane/regime/cells",
                   "/plane/sustained_fraction/image", "/plane/sustained_fraction/values",
                   "/axes/regime/cells", "/members", "/subjects", "/summary"):
        assert entity in rec, entity
    # Rerun's batcher may split an entity over several chunks (it flushes on time as well
    # as size, so the split depends on the machine's load): read every chunk.
    def with_column(entity, column):
        return [b for b in rec[entity] if column in b.schema.names]

    subj = with_column("/plane/classifier/subjects", "Points2D:labels")[0]
    assert len(subj.column("Points2D:labels").to_pylist()[0]) == 14
    tables = with_column("/members", "regime")
    assert sum(t.num_rows for t in tables) == len(members)
    assert tables[0].column("regime").to_pylist()[0] == [members["regime"][0]]
    vals = with_column("/plane/sustained_fraction/values",
                       "Tensor:data")[0].column("Tensor:data").to_pylist()[0][0]
    assert vals["shape"] == [6, 8] and vals["names"] == ["Q_ap", "Q_lr"]
    data = np.asarray(vals["buffer"], dtype=np.float64).reshape(6, 8)
    # Row 0 of the image is the top of the plane (largest Q_ap).
    np.testing.assert_array_equal(data, maps.plane.sustained_fraction[::-1])
