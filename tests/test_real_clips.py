"""Real clinical clips through the chain (extract -> analyze -> tune -> classify --tuned): a
glottis that stays open is not refused, a clip of one cycle or less says what it cannot
give, a channel whose f0 disagrees with the glottal gap's is flagged instead of printed as
a measurement, and tune answers with the clip posterior (`clip30_perfold`), saying when 30 frames
cannot separate the classes, or, where its check fails and nothing else answers, that the
plane cannot be read from the clip (the population prior answers). Six clips of the
project's BAGLS clip set (datasets/bagls_clips/README.md)."""

import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vfensemble.cli import app
from vfensemble.recording import read_recording

CLIPS = Path(__file__).resolve().parents[1] / "datasets" / "bagls_clips"
ENV = {"COLUMNS": "200"}


@pytest.fixture(scope="module")
def analysed(tmp_path_factory):
    """extract then analyze each clip: {clip: (extract result, analyze result, features)}."""
    base = tmp_path_factory.mktemp("real")
    out = {}
    for clip in ("clip365", "clip373", "clip279", "clip382"):
        ex = CliRunner().invoke(app, ["extract", str(CLIPS / f"{clip}.mp4"), "--out",
                                      str(base / clip)], env=ENV)
        assert ex.exit_code == 0, (clip, ex.output)
        an = CliRunner().invoke(app, ["analyze", str(base / clip / "waveforms.csv"), "--out",
                                      str(base / clip)], env=ENV)
        assert an.exit_code == 0, (clip, an.output)
        out[clip] = (ex, an, json.loads((base / clip / "features.json").read_text()))
    return out


@pytest.fixture(scope="module")
def chained(analysed, tmp_path_factory):
    """tune (a small budget: the clip posterior answers, not the fit) then classify --tuned,
    on the healthy clip373 (1.09 cycles) and clip365 (0.37 cycles: no fit) and on clip279
    (muscle tension dysphonia): {clip: (tune result, report.json, classify result)}."""
    base = tmp_path_factory.mktemp("chain")
    out = {}
    for clip in ("clip373", "clip365", "clip279"):
        wave = Path(analysed[clip][2]["file"])  # the waveforms.csv analyze read
        # BAGLS gives no calibration: the glottal length taken as 1.5 cm (as
        # benchmarks/real_clips.py does); the clip posterior reads no absolute size.
        axis = json.loads(wave.with_suffix(".json").read_text())["axis"]
        tu = CliRunner().invoke(app, ["tune", str(wave), "--budget", "30", "--cm-per-px",
                                      f"{1.5 / axis['length_px']:.6g}", "--out",
                                      str(base / clip)], env=ENV)
        assert tu.exit_code == 0, (clip, tu.output)
        cl = CliRunner().invoke(app, ["classify", "--tuned", str(base / clip)], env=ENV)
        assert cl.exit_code == 0, (clip, cl.output)
        out[clip] = (tu, json.loads((base / clip / "report.json").read_text()), cl)
    return out


def _probabilities(text):
    pairs = re.findall(r"(healthy|nodule|polyp|paralysis) ([01]\.\d+)", text)
    return {k: float(v) for k, v in pairs}


def test_the_whole_chain_answers_with_the_clip_posterior(chained):
    """Each clip goes through tune and classify --tuned; the clip posterior answers (its
    check passes, no profile region), classify reads its 95 % region and probabilities,
    which sum to 1; no healthy clip gets a pathology above 0.8 (a false alarm)."""
    for clip, (_, rep, cl) in chained.items():
        post = rep["posterior"]
        assert post["estimator"] == "clip30_perfold", post.get("estimator")
        assert post["predictive_check"]["passed"] and "asymmetry_region" not in rep
        probs = _probabilities(cl.stdout)
        assert set(probs) == {"healthy", "nodule", "polyp", "paralysis"}, cl.stdout
        assert sum(probs.values()) == pytest.approx(1.0, abs=0.01)
        r95 = post["regions"]["0.95"]
        assert f"Q_lr [{r95['Q_lr'][0]:.3f}, {r95['Q_lr'][1]:.3f}]" in cl.stdout
        if clip != "clip279":  # the clinic calls clip373 and clip365 healthy
            assert max(p for k, p in probs.items() if k != "healthy") <= 0.8, (clip, probs)


def test_a_clip_that_cannot_separate_the_classes_says_so(chained):
    """Where the posterior's class probabilities hold little information
    (`separates_classes` false), tune's summary and classify --tuned say the clip cannot
    separate the classes, and the probabilities stay near the population's base rates
    (none above 0.6)."""
    said = 0
    for clip, (tu, rep, cl) in chained.items():
        post = rep["posterior"]
        if post["separates_classes"] is False:
            said += 1
            assert "cannot separate the classes" in tu.stdout, (clip, tu.stdout)
            assert "cannot separate the classes" in cl.stdout, (clip, cl.stdout)
            assert max(post["class_probabilities"].values()) < 0.6
    assert said >= 1  # clip279 and clip373 at least (class information 0.03 and below)


