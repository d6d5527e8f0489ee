"""`vfensemble tune` answers with the posterior by default (docs/posterior.md), and with the
profile region where the estimator does not support the waveform."""

from __future__ import annotations

import json

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from vfensemble.cli import app
from vfensemble.tuning.twins import CALIBRATION_DIR
from vfensemble.waveform import read_waveform, write_waveform

ENV = {"COLUMNS": "120"}
CAL = str(CALIBRATION_DIR / "C_paralysis_1.csv")


def invoke(*args):
    return CliRunner().invoke(app, ["tune", *map(str, args)], env=ENV)


@pytest.fixture(scope="module")
def post_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune_post") / "o"
    res = invoke(CAL, "--subject", "H1", "--method", "thesis", "--out", out)
    assert res.exit_code == 0, res.output
    return out, res.stdout


def test_tune_leads_with_the_posterior(post_out):
    out, stdout = post_out
    lines = stdout.splitlines()
    assert lines[1].startswith("  posterior 50% region: Q_lr [")
    assert lines[2].startswith("  posterior 95% region: Q_lr [")
    assert lines[3].startswith("  posterior class probabilities: ")
    assert "predictive check passed" in lines[4]
    rep = json.loads((out / "report.json").read_text())
    assert next(iter(rep)) == "posterior" and "asymmetry_region" not in rep
    post = rep["posterior"]
    assert set(post) >= {"method", "prior", "regions", "class_probabilities",
                         "predictive_check"}
    assert "population" in post["prior"] and post["predictive_check"]["passed"] is True
    for lv in ("0.5", "0.95"):
        r = post["regions"][lv]
        assert r["Q_lr"][0] <= r["Q_lr"][1] and r["Q_ap"][0] <= r["Q_ap"][1]
        assert r["pieces"] and all(set(p) == {"Q_lr", "Q_ap", "mass"} for p in r["pieces"])
    assert abs(sum(post["class_probabilities"].values()) - 1.0) < 1e-9
    table = pq.read_table(out / "region.parquet")
    assert table.column_names == ["Q_lr", "Q_ap", "log_density", "label"]
    assert table.num_rows == post["samples"]
    md = (out / "report.md").read_text()
    assert md.index("## Posterior") < md.index("method **")


def test_classify_tuned_and_map_overlay_read_the_posterior(post_out, tmp_path):
    out, _ = post_out
    rep = json.loads((out / "report.json").read_text())
    res = CliRunner().invoke(app, ["classify", "--tuned", str(out), "--json"], env=ENV)
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["region"]["Q_lr"] == rep["posterior"]["regions"]["0.95"]["Q_lr"]
    assert doc["class_probabilities"] == rep["posterior"]["class_probabilities"]
    spec = tmp_path / "s.toml"
    spec.write_text('sampling = "grid"\nduration_ms = 60.0\ntail_ms = 30.0\n'
                    '[[axes]]\nkey = "Q_R"\nlo = 0.8\nhi = 1.0\ncount = 2\n')
    res = CliRunner().invoke(app, ["map", "--spec", str(spec), "--overlay", str(out),
                                   "--out", str(tmp_path / "m")], env=ENV)
    assert res.exit_code == 0, res.output
    assert f"overlay {out}: Q_lr [" in res.stdout


def test_an_unsupported_frame_rate_falls_back_to_the_profile_region(tmp_path):
    wf = read_waveform(CAL)
    wf.fs_hz = 4000.0
    wf.time_ms = wf.time_ms / 2.0
    write_waveform(wf, tmp_path, "fast", parquet=False)
    res = invoke(tmp_path / "fast.csv", "--subject", "H1", "--method", "thesis",
                 "--region-grid", 2, "--region-iterations", 1, "--noise-px", 1,
                 "--out", tmp_path / "o")
    assert res.exit_code == 0, res.output
    assert ("posterior: refused (" in res.stdout and "supports 2000 Hz only" in res.stdout
            and "the profile region answers" in res.stdout)
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["posterior"]["predictive_check"]["passed"] is False
    assert "asymmetry_region" in rep
