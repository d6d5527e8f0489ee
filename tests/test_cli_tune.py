"""`vfensemble tune`: outputs, recording, BAGLS clip, bad input."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from vfensemble.cli import app
from vfensemble.model.params import load_toml
from vfensemble.recording import read_recording, read_scalars
from vfensemble.tuning.twins import SYNTHETIC_DIR

ENV = {"COLUMNS": "120"}
H1 = str(SYNTHETIC_DIR / "H1.csv")


def invoke(*args):
    return CliRunner().invoke(app, ["tune", *map(str, args)], env=ENV)


@pytest.fixture(scope="module")
def h1_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune_h1")
    res = invoke(H1, "--method", "thesis", "--no-region", "--out", out)
    assert res.exit_code == 0, res.output
    return out, res.stdout


def test_writes_params_report_and_recording(h1_out):
    out, stdout = h1_out
    # --method thesis: no data-driven start unless asked for.
    assert json.loads((out / "report.json").read_text())["stages"][0]["name"] != "start"
    assert {p.name for p in out.iterdir()} == {"params.toml", "report.json", "report.md",
                                               "tuning.rrd"}
    rep = json.loads((out / "report.json").read_text())
    f = rep["final"]
    for key in ("f_err_hz", "h_err_max_cm", "A_err_max_cm"):
        assert np.isfinite(f[key])
    assert len(f["h_err_cm"]) == 6 and len(f["A_err_cm"]) == 6
    assert abs(f["f_err_hz"]) <= 1.0 and f["h_err_max_cm"] <= 0.01
    assert rep["members_evaluated"] == sum(s["members"] for s in rep["stages"])
    assert rep["Q_lr"] >= 1.0 and rep["Q_ap"] >= 1.0 and "uncertainty" in rep
    sides = rep["fold_sides"]
    # Q_lr is the larger of the two ratios, whichever fold is larger.
    assert rep["Q_lr"] == pytest.approx(max(max(v, 1 / v) for v in sides.values()), rel=1e-9)
    ps = load_toml(out / "params.toml")
    assert ps.n == 3
    assert "factor_m" in (out / "params.toml").read_text()
    assert "tolerances met" in stdout
    assert "## Asymmetry" in (out / "report.md").read_text()


def test_recording_reads_back(h1_out):
    out, _ = h1_out
    rrd = out / "tuning.rrd"
    entities = read_recording(rrd)
    for e in ("/objective", "/traces/left_ventral", "/spectra/right_dorsal", "/report"):
        assert e in entities
    rep = json.loads((out / "report.json").read_text())
    _, obj = read_scalars(rrd, "objective")
    assert obj.shape[1] == 2
    assert np.all(np.diff(obj[:, 1]) <= 1e-12)  # best so far never rises
    _, tr = read_scalars(rrd, "traces/left_medial")
    assert tr.shape[1] == 2 and np.isfinite(tr).all()
    assert obj.shape[0] > 1 and obj[-1, 1] <= rep["final"]["objective"] * 1.0001 + 1e3


@pytest.fixture(scope="module")
def bagls_wave(tmp_path_factory):
    out = tmp_path_factory.mktemp("bagls")
    res = CliRunner().invoke(app, ["extract", "datasets/bagls/clip0.mp4", "--out", str(out)],
                             env=ENV)
    assert res.exit_code == 0, res.output
    side = json.loads((out / "waveforms.json").read_text())
    # Stated scale: a glottal length of 1.2 cm over the extracted axis length in pixels.
    return out / "waveforms.csv", 1.2 / side["axis"]["length_px"]


def test_bagls_clip_tunes_with_a_wider_uncertainty(bagls_wave, tmp_path):
    wave, px_cm = bagls_wave
    res = invoke(wave, "--cm-per-px", px_cm, "--method", "global", "--budget", 97, "--seed", 3,
                 "--no-region", "--out", tmp_path / "b")
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "b" / "report.json").read_text())
    assert rep["short_clip"] is True and "short clip" in res.stdout
    assert rep["members_evaluated"] <= 97
    twin = invoke(H1, "--method", "global", "--budget", 97, "--seed", 3, "--no-region",
                  "--out", tmp_path / "t")
    assert twin.exit_code == 0, twin.output
    rep_t = json.loads((tmp_path / "t" / "report.json").read_text())

    ub, ut = rep["uncertainty"], rep_t["uncertainty"]
    # The short clip's numbers move more under one pixel of noise: its noise floor, which
    # widens the near-optimal set, is far above the 256 ms twin's (measured 10.6 vs 0.57).
    assert ub["noise_objective"] > 5 * ut["noise_objective"] > 0
    for u in (ub, ut):
        assert u["members"] >= 1
        assert u["threshold"] >= u["best_objective"] * 1.05 + u["noise_objective"]


def test_pixel_waveform_without_a_scale_is_refused(bagls_wave, tmp_path):
    wave, _ = bagls_wave
    res = invoke(wave, "--out", tmp_path / "x")
    assert res.exit_code == 2
    assert len(res.stderr.strip().splitlines()) == 1
    # The error says how to choose a scale: the glottal length extract measured, in px.
    length = json.loads(wave.with_suffix(".json").read_text())["axis"]["length_px"]
    assert "--cm-per-px" in res.stderr and f"{length:.1f} px" in res.stderr
    assert not (tmp_path / "x").exists()
    both = invoke(wave, "--cm-per-px", 0.01, "--px-cm", 0.01, "--out", tmp_path / "x")
    assert both.exit_code == 2 and "--px-cm is its old name" in both.stderr


def test_pixel_waveform_takes_the_scale_from_its_sidecar(bagls_wave, tmp_path):
    import shutil

    from vfensemble.cli.tune import load_target
    from vfensemble.waveform import read_waveform

    wave, _ = bagls_wave
    shutil.copy(wave, tmp_path / "w.csv")
    side = json.loads(wave.with_suffix(".json").read_text())
    side["calibration"] = {"cm_per_px": 0.004, "source": "--cm-per-px"}
    (tmp_path / "w.json").write_text(json.dumps(side))
    px = read_waveform(tmp_path / "w.csv")
    cm = load_target(tmp_path / "w.csv", None)
    assert px.units == "px" and cm.units == "cm"
    np.testing.assert_allclose(cm.data, px.data * 0.004)
    alias = invoke(tmp_path / "w.csv", "--px-cm", 0, "--out", tmp_path / "o")  # old name
    assert alias.exit_code == 2 and "'--px-cm': 0 is outside the allowed range" in alias.stderr


def test_old_px_cm_name_still_sets_the_scale(bagls_wave, tmp_path, monkeypatch):
    import vfensemble.cli.tune as tune_cli

    seen = {}
    monkeypatch.setattr(tune_cli, "run", lambda target, *a, **k: seen.update(t=target))
    wave, _ = bagls_wave
    res = invoke(wave, "--px-cm", 0.005, "--out", tmp_path / "o")
    assert res.exit_code == 0, res.output
    assert res.stderr.strip().splitlines() == [
        "warning: --px-cm is now called --cm-per-px (the old name goes in the next release)"]
    assert seen["t"].units == "cm"
    assert seen["t"].meta["calibration"] == {"cm_per_px": 0.005, "source": "tune --cm-per-px"}


@pytest.mark.parametrize("args, needle", [
    (["--budget", "0"], "--budget"),
    (["--starts", "0"], "--starts"),
    (["--time-weight", "0"], "--time-weight"),
    (["--tol-f", "0"], "'--tol-f': 0 is outside"),
    (["--tol-h", "-1"], "'--tol-h': -1 is outside"),
    (["--noise-px", "0"], "--noise-px"),
    (["--noise-px", "nan"], "--noise-px"),
    (["--noise-cm", "-0.1"], "--noise-cm"),
    (["--level", "1"], "--level"),
    (["--level", "0"], "--level"),
    (["--start", "missing.toml"], "missing.toml"),
])
def test_bad_options_one_line_exit_2_nothing_written(tmp_path, args, needle):
    res = invoke(H1, *args, "--out", tmp_path / "o")
    assert res.exit_code == 2, res.output
    assert needle in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_bad_waveform_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.csv"
    shutil.copy(H1, bad)
    text = bad.read_text().splitlines()
    text[5] = text[5].replace(text[5].split(",")[2], "nan", 1)
    bad.write_text("\n".join(text) + "\n")
    res = invoke(bad, "--out", tmp_path / "o")
    assert res.exit_code == 2
    assert "bad.csv" in res.stderr and "row" in res.stderr


def test_interrupt_leaves_the_best_set_so_far(tmp_path, monkeypatch):
    import vfensemble.tuning.report as report

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "finish", interrupted)
    res = invoke(H1, "--method", "thesis", "--no-region", "--out", tmp_path / "o")
    assert res.exit_code == 130
    ps = load_toml(tmp_path / "o" / "params.toml")
    assert "coarse" in (tmp_path / "o" / "params.toml").read_text() or \
        "fine" in (tmp_path / "o" / "params.toml").read_text()
    assert ps.n == 3
    assert not (tmp_path / "o" / "report.json").exists()


CAL = "vfensemble/data/synthetic/calibration/C_paralysis_1.csv"
SMALL_REGION = ("--region-method", "profile", "--region-grid", 2, "--region-iterations", 1)


@pytest.fixture(scope="module")
def region_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune_region")
    res = invoke(CAL, "--subject", "H1", "--method", "global", "--budget", 40,
                 *SMALL_REGION, "--noise-px", 1, "--out", out)
    assert res.exit_code == 0, res.output
    return out, res.stdout


def test_region_leads_the_report_and_is_written(region_out):
    import pyarrow.parquet as pq

    out, stdout = region_out
    assert {"params.toml", "parsimonious.toml", "region.parquet"} <= {p.name for p in
                                                                      out.iterdir()}
    rep = json.loads((out / "report.json").read_text())
    reg = rep["asymmetry_region"]
    assert reg["level"] == 0.95 and reg["complete"] is True
    assert reg["noise_cm"] == pytest.approx(1.2 / 256) and "--noise-px" in reg["noise_source"]
    gof = reg["goodness_of_fit"]  # a given noise: is the best fit as good as it allows?
    assert gof["dof"] > 1000 and 0.0 <= gof["p_value"] <= 1.0
    assert rep["point"]["delta_chi2_judged"] <= reg["threshold_1d"]
    assert rep["point"]["delta_chi2"] <= reg["threshold_1d"] + reg["optimizer_shortfall_chi2"]
    assert set(rep["class_probabilities"]) == {"healthy", "nodule", "polyp", "paralysis"}
    assert sum(rep["class_probabilities"].values()) == pytest.approx(1.0)
    assert rep["Q_lr"] == rep["point"]["Q_lr"] and "best_fit" in rep
    table = pq.read_table(out / "region.parquet")
    assert table.schema.metadata[b"complete"] == b"true"
    assert table.num_rows == reg["grid_points"] and all(table.column("complete").to_pylist())
    # With a region and no --method thesis, the tune begins at the data-driven start.
    assert rep["stages"][0]["name"] == "start"
    # The region leads: the printed summary and report.md start with it.
    assert stdout.splitlines()[1].startswith("Region at level 0.95")
    md = (out / "report.md").read_text()
    assert md.index("Region at level") < md.index("| stage |")
    entities = read_recording(out / "tuning.rrd")
    assert "/region/plane/grid" in entities and "/region/profile_Q_lr/profile" in entities


def test_noise_px_needs_a_stated_scale(tmp_path):
    bad = tmp_path / "w.csv"
    shutil.copy(H1, bad)
    side = json.loads((SYNTHETIC_DIR / "H1.json").read_text())
    side.pop("pixel_cm", None)
    (tmp_path / "w.json").write_text(json.dumps(side))
    res = invoke(bad, "--noise-px", 1, "--out", tmp_path / "o")
    assert res.exit_code == 2 and "--noise-px" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and not (tmp_path / "o").exists()


def test_interrupted_region_leaves_its_points_marked_incomplete(tmp_path, monkeypatch):
    import pyarrow.parquet as pq

    import vfensemble.cli.tune as cli_tune

    original = cli_tune.write_region

    def once_then_interrupt(path, reg):
        original(path, reg)
        raise KeyboardInterrupt

    monkeypatch.setattr(cli_tune, "write_region", once_then_interrupt)
    res = invoke(CAL, "--subject", "H1", "--method", "global", "--budget", 20, *SMALL_REGION,
                 "--out", tmp_path / "o")
    assert res.exit_code == 130
    table = pq.read_table(tmp_path / "o" / "region.parquet")
    assert table.schema.metadata[b"complete"] == b"false"
    assert not any(table.column("complete").to_pylist())
    assert (tmp_path / "o" / "params.toml").exists()
    assert not (tmp_path / "o" / "report.json").exists()


def test_classify_tuned_prints_the_region_probabilities(region_out, h1_out):
    out, _ = region_out
    rep = json.loads((out / "report.json").read_text())
    res = CliRunner().invoke(app, ["classify", "--tuned", str(out), "--json"], env=ENV)
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["class_probabilities"] == rep["class_probabilities"]
    assert doc["region"]["Q_lr"] == rep["asymmetry_region"]["Q_lr"]
    text = CliRunner().invoke(app, ["classify", "--tuned", str(out)], env=ENV).stdout
    assert "region at level 0.95" in text and "paralysis" in text
    # A folder tuned with --no-region has no region to read.
    bad = CliRunner().invoke(app, ["classify", "--tuned", str(h1_out[0])], env=ENV)
    assert bad.exit_code == 2 and "no asymmetry_region" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


def test_map_overlay_draws_tuned_regions_and_refuses_a_folder_without_one(
        region_out, h1_out, tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('name = "ov"\nbase = "nominal"\nduration_ms = 60.0\ntail_ms = 30.0\n'
                    'shard_members = 4\n[[axes]]\nkey = "Q_R"\nvalues = [0.9, 1.0]\n')
    sweep = CliRunner().invoke(app, ["sweep", str(spec), "--out", str(tmp_path / "sw")],
                               env=ENV)
    assert sweep.exit_code == 0, sweep.output
    res = CliRunner().invoke(app, ["map", str(tmp_path / "sw"), "--overlay", str(region_out[0]),
                                   "--out", str(tmp_path / "m")], env=ENV)
    assert res.exit_code == 0, res.output
    assert f"overlay {region_out[0]}: Q_lr [" in res.stdout
    assert (tmp_path / "m" / "map.png").stat().st_size > 0
    rec = read_recording(tmp_path / "m" / "map.rrd")
    assert {"/plane/overlay/tuned/0/hull", "/plane/overlay/tuned/0/point"} <= set(rec)
    label = [b.column("Points3D:labels").to_pylist()[0] for b in rec["/plane/overlay/tuned/0/point"]
             if "Points3D:labels" in b.schema.names][0]
    assert label == [region_out[0].name]
    bad = CliRunner().invoke(app, ["map", str(tmp_path / "sw"), "--overlay", str(h1_out[0]),
                                   "--out", str(tmp_path / "m2")], env=ENV)
    assert bad.exit_code == 2 and "--overlay" in bad.stderr and "no asymmetry_region" in \
        bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and not (tmp_path / "m2").exists()


# The posterior answers by default (docs/posterior.md); the profile region where the
# estimator does not support the waveform.
POST_CAL = str(SYNTHETIC_DIR / "calibration" / "C_paralysis_1.csv")


@pytest.fixture(scope="module")
def post_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune_post") / "o"
    res = invoke(POST_CAL, "--subject", "H1", "--method", "thesis", "--out", out)
    assert res.exit_code == 0, res.output
    return out, res.stdout


def test_tune_leads_with_the_posterior(post_out):
    import pyarrow.parquet as pq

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
    assert post["prior"].startswith("population_perfold (") and post["estimator"] == (
        "population_perfold") and post["predictive_check"]["passed"] is True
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
    entities = read_recording(out / "tuning.rrd")
    assert "/posterior/plane/draws" in entities and "/region/plane/grid" not in entities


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
    from vfensemble.waveform import read_waveform, write_waveform

    wf = read_waveform(POST_CAL)
    wf.fs_hz = 10000.0  # neither estimator's (2000 Hz; 3000-8000 Hz for 30-frame clips)
    wf.time_ms = wf.time_ms / 5.0
    write_waveform(wf, tmp_path, "fast", parquet=False)
    res = invoke(tmp_path / "fast.csv", "--subject", "H1", "--method", "thesis",
                 "--region-grid", 2, "--region-iterations", 1, "--noise-px", 1,
                 "--out", tmp_path / "o")
    assert res.exit_code == 0, res.output
    assert ("posterior: refused (" in res.stdout and "frame rate 10000 Hz" in res.stdout
            and "3000-8000 Hz with 30 frames or more (clip30_perfold)" in res.stdout
            and "the profile region answers" in res.stdout)
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["posterior"]["predictive_check"]["passed"] is False
    assert "asymmetry_region" in rep


def test_the_prior_option_answers_under_the_second_prior(tmp_path):
    from vfensemble.cli.tune import PriorName
    from vfensemble.posterior.api import PRIORS

    assert tuple(p.value for p in PriorName) == PRIORS  # every shipped prior, default first
    res = invoke(POST_CAL, "--subject", "H1", "--method", "thesis", "--prior",
                 "population", "--noise-px", 1, "--out", tmp_path / "o")
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    # The summary names the prior where it is not the default.
    assert lines[1] == "  prior population (vfensemble/data/priors/population.toml)"
    assert lines[2].startswith("  posterior 50% region: Q_lr [")
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["posterior"]["estimator"] == "population"
    assert rep["posterior"]["prior"].startswith("population (")
    bad = invoke(POST_CAL, "--prior", "perfold", "--out", tmp_path / "b")
    assert bad.exit_code == 2 and "'--prior'" in bad.stderr
    assert not (tmp_path / "b").exists()


def test_region_method_both_prints_and_draws_the_two_side_by_side(tmp_path):
    import pyarrow.parquet as pq

    res = invoke(POST_CAL, "--subject", "H1", "--method", "thesis", "--region-method", "both",
                 "--region-grid", 2, "--region-iterations", 1, "--noise-px", 1,
                 "--out", tmp_path / "o")
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    assert lines[1].startswith("  posterior 50% region: Q_lr [")
    assert any(ln.startswith("Region at level 0.95") for ln in lines[4:])
    out = tmp_path / "o"
    rep = json.loads((out / "report.json").read_text())
    assert "posterior" in rep and "asymmetry_region" in rep
    assert pq.read_table(out / "posterior.parquet").column_names[:2] == ["Q_lr", "Q_ap"]
    assert "profile" in pq.read_table(out / "region.parquet").column_names
    entities = read_recording(out / "tuning.rrd")
    assert "/posterior/plane/draws" in entities and "/region/plane/grid" in entities
    assert "posterior.parquet" in lines[-1]


def test_a_short_waveform_no_estimator_supports_is_still_refused(tmp_path):
    """Less than one cycle at a frame rate no estimator was trained for: no fit, and the
    posterior cannot read it either (bad input, not a clip the plane cannot be read from):
    refused in one line naming both, exit 2, nothing written."""
    from vfensemble.waveform import read_waveform, write_waveform

    wf = read_waveform(POST_CAL)
    t = np.arange(30) / 10000.0  # 3 ms at 10000 frames/s: half a cycle of 166 Hz
    opening = 0.05 * (1.0 + np.sin(2 * np.pi * 166.0 * t))[:, None]
    wf.data = opening * np.array([-1.0, -1.0, -1.0, 1.0, 1.0, 1.0])
    wf.time_ms, wf.fs_hz = t * 1000.0, 10000.0
    write_waveform(wf, tmp_path, "short", parquet=False)
    res = invoke(tmp_path / "short.csv", "--out", tmp_path / "o")
    assert res.exit_code == 2, res.output
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1 and "fewer than 1 cycles" in err
    assert "the posterior cannot answer" in err and "frame rate 10000 Hz" in err
    assert not (tmp_path / "o").exists()


def test_too_few_samples_to_fit_are_refused_in_one_line(tmp_path):
    """10 samples at 4000 frames/s (2.5 ms, one cycle of 400 Hz): too few to align a
    model and hold the window's f0 (it was an internal error, exit 1): refused in one line
    naming the samples and what a fit needs, and why the posterior cannot answer (30
    frames or more), exit 2."""
    from vfensemble.waveform import read_waveform, write_waveform

    wf = read_waveform(POST_CAL)
    t = np.arange(10) / 4000.0
    wf.data = 0.05 * (1.0 + np.sin(2 * np.pi * 400.0 * t))[:, None] * np.array(
        [-1.0, -1.0, -1.0, 1.0, 1.0, 1.0])
    wf.time_ms, wf.fs_hz = t * 1000.0, 4000.0
    write_waveform(wf, tmp_path, "ten", parquet=False)
    res = invoke(tmp_path / "ten.csv", "--out", tmp_path / "o")
    assert res.exit_code == 2, res.output
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1
    assert "10 samples (2.5 ms); a fit needs at least 16" in err and "30 frames" in err