def test_a_clip_of_less_than_one_cycle_is_answered_by_the_posterior_alone(chained):
    """clip365 holds 0.37 cycles: no model f0 to fit, so no tuned set (no params.toml), but
    the clip posterior reads the clip's shape and answers; report.json says why no fit was
    made, and classify --tuned reads its region as for any tune folder."""
    tu, rep, cl = chained["clip365"]
    assert "no fit (rows 1-30: the total glottal gap holds fewer than 1 cycles" in tu.stdout
    assert "fewer than 1 cycles" in rep["fit"]["skipped"] and "stages" not in rep
    assert "region at level 0.95" in cl.stdout


def test_a_glottis_open_throughout_is_extracted(analysed):
    """clip365: a dark tilted slit in a dim image, open in every frame and barely moving
    (temporal contrast 0.95, under the vibrating-glottis 2): a dark opening, so extracted."""
    ex, _, feats = analysed["clip365"]
    assert ex.stdout.startswith("30 frames at 4000 Hz, 30 open")
    assert feats["short_clip"] and feats["units"] == "px"


def test_one_cycle_clip_is_analysed_with_flags(analysed):
    """clip373 (a healthy male voice): 1.09 cycles of the gap. f0 is given with the flag
    that fewer than 1.25 cycles may bias it; the channels' own fits hold fewer than 1.25
    cycles or disagree with the gap, so none is printed as a measurement."""
    _, an, feats = analysed["clip373"]
    assert 130 < feats["f0_hz"] < 160
    flags = feats["flags"]
    assert any(f.startswith("f0: the clip holds 1.09 cycles") for f in flags), flags
    assert any(f.startswith("left_ventral: f0 ") and "% from the glottal gap's" in f
               for f in flags), flags
    assert "flag: left_ventral" in an.stdout
    for name, ch in feats["channels"].items():
        assert ch["f0_hz"] is None and feats["unavailable"][f"{name}.f0_hz"]
    assert feats["agreement"]["channels"]["left_ventral"]["status"] == "disagrees"
    assert "fewer than 1.25 cycles" in feats["unavailable"]["left_medial.f0_hz"]


def test_disagreeing_channels_are_flagged_the_others_kept(analysed):
    """clip279 (muscle tension dysphonia, 320 Hz, 2.4 cycles): both ventral edges fit
    65 Hz, 80 % from the gap: flagged and null; the medial and dorsal ones agree within 5 %
    and are kept, and so is the medial left/right pair (within 5 % of each other)."""
    _, an, feats = analysed["clip279"]
    assert feats["f0_hz"] == pytest.approx(320, rel=0.03)
    agreement = feats["agreement"]
    for side in ("left", "right"):
        assert feats["channels"][f"{side}_ventral"]["f0_hz"] is None
        assert agreement["channels"][f"{side}_ventral"]["status"] == "disagrees"
        for seg in ("medial", "dorsal"):
            f = feats["channels"][f"{side}_{seg}"]["f0_hz"]
            assert f == pytest.approx(feats["f0_hz"], rel=0.05)
    assert agreement["medial_left_right"]["agrees"]
    assert sum(ln.startswith("flag: ") for ln in an.stdout.splitlines()) == 2


def test_a_gap_f0_no_edge_confirms_is_not_a_measurement(analysed):
    """clip382 (a small slit open throughout, barely moving: darkness 0.55, temporal
    contrast 1.29): extracted; the gap's fit lands at about 1390 Hz, where none of the six
    edges' own fits is (50-1297 Hz): f0 is unavailable with that reason, and so are the cycle
    metrics it would delimit."""
    ex, an, feats = analysed["clip382"]
    assert ex.stdout.startswith("30 frames at 4000 Hz, 30 open")
    assert feats["f0_hz"] is None and not feats["agreement"]["confirmed"]
    assert "no edge's own fit agrees with the glottal gap's" in feats["unavailable"]["f0_hz"]
    assert feats["cycles"] == 0 and feats["unavailable"]["cycle_metrics"]
    assert "f0 unavailable: no edge's own fit" in an.stdout


def test_any_camera_rate_gets_an_integration_step_that_divides_its_frame_period():
    """BAGLS clips are filmed at 3000-8000 frames/s; the default RK4 step (0.01 ms) divides
    the frame period at 2000, 4000 and 5000 frames/s only, so tune takes the largest step
    below it that does (a 3000 frames/s clip was refused: "dt_ms = 0.01 must divide the
    output period")."""
    from vfensemble.cli.tune import dividing_dt
    from vfensemble.run.simulate import step_plan

    for fs in (2000.0, 4000.0, 5000.0):
        assert dividing_dt(fs) is None
    for fs in (3000.0, 6000.0, 7000.0, 8000.0):
        dt = dividing_dt(fs)
        assert 0.009 < dt < 0.01
        step_plan(7.5, dt, fs)  # raises where the step does not divide the period


