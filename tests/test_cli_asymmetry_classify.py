"""`vfensemble asymmetry` and `vfensemble classify` through Typer's CliRunner."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from vfensemble.classify import default_classifier
from vfensemble.cli import app
from vfensemble.params import DATASETS, apply_q, nominal, subject, to_toml

runner = CliRunner()
ENV = {"COLUMNS": "120"}
TABLE = pd.read_csv(DATASETS / "wei2012" / "table_5_1.csv").set_index("subject")


def invoke(*args: str):
    return runner.invoke(app, list(args), env=ENV)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("sets")
    # A tune-style result: absolute values plus factors under [info].
    tuned = d / "params.toml"
    tuned.write_text(to_toml(subject("N2"), info={"subject": "N2", "m_factor": [0.54, 0.65]}))
    q125 = d / "q125.toml"
    q125.write_text(to_toml(apply_q(nominal(), q_right=1.25).replace(name="q125")))
    two = d / "two.toml"
    two.write_text('base = "two-mass"\n[factors]\nm_R = 0.8\n')
    bad = d / "bad.toml"
    bad.write_text('base = "nominal"\n[factors]\nm_R_lo_2 = -1.0\n')
    return {"tuned": tuned, "q125": q125, "two": two, "bad": bad, "dir": d}


def test_asymmetry_subjects_json_is_table_5_1():
    r = invoke("asymmetry", "--subjects", "--json")
    assert r.exit_code == 0, r.output
    rows = json.loads(r.stdout)
    assert [row["subject"] for row in rows] == list(TABLE.index)
    for row in rows:
        assert set(row) >= {"subject", "Qm_lr", "Qk_lr", "Q_lr", "Qm_ap", "Qk_ap", "Q_ap"}
        # U3 and H4 disagree with Table 5.1 by design (tests/test_asymmetry.py EXCEPTIONS).
        if row["subject"] not in ("U3", "H4"):
            for col in ("Qm_lr", "Qk_lr", "Q_lr", "Qm_ap", "Qk_ap", "Q_ap"):
                assert abs(row[col] - TABLE.at[row["subject"], col]) <= 0.0015
    # Without arguments the subjects are the default.
    assert json.loads(invoke("asymmetry", "--json").stdout) == rows


def test_asymmetry_as_printed_and_text():
    r = invoke("asymmetry", "--as-printed", "--json")
    p2 = next(row for row in json.loads(r.stdout) if row["subject"] == "P2")
    assert p2["Qm_lr"] == pytest.approx(1.430, abs=5e-4)
    r = invoke("asymmetry")
    lines = r.stdout.strip().splitlines()
    assert lines[0].split() == ["subject", "group", "Qm_lr", "Qk_lr", "Q_lr", "Qm_ap",
                                "Qk_ap", "Q_ap"]
    assert len(lines) == 15
    assert lines[-1].split()[:2] == ["U4", "paralysis"] and lines[-1].split()[3] == "1.6667"


def test_asymmetry_files(files):
    r = invoke("asymmetry", str(files["tuned"]), str(files["q125"]), str(files["two"]),
               "--json")
    assert r.exit_code == 0, r.output
    rows = json.loads(r.stdout)
    assert [row["file"] for row in rows] == ["params.toml", "q125.toml", "two.toml"]
    assert rows[0]["Q_ap"] == pytest.approx(1.849, abs=0.0015)  # N2, Table 5.1
    assert rows[1]["Q_lr"] == pytest.approx(1.25) and rows[1]["Q_ap"] == pytest.approx(1.0)
    assert rows[2]["Qm_lr"] == pytest.approx(1.25) and rows[2]["Q_ap"] == 1.0  # n = 1


def test_asymmetry_bad_input(files):
    r = invoke("asymmetry", str(files["bad"]))
    assert r.exit_code == 2
    assert "bad.toml" in r.stderr and "m" in r.stderr and r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1
    r = invoke("asymmetry", "--subjects", str(files["q125"]))
    assert r.exit_code == 2 and "not both" in r.stderr
    r = invoke("asymmetry", str(files["dir"] / "missing.toml"))
    assert r.exit_code == 2 and "missing.toml" in r.stderr


def test_classify_subject_json():
    r = invoke("classify", "--subject", "U4", "--json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert set(doc) >= {"label", "Q_lr", "Q_ap", "confidence", "probabilities"}
    assert doc["label"] == "paralysis" and doc["confidence"] > 0.99
    assert doc["Q_lr"] == pytest.approx(1.667, abs=0.0015)
    assert list(doc["probabilities"]) == ["healthy", "nodule", "polyp", "paralysis"]
    assert sum(doc["probabilities"].values()) == pytest.approx(1.0)
    assert doc["confidence"] == max(doc["probabilities"].values())


def test_classify_files_and_subjects_give_a_list(files):
    r = invoke("classify", str(files["tuned"]), str(files["q125"]), "--subject", "H1",
               "--json")
    assert r.exit_code == 0, r.output
    docs = json.loads(r.stdout)
    assert [d["input"] for d in docs] == ["params.toml", "q125.toml", "H1"]
    clf = default_classifier()
    want = clf.predict(np.array([d["Q_lr"] for d in docs]), np.array([d["Q_ap"] for d in docs]))
    assert [d["label"] for d in docs] == list(want.labels)
    assert docs[1]["label"] == "paralysis"  # Q = 1.25 left/right, symmetric a/p
    assert docs[2]["label"] == "healthy"
    text = invoke("classify", "--subject", "U4").stdout
    assert "paralysis" in text and "(1.667, 1.013)" in text


def test_classify_points_csv_and_training_additions(files, tmp_path):
    pts = tmp_path / "pts.csv"
    pts.write_text("name,Q_lr,Q_ap\na,1.0,1.0\nb,1.05,1.8\nc,1.72,1.9\n")
    r = invoke("classify", "--points", str(pts), "--json")
    assert r.exit_code == 0, r.output
    assert [d["label"] for d in json.loads(r.stdout)] == ["healthy", "nodule", "polyp"]
    train = tmp_path / "train.csv"
    train.write_text("Q_lr,Q_ap,label\n1.70,1.90,other\n1.75,1.85,other\n1.72,1.95,other\n")
    r = invoke("classify", "--points", str(pts), "--train-points", str(train),
               "--train", f"{files['q125']}=paralysis", "--json")
    assert r.exit_code == 0, r.output
    docs = json.loads(r.stdout)
    assert docs[2]["label"] == "other" and "other" in docs[2]["probabilities"]


def test_classify_leave_one_out_report():
    r = invoke("classify", "--loo", "--json")
    assert r.exit_code == 0, r.output
    loo = json.loads(r.stdout)["leave_one_out"]
    assert loo["n_points"] == 14 and loo["accuracy"] == pytest.approx(10 / 14)
    text = invoke("classify", "--loo").stdout
    assert "leave-one-out accuracy 0.714 (10/14)" in text


def test_classify_bad_input(files, tmp_path):
    r = invoke("classify")
    assert r.exit_code == 2 and "--subject" in r.stderr
    r = invoke("classify", "--subject", "X9")
    assert r.exit_code == 2 and "X9" in r.stderr
    bad = tmp_path / "bad.csv"
    bad.write_text("Q_lr,Q_ap\n1.1,0.2\n")
    r = invoke("classify", "--points", str(bad))
    assert r.exit_code == 2 and r.stdout == ""
    assert "bad.csv: row 2 column 'Q_ap'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = invoke("classify", "--subject", "H1", "--train", str(files["q125"]))
    assert r.exit_code == 2 and "FILE.toml=LABEL" in r.stderr
    r = invoke("classify", str(files["bad"]))
    assert r.exit_code == 2 and "bad.toml" in r.stderr
