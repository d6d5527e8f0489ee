"""Real clinical clips through the chain (extract -> analyze): a glottis that stays open is
not refused, a clip of one cycle or less says what it cannot give, and a channel whose f0
disagrees with the glottal gap's is flagged instead of printed as a measurement. Four
clips of the project's BAGLS clip set (datasets/bagls_clips/README.md)."""

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vfensemble.cli import app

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
