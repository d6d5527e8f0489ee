"""`vfensemble asymmetry` and `vfensemble classify` through Typer's CliRunner."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from vfensemble.cli import app
from vfensemble.model.params import DATASETS, apply_q, nominal, subject, to_toml
from vfensemble.plane.classify import default_classifier

runner = CliRunner()
ENV = {"COLUMNS": "120"}
TABLE = pd.read_csv(DATASETS / "wei2012" / "table_5_1.csv").set_index("subject")


def invoke(*args: str):
    if args and args[0] == "classify" and "--out" not in args:
        # classify writes classification.rrd: into a temporary folder, not the checkout.
        args = (*args, "--out", str(OUT))
    return runner.invoke(app, list(args), env=ENV)


OUT = None


@pytest.fixture(autouse=True, scope="module")
def _classify_out(tmp_path_factory):
    global OUT
    OUT = tmp_path_factory.mktemp("classify-out")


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
    # Inputs are named by their path as given (two tune results are both params.toml).
    assert [d["input"] for d in docs] == [str(files["tuned"]), str(files["q125"]), "H1"]
    assert all(d["extrapolated"] is False and d["notes"] == [] for d in docs)
    assert docs[0]["reached_tolerances"] is None  # no report.json beside it
    clf = default_classifier()
    want = clf.predict(np.array([d["Q_lr"] for d in docs]), np.array([d["Q_ap"] for d in docs]))
    assert [d["label"] for d in docs] == list(want.labels)
    assert docs[1]["label"] == "paralysis"  # Q = 1.25 left/right, symmetric a/p
    assert docs[2]["label"] == "healthy"
    text = invoke("classify", "--subject", "U4").stdout
    assert "paralysis" in text and "(1.667, 1.013)" in text
    assert text.strip().splitlines()[-1] == f"wrote {OUT / 'classification.rrd'}"


def test_classify_all_subjects():
    r = invoke("classify", "--subjects", "--json")
    assert r.exit_code == 0, r.output
    docs = json.loads(r.stdout)
    assert [d["input"] for d in docs] == list(TABLE.index)
    clf = default_classifier()
    assert [d["label"] for d in docs] == list(clf.predict(clf.train_q_lr, clf.train_q_ap).labels)
    # The training points are inside their own span.
    assert not any(d["extrapolated"] for d in docs)
    r = invoke("classify", "--subjects", "--subject", "H1")
    assert r.exit_code == 2 and "not both" in r.stderr


def test_classify_says_when_it_extrapolates(tmp_path):
    pts = tmp_path / "pts.csv"
    # Q_ap 3.0 where the subjects reach 1.849; (1.6, 1.8) within both ranges but outside
    # the subjects' convex hull (no subject has large asymmetry in both directions).
    # Less asymmetry than a subject in one direction is no extrapolation: (1, 1), (1.25, 1).
    pts.write_text("name,Q_lr,Q_ap\nfar,1.0,3.0\ncorner,1.6,1.8\nnear,1.1,1.2\n"
                   "sym,1.0,1.0\nlr,1.25,1.0\n")
    docs = json.loads(invoke("classify", "--points", str(pts), "--json").stdout)
    assert [d["extrapolated"] for d in docs] == [True, True, False, False, False]
    assert "Q_ap 3.000 is beyond the 1.000-1.849" in docs[0]["notes"][0]
    assert "convex hull" in docs[1]["notes"][0] and docs[2]["notes"] == []
    lines = invoke("classify", "--points", str(pts)).stdout.splitlines()
    far = next(ln for ln in lines if ln.startswith("far "))
    # The tails' confidence is not printed as if it meant something.
    assert far.split()[2:] == ["(1.000,", "3.000)", "extrapolated"]
    assert any(ln.startswith("note: far: extrapolated: Q_ap 3.000") for ln in lines)


def _tune_result(d, ps, reached: bool, stage: str = "final", q=None):
    from vfensemble.plane.asymmetry import asymmetry_factors

    d.mkdir()
    (d / "params.toml").write_text(to_toml(ps, info={"stage": stage, "objective": 0.3}))
    qf = asymmetry_factors(ps) if q is None else {"Q_lr": q[0], "Q_ap": q[1]}
    (d / "report.json").write_text(json.dumps({
        "final": {"reached_tolerances": reached, "f_err_hz": 3.2, "h_err_max_cm": 0.011,
                  "A_err_max_cm": 0.004},
        "tolerances": {"f_hz": 1.0, "h_cm": 0.005, "A_cm": 0.005},
        "Q_lr": float(qf["Q_lr"]), "Q_ap": float(qf["Q_ap"])}))
    return d / "params.toml"


def test_classify_says_when_a_tuned_set_missed_its_tolerances(tmp_path):
    bad = _tune_result(tmp_path / "bad", subject("P2"), reached=False)
    good = _tune_result(tmp_path / "good", subject("P2"), reached=True)
    stale = _tune_result(tmp_path / "stale", subject("P2"), reached=True, stage="global",
                         q=(1.5, 1.5))
    docs = json.loads(invoke("classify", str(bad), str(good), str(stale), "--json").stdout)
    assert [d["reached_tolerances"] for d in docs] == [False, True, None]
    assert "did not meet its tolerances (f0 error +3.2 Hz, tolerance 1" in docs[0]["notes"][0]
    assert docs[1]["notes"] == []
    assert "interrupted" in docs[2]["notes"][0] and "another set" in docs[2]["notes"][1]
    text = invoke("classify", str(bad)).stdout
    assert "0.825  tolerances not met" in text and f"note: {bad}: the tuned set" in text


def test_classification_recording(files):
    from vfensemble.recording import read_recording

    out = OUT / "rec"
    r = invoke("classify", str(files["tuned"]), "--subject", "U4", "--out", str(out))
    assert r.exit_code == 0, r.output
    rec = read_recording(out / "classification.rrd")
    for entity in ("/plane/classes", "/plane/classes/regions", "/plane/classes/legend",
                   "/plane/overlay/boundaries", "/plane/overlay/span",
                   "/plane/overlay/training", "/plane/overlay/frame/ticks", "/plane/inputs",
                   "/results"):
        assert entity in rec, entity

    def first(entity, column):
        b = next(b for b in rec[entity] if column in b.schema.names)
        return b.column(column).to_pylist()[0]

    labels = first("/plane/inputs/labels", "Points3D:labels")
    assert labels[0].startswith(f"{files['tuned']}: nodule") and labels[1].startswith("U4:")
    # In Q coordinates: U4 at (1.667, 1.013), just above the cells (z > 0).
    assert first("/plane/inputs", "Points3D:positions")[1][:2] == pytest.approx(
        [1.6667, 1.0132], abs=1e-3)
    p = [first("/plane/inputs", f"p_{c}")[1] for c in ("healthy", "nodule", "polyp",
                                                        "paralysis")]
    assert sum(p) == pytest.approx(1.0) and max(p) == p[3]
    assert len(first("/plane/classes/regions", "Boxes3D:class_ids")) == 120 * 120
    assert "U4" in str(first("/results", "TextDocument:text"))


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
