"""`vfensemble extract`: outputs, recording, and bad input giving one
line on stderr, exit 2 and nothing written."""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from vfensemble.cli import app
from vfensemble.hsv import read_frames
from vfensemble.recording import read_recording, read_scalars

BAGLS = Path(__file__).resolve().parents[1] / "datasets" / "bagls"
CHANNELS = ["left_ventral", "left_medial", "left_dorsal",
            "right_ventral", "right_medial", "right_dorsal"]
# With a single registered command Typer runs it without its name; with several, by name.
PREFIX = ["extract"] if len(app.registered_commands) + len(app.registered_groups) > 1 else []


def run(*args):
    return CliRunner().invoke(app, [*PREFIX, *map(str, args)], env={"COLUMNS": "120"})


@pytest.fixture(scope="module")
def clip0_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("clip0")
    result = run(BAGLS / "clip0.mp4", "--out", out, "--save-masks", "--glottal-length-cm", 1.5)
    assert result.exit_code == 0, result.output
    return out, result


def test_extract_writes_waveforms_sidecar_area_masks_and_recording(clip0_out):
    out, result = clip0_out
    names = {p.name for p in out.iterdir()}
    assert names == {"waveforms.csv", "waveforms.json", "area.csv", "masks.npy", "extraction.rrd"}
    assert "anterior bottom" in result.stdout and "left fold image-right" in result.stdout
    table = pd.read_csv(out / "waveforms.csv")
    assert list(table.columns) == ["time_ms", *CHANNELS]
    assert len(table) == 30
    np.testing.assert_allclose(table["time_ms"], np.arange(30) * 0.25)
    side = json.loads((out / "waveforms.json").read_text())
    assert side["fs_hz"] == 4000.0 and side["units"] == "cm"
    assert side["capture_rate_source"].endswith("clip0.meta")
    assert side["orientation"]["anterior"] == "bottom"
    assert side["orientation"]["left_fold"] == "image-right"
    assert side["calibration"]["source"] == "--glottal-length-cm"
    # 1.5 cm glottis: the medial displacements are a fraction of a centimetre
    assert 0.05 < table["right_medial"].max() < 0.5
    area = pd.read_csv(out / "area.csv")
    assert list(area.columns) == ["time_ms", "area_cm2"] and len(area) == 30
    masks = np.load(out / "masks.npy")
    assert masks.dtype == bool and masks.shape == (30, 512, 256)
    cm_per_px = side["calibration"]["cm_per_px"]
    np.testing.assert_allclose(area["area_cm2"], masks.sum(axis=(1, 2)) * cm_per_px**2)


def test_recording_holds_frames_overlays_and_the_waveforms(clip0_out):
    out, _ = clip0_out
    entities = read_recording(out / "extraction.rrd")
    for entity in ("/video/frame", "/video/mask", "/video/contour", "/video/axis",
                   "/video/probes", "/waveforms/edges", "/waveforms/area", "/summary"):
        assert entity in entities, sorted(entities)
    samples, values = read_scalars(out / "extraction.rrd", "waveforms/edges")
    np.testing.assert_array_equal(samples, np.arange(30))
    table = pd.read_csv(out / "waveforms.csv")
    np.testing.assert_allclose(values, table[CHANNELS].to_numpy(), rtol=1e-9)
    frames = sum(b.num_rows for b in entities["/video/frame"])
    assert frames == 30


def test_per_frame_axis_other_positions_and_explicit_orientation(tmp_path):
    result = run(BAGLS / "clip40.mp4", "--out", tmp_path, "--axis", "per-frame",
                 "--positions", "0.2,0.5,0.8", "--anterior", "top", "--left-fold", "image-left")
    assert result.exit_code == 0, result.output
    side = json.loads((tmp_path / "waveforms.json").read_text())
    assert side["axis"]["mode"] == "per-frame" and side["orientation"]["anterior"] == "top"
    assert side["orientation"]["anterior_rule"] == "given"
    columns = list(pd.read_csv(tmp_path / "waveforms.csv").columns)
    assert columns == ["time_ms", *CHANNELS]  # three probes keep the format's names
    assert side["probe_fractions"] == [0.2, 0.5, 0.8]


def test_image_folder_needs_fps_and_accepts_it(tmp_path):
    frames = read_frames(BAGLS / "clip57.mp4").astype(np.uint8)
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, f in enumerate(frames):
        cv2.imwrite(str(folder / f"{k:04d}.png"), f)
    out = tmp_path / "out"
    refused = run(folder, "--out", out)
    assert refused.exit_code == 2
    assert "capture rate unknown" in refused.stderr and "--fps" in refused.stderr
    assert not out.exists()
    result = run(folder, "--out", out, "--fps", 4000)
    assert result.exit_code == 0, result.output
    assert json.loads((out / "waveforms.json").read_text())["capture_rate_source"] == "--fps"