@pytest.fixture(scope="module")
def unreadable(tmp_path_factory):
    """extract, tune and classify --tuned on two healthy clips that `tune` once refused:
    clip88 (0.65 cycles: no fit; the clip posterior's predictive check is at its threshold,
    p about 0.01) and clip452 (edges that cross and coincide: the check fails and the
    profile region's best fit does not vibrate): {clip: (tune result, report.json,
    classify result, folder)}."""
    base = tmp_path_factory.mktemp("unread")
    out = {}
    for clip in ("clip88", "clip452"):
        ex = CliRunner().invoke(app, ["extract", str(CLIPS / f"{clip}.mp4"), "--out",
                                      str(base / clip)], env=ENV)
        assert ex.exit_code == 0, (clip, ex.output)
        wave = base / clip / "waveforms.csv"
        axis = json.loads(wave.with_suffix(".json").read_text())["axis"]
        folder = base / clip / "tune"
        tu = CliRunner().invoke(app, ["tune", str(wave), "--budget", "30", "--cm-per-px",
                                      f"{1.5 / axis['length_px']:.6g}", "--out",
                                      str(folder)], env=ENV)
        assert tu.exit_code == 0, (clip, tu.output)
        cl = CliRunner().invoke(app, ["classify", "--tuned", str(folder)], env=ENV)
        assert cl.exit_code == 0, (clip, cl.output)
        out[clip] = (tu, json.loads((folder / "report.json").read_text()), cl, folder)
    return out


def test_a_clip_the_plane_cannot_be_read_from_is_answered_by_the_population(unreadable):
    """Where the clip posterior's check fails and nothing else answers (clip452), tune exits
    0 and says that the plane cannot be read from the clip and why; its answer is the
    population prior (report.json's posterior block, method "prior"): the estimator's base
    rates as class probabilities, which cannot separate the classes, and the population's
    regions; classify --tuned reads it and says the same; no pathology reaches a false
    alarm."""
    from vfensemble.posterior.estimator import load_estimator

    base = load_estimator("clip30_perfold").meta["class_base_rates"]
    tu, rep, cl, folder = unreadable["clip452"]
    post = rep["posterior"]
    assert post["method"] == "prior" and post["estimator"] == "clip30_perfold", post
    assert ("best fit does not vibrate" in post["unreadable"]
            and "predictive check fails" in post["unreadable"])
    assert post["predictive_check"]["passed"] is False
    assert post["class_probabilities"] == pytest.approx(base)
    assert post["separates_classes"] is False and post["class_information"] == 0.0
    r50, r95 = post["regions"]["0.5"], post["regions"]["0.95"]
    assert r95["Q_lr"][0] <= r50["Q_lr"][0] <= r50["Q_lr"][1] <= r95["Q_lr"][1]
    assert r95["pieces"] and "asymmetry_region" not in rep
    for text in (tu.stdout, cl.stdout):
        assert "the plane cannot be read from this clip" in text, text
        assert "cannot separate the classes" in text, text
    assert "## Posterior: the plane cannot be read" in (folder / "report.md").read_text()
    probs = _probabilities(cl.stdout)
    assert probs == pytest.approx({k: round(v, 3) for k, v in base.items()}, abs=1e-9)
    assert max(p for k, p in probs.items() if k != "healthy") <= 0.8
    entities = read_recording(folder / "tuning.rrd")
    assert "/posterior/plane/draws" in entities and "/report" in entities


def test_a_clip_of_less_than_a_cycle_cannot_separate_the_classes(unreadable):
    """clip88 (0.65 cycles): whether its check passes (the posterior answers) or fails
    (the population answers, the plane unread; its p is at the 0.01 threshold, so the last
    bits of a CPU decide), the answer says it cannot separate the classes, its class
    information is below the estimator's threshold and no pathology reaches a false
    alarm."""
    from vfensemble.posterior.estimator import load_estimator

    est = load_estimator("clip30_perfold")
    tu, rep, cl, _ = unreadable["clip88"]
    post = rep["posterior"]
    assert post["estimator"] == "clip30_perfold" and post["separates_classes"] is False
    assert post["class_information"] < est.meta["separation_min"]
    if post["method"] == "prior":
        assert "fewer than 1 cycles" in post["unreadable"]
        assert "the plane cannot be read from this clip" in tu.stdout
    else:
        assert post["predictive_check"]["passed"] is True
    for text in (tu.stdout, cl.stdout):
        assert "cannot separate the classes" in text, text
    assert max(p for k, p in _probabilities(cl.stdout).items() if k != "healthy") <= 0.8


def test_a_fit_without_a_region_is_kept_beside_the_population_answer(unreadable):
    """clip452: the fit is kept (params.toml) and report.json says why there is no profile
    region; clip88 holds less than a cycle: no fit, no params.toml."""
    _, rep, _, folder = unreadable["clip452"]
    assert (folder / "params.toml").is_file() and "stages" in rep
    assert "does not vibrate" in rep["profile_region"]["unavailable"]
    _, rep88, _, folder88 = unreadable["clip88"]
    assert not (folder88 / "params.toml").exists() and "stages" not in rep88
    assert "fewer than 1 cycles" in rep88["fit"]["skipped"]
