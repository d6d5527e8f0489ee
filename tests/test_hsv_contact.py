"""Contact position from the image: a rendered video of an asymmetric twin
(Wei 2012 subject U1, unilateral paralysis) whose folds meet off the axis; the closed-phase
edges that `extract` measures must lie within one pixel of the model's contact position
(e^R - e^L)/2 (docs/model.md §2)."""

import numpy as np
import pytest
from scipy.interpolate import PchipInterpolator

from vfensemble.hsv import extract
from vfensemble.kernels import init
from vfensemble.model.params import subject
from vfensemble.run.simulate import simulate
from vfensemble.tuning.twins import pixel_cm

FS_HZ = 4000.0
TOP, LENGTH, MID_X = 32.0, 256.0, 60.4  # rendered glottis: rows 32-288, midline at x = 60.4 px
SHAPE = (320, 128)
SUPER = 4  # supersampling of the rendering, so edges fall between pixels


@pytest.fixture(scope="module")
def twin():
    """Model edges (frames, 6) px of U1, 40 ms at 4000 frames/s after the onset."""
    init("cpu")
    res = simulate([subject("U1")], duration_ms=100.0, fs_hz=FS_HZ, progress=False)
    return res.edges[0, -160:] / pixel_cm()


def profiles(edges_px: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Left and right edges along the glottis (fraction s from the anterior end): smooth
    through the three probes, both ends closed at the midline."""
    knots = [0.0, 0.25, 0.5, 0.75, 1.0]
    left = PchipInterpolator(knots, [0.0, *edges_px[:3], 0.0])(s)
    right = PchipInterpolator(knots, [0.0, *edges_px[3:], 0.0])(s)
    return left, right


def render(edges: np.ndarray, seed: int = 0) -> np.ndarray:
    """Grey frames: tissue at grey level 170, the open glottis at 25, and where the folds
    touch (less than a pixel apart) a dark contact line (depth 80, 1 px wide) at their
    meeting point; rendered at 4x and area-averaged, with noise of 2 grey levels rms."""
    rng = np.random.default_rng(seed)
    h, w = SHAPE[0] * SUPER, SHAPE[1] * SUPER
    # Sub-sample centres in image coordinates, where pixel j spans j - 0.5 to j + 0.5.
    y = (np.arange(h) + 0.5) / SUPER - 0.5
    x = (np.arange(w) + 0.5) / SUPER - 0.5 - MID_X
    s = np.clip((y - TOP) / LENGTH, 0.0, 1.0)
    inside = (y > TOP) & (y < TOP + LENGTH)
    frames = []
    for e in edges:
        left, right = profiles(e, s)
        image = np.full((h, w), 170.0)
        open_ = inside[:, None] & (x[None] > left[:, None]) & (x[None] < right[:, None])
        image[open_] = 25.0
        touch = inside & (right - left < 1.0)  # below a pixel apart the folds look touching
        contact = 0.5 * (left + right)
        line = 80.0 * np.exp(-0.5 * ((x[None] - contact[:, None]) / 0.5) ** 2)
        image -= np.where(touch[:, None], line, 0.0)
        small = image.reshape(SHAPE[0], SUPER, SHAPE[1], SUPER).mean(axis=(1, 3))
        frames.append(small + rng.normal(0.0, 2.0, small.shape))
    return np.clip(np.stack(frames), 0, 255).astype(np.float32)


def test_closed_phase_edges_sit_at_the_models_contact_position(twin, tmp_path):
    left, right = twin[:, :3], twin[:, 3:]
    closed = np.isclose(left, right)
    # The twin does close off the axis: taking the contact on the axis would miss by > 1 px.
    assert closed.sum() >= 40 and np.abs(left[closed]).max() > 2.0
    video = tmp_path / "u1.npy"
    np.save(video, render(twin))
    ex = extract(video, fps=FS_HZ, segmenter="classical")
    points = ex.probe_points()  # (frames, 3, 2 sides, 2) image x, y
    closed_img = ~ex.is_open
    measured = ex.meta["closed_sections_contact_measured"]
    assert ex.meta["closed_sections"] == closed_img.sum() > 30
    assert measured >= 0.9 * closed_img.sum()
    errors = []
    for t, i in zip(*np.nonzero(closed_img), strict=True):
        x_img, y_img = points[t, i, 0]
        assert np.allclose(points[t, i, 0], points[t, i, 1])  # both edges at one point
        lo, hi = profiles(twin[t], np.array([(y_img - TOP) / LENGTH]))
        if hi[0] > lo[0] + 1.0:
            continue  # the model is open here: a section the segmentation calls closed
        errors.append(x_img - (MID_X + 0.5 * (lo[0] + hi[0])))
    errors = np.abs(errors)
    assert len(errors) >= 30
    assert errors.max() <= 1.0, np.round(np.sort(errors)[-5:], 2)