def _bad_inputs(tmp: Path) -> dict[str, tuple[list, str]]:
    (tmp / "junk.mp4").write_bytes(np.random.default_rng(1).bytes(3000))
    np.save(tmp / "empty.npy", np.zeros((0, 16, 16), np.uint8))
    np.save(tmp / "flat.npy", np.full((10, 32, 32), 120, np.uint8))
    clip0 = read_frames(BAGLS / "clip0.mp4").astype(np.uint8)
    np.save(tmp / "one.npy", clip0[:1])
    np.save(tmp / "seven.npy", clip0[:7])
    # Tissue-like texture with sensor noise, static: both segmenters find a dark patch in
    # it, which never opens or closes.
    rng_t = np.random.default_rng(5)
    tex = cv2.GaussianBlur(rng_t.normal(0.0, 1.0, (256, 256)), (0, 0), 6)
    tex = 140 + 25 * tex / tex.std()
    np.save(tmp / "texture.npy", np.clip(tex + rng_t.normal(0, 3, (30, 256, 256)), 0, 255
                                         ).astype(np.uint8))
    # A high-contrast texture has near-black patches that look like a dark opening, but
    # their outline moves only with the sensor noise.
    rng_h = np.random.default_rng(5)
    tex_h = cv2.GaussianBlur(rng_h.normal(0.0, 1.0, (256, 256)), (0, 0), 3)
    tex_h = 140 + 60 * tex_h / tex_h.std()
    np.save(tmp / "dark_texture.npy", np.clip(tex_h + rng_h.normal(0, 3, (30, 256, 256)), 0,
                                              255).astype(np.uint8))
    np.save(tmp / "small_mask.npy", np.zeros((30, 256, 256), bool))
    rng = np.random.default_rng(2)
    (tmp / "junk.onnx").write_bytes(rng.bytes(2000))
    return {
        "missing": ([tmp / "missing.mp4"], "no such file"),
        "zero frames": ([tmp / "empty.npy", "--fps", 4000], "zero frames"),
        "undecodable": ([tmp / "junk.mp4", "--fps", 4000], "cannot decode"),
        "mask size": ([BAGLS / "clip0.mp4", "--mask", tmp / "small_mask.npy"],
                      "the video is 30 frames of 512x256"),
        "no glottis": ([tmp / "flat.npy", "--fps", 4000], "no glottis found"),
        "one frame": ([tmp / "one.npy", "--fps", 4000], "1 frame: too few for a waveform"),
        "seven frames": ([tmp / "seven.npy", "--fps", 4000],
                         "7 frames: too few for a waveform (the f0 of a clip needs at least 8)"),
        "static texture": ([tmp / "texture.npy", "--fps", 4000],
                           "nothing glottis-like: the region the network segmenter found "
                           "neither changes between frames"),
        "dark static texture": ([tmp / "dark_texture.npy", "--fps", 4000],
                                "nor is a dark opening with moving edges"),
        "static texture, classical": ([tmp / "texture.npy", "--fps", 4000, "--segmenter",
                                       "classical"], "the region the classical segmenter"),
        "network unreadable": ([BAGLS / "clip0.mp4", "--model", tmp / "junk.onnx"],
                               f"{tmp / 'junk.onnx'}: not a network OpenCV can load"),
        "network missing": ([BAGLS / "clip0.mp4", "--model", tmp / "none.onnx"],
                            f"{tmp / 'none.onnx'}: network file not found"),
        "both scales": ([BAGLS / "clip0.mp4", "--cm-per-px", 0.01, "--glottal-length-cm", 1],
                        "not both"),
    }


@pytest.mark.parametrize("case", ["missing", "zero frames", "undecodable", "mask size",
                                  "no glottis", "one frame", "seven frames",
                                  "static texture", "dark static texture",
                                  "static texture, classical", "network unreadable",
                                  "network missing", "both scales"])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, case):
    args, message = _bad_inputs(tmp_path)[case]
    out = tmp_path / "out"
    result = run(*args, "--out", out)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines
    assert result.stdout == ""
    assert not out.exists()


def test_a_failure_while_writing_leaves_nothing(tmp_path, monkeypatch):
    """The recording is written last; when it fails, the files written before it (csv,
    masks) are not left behind, in a folder made for the run nor in one that exists."""
    import vfensemble.recording.extraction as recording

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(recording, "write_extraction_recording", broken)
    (tmp_path / "old").mkdir()
    for out in (tmp_path / "new", tmp_path / "old"):
        res = run(BAGLS / "clip57.mp4", "--save-masks", "--out", out)
        assert res.exit_code != 0 and "disk full" in res.stderr, res.output
    assert not (tmp_path / "new").exists()  # nor a folder made for the failed run
    assert list((tmp_path / "old").iterdir()) == []  # neither the files nor a staging folder


def test_help_runs_as_a_module():
    result = subprocess.run([sys.executable, "-m", "vfensemble", *PREFIX, "--help"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "--left-fold" in result.stdout and "--glottal-length-cm" in result.stdout
