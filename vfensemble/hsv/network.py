"""Network glottis segmentation: a compact U-Net run by OpenCV's `cv2.dnn`, detection-gated in
two passes.

The network (`models/glottis_unet.onnx`, trained by `tools/train_segmenter.py` on the fitting
part of the BAGLS development split; its weights carry the CC BY-NC-SA 4.0 terms of BAGLS,
see `models/README.md`) maps one standardised grey image of `INPUT_HW` to a glottis logit per
pixel. Inference needs OpenCV only: no PyTorch at run time.

Per frame:
1. Locate: the whole frame, area-resized to `INPUT_HW`, goes through the network. Pixels with
   a logit above `DETECT_LOGIT` form regions. The region with the largest probability mass
   is the glottis candidate; its box is that of the region of positive logits holding it.
   A frame without a candidate takes the clip's crop (`clip_crop`: the median centre and
   side of the crops of the frames that have one), since the glottis stays where the camera
   put it; a clip without any candidate is closed throughout. (What the locating pass misses
   most is a wide-open glottis squashed by the resize of a tall frame.)
2. Segment: a square crop centred on the candidate's box, of side `CROP_GAIN` x the box's
   longer side + `CROP_MARGIN_PX` (at least `MIN_CROP_PX`; native pixels), is resampled to
   `INPUT_HW` (so a small glottis keeps its pixels, or gains some) and goes through the same
   network. Its logits are warped back onto the frame (bilinear) and thresholded at
   `MASK_LOGIT`; outside the crop there is no glottis.
3. Clean: regions smaller than `MIN_REGION_FRACTION` of the frame are dropped; a frame whose
   remaining glottis is smaller than `MIN_OPEN_FRACTION` of the frame, or whose highest logit
   is below `MIN_PEAK_LOGIT` (`MIN_PEAK_LOGIT_CLIP_CROP` for a frame at the clip's crop,
   which no candidate of its own vouches for), is closed.
The rules' values are chosen on the fitting part only (`tools/fit_segmenter_rules.py`).
A frame with a candidate of its own is segmented on its own; one without depends on the
clip's other frames through `clip_crop` only. The result does not depend on the clip's order.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from importlib import resources
from pathlib import Path

import cv2
import numpy as np

from ..errors import VideoError

INPUT_HW = (128, 128)  # network input (rows, cols)
MODEL_FILE = "glottis_unet.onnx"
# Whether the shipped weights were trained on the held-out recordings too (`devset.HOLDOUT_IDS`;
# models/README.md): then no score of theirs on the development split is a held-out score.
MODEL_TRAINED_ON_HOLDOUT = False
DETECT_LOGIT = 3.0  # locating pass: a glottis candidate is a region of logits above this
MASK_LOGIT = 0.0  # segmenting pass: glottis where the logit exceeds this
CROP_GAIN = 1.7  # crop side per px of the candidate box's longer side
CROP_MARGIN_PX = 20.0  # plus this many native pixels
MIN_CROP_PX = 40.0  # the smallest crop side (native pixels)
MIN_REGION_FRACTION = 2e-4  # smaller regions are speckle, as a fraction of the frame
MIN_OPEN_FRACTION = 0.0  # less glottis than this fraction of the frame: closed
MIN_PEAK_LOGIT = 6.0  # a glottis whose highest logit is below this: closed
MIN_PEAK_LOGIT_CLIP_CROP = 7.0  # the same for a frame segmented at the clip's crop
BATCH = 16  # images per forward pass (memory stays below ~100 MB)
_OUTSIDE = -30.0  # logit given to pixels outside the crop (surely background)


def default_model() -> Path:
    """Path of the shipped network file."""
    return Path(str(resources.files("vfensemble.hsv") / "models" / MODEL_FILE))


def standardise(image: np.ndarray) -> np.ndarray:
    """An input image standardised to zero mean and unit deviation (cameras differ in gain)."""
    return (image - image.mean()) / max(float(image.std()), 1.0)


def preprocess(frames: np.ndarray) -> np.ndarray:
    """Locating-pass input (N, 1, *INPUT_HW) float32 from grey frames (N, H, W): each frame
    area-resized to `INPUT_HW` (aspect not kept), then standardised."""
    h, w = INPUT_HW
    out = np.empty((len(frames), 1, h, w), dtype=np.float32)
    for i, f in enumerate(frames):
        out[i, 0] = standardise(cv2.resize(np.asarray(f, dtype=np.float32), (w, h),
                                           interpolation=cv2.INTER_AREA))
    return out


def crop_affine(center_xy: tuple[float, float], side_px: float) -> np.ndarray:
    """The 2x3 affine map from frame pixels to input pixels of the square crop of side
    `side_px` (frame pixels) centred on `center_xy` (x = column, y = row)."""
    h, w = INPUT_HW
    sx, sy = w / side_px, h / side_px
    return np.array([[sx, 0.0, w / 2 - sx * center_xy[0]],
                     [0.0, sy, h / 2 - sy * center_xy[1]]])


def warp_to_input(image: np.ndarray, affine: np.ndarray) -> np.ndarray:
    """`image` (H, W) float32 resampled to `INPUT_HW` through the 2x3 `affine` (frame pixels
    -> input pixels; rotation allowed): area-averaged first where the map shrinks (so a thin
    glottis is not aliased away), then bilinear, the frame's border reflected."""
    h, w = INPUT_HW
    image = np.ascontiguousarray(image, dtype=np.float32)
    scale = float(np.sqrt(abs(np.linalg.det(affine[:, :2]))))
    if scale < 1.0:
        rows, cols = image.shape
        size = (max(1, round(cols * scale)), max(1, round(rows * scale)))
        small = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        affine = affine @ np.diag([cols / size[0], rows / size[1], 1.0])
        image = small
    return cv2.warpAffine(image, affine, (w, h), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REFLECT)


def load_network(path: str | os.PathLike | None = None) -> cv2.dnn.Net:
    """The ONNX network at `path` (default: the shipped one); `VideoError` naming the file if
    it cannot be read or does not map an input to a same-size logit map."""
    path = default_model() if path is None else Path(path)
    if not path.is_file():
        raise VideoError(f"{path}: network file not found")
    try:
        net = cv2.dnn.readNetFromONNX(str(path))
        net.setInput(np.zeros((1, 1, *INPUT_HW), dtype=np.float32))
        shape = net.forward().shape
    except cv2.error:
        raise VideoError(f"{path}: not a network OpenCV can load (ONNX expected)") from None
    if tuple(shape[-2:]) != INPUT_HW:
        raise VideoError(f"{path}: network output {tuple(shape)}, expected logits of "
                         f"{INPUT_HW[0]}x{INPUT_HW[1]} px")
    return net


def run_network(x: np.ndarray, net: cv2.dnn.Net) -> np.ndarray:
    """Logits (N, *INPUT_HW) float32 of network inputs (N, 1, *INPUT_HW)."""
    out = []
    for i in range(0, len(x), BATCH):
        net.setInput(np.ascontiguousarray(x[i:i + BATCH]))
        out.append(net.forward().reshape(-1, *INPUT_HW))
    return np.concatenate(out) if out else np.zeros((0, *INPUT_HW), dtype=np.float32)


def locate(logits: np.ndarray, frame_hw: tuple[int, int], detect_logit: float = DETECT_LOGIT
           ) -> tuple[np.ndarray, float] | None:
    """Crop (centre (x, y), side) in frame pixels from the locating pass's logits (*INPUT_HW)
    of a frame of `frame_hw`, or None where no region exceeds `detect_logit` (module
    docstring). The box is that of the region of positive logits holding the candidate, so a
    strong fragment does not cut the rest of the glottis off the crop."""
    h, w = INPUT_HW
    count, labels, stats, _ = cv2.connectedComponentsWithStats(
        (logits > detect_logit).astype(np.uint8), connectivity=8)
    if count < 2:
        return None
    prob = 1.0 / (1.0 + np.exp(-logits.astype(np.float64)))
    mass = np.bincount(labels.ravel(), weights=prob.ravel(), minlength=count)
    best = 1 + int(np.argmax(mass[1:]))
    _, extent, stats, _ = cv2.connectedComponentsWithStats(
        (logits > min(0.0, detect_logit)).astype(np.uint8), connectivity=8)
    ys, xs = np.nonzero(labels == best)
    x0, y0, bw, bh = stats[extent[ys[0], xs[0]], :4]
    fx, fy = frame_hw[1] / w, frame_hw[0] / h
    center = np.array([(x0 + bw / 2) * fx, (y0 + bh / 2) * fy])
    side = max(MIN_CROP_PX, CROP_GAIN * max(bw * fx, bh * fy) + CROP_MARGIN_PX)
    return center, side


def clip_crop(crops: list[tuple[np.ndarray, float] | None]) -> tuple[np.ndarray, float] | None:
    """The clip's crop (centre (x, y), side) in frame pixels: the median centre and median
    side of the frames' crops from `locate`, or None where no frame has one."""
    found = [c for c in crops if c is not None]
    if not found:
        return None
    return (np.median([c[0] for c in found], axis=0),
            float(np.median([c[1] for c in found])))


def frame_crops(frames: np.ndarray, net: cv2.dnn.Net, detect_logit: float = DETECT_LOGIT
                ) -> tuple[list[tuple[np.ndarray, float] | None], np.ndarray]:
    """Per grey frame (N, H, W): its crop (centre (x, y), side; frame pixels) from the
    locating pass, the clip's (`clip_crop`) where it sees no candidate above `detect_logit`,
    None for every frame where no frame of the clip has one; and (N,) bool, True where a
    frame takes the clip's crop. `BATCH` frames at a time (a long clip's inputs are never
    all held at once)."""
    frames = np.asarray(frames, dtype=np.float32)
    crops: list[tuple[np.ndarray, float] | None] = []
    for start in range(0, len(frames), BATCH):
        crops += [locate(z, frames.shape[1:], detect_logit)
                  for z in run_network(preprocess(frames[start:start + BATCH]), net)]
    at_clip = np.array([c is None for c in crops], dtype=bool)
    fallback = clip_crop(crops)
    return [fallback if c is None else c for c in crops], at_clip


def crop_logits(frames: np.ndarray, crops: list[tuple[np.ndarray, float]], net: cv2.dnn.Net
                ) -> list[np.ndarray]:
    """The segmenting pass: per grey frame (n, H, W) and its crop, the network's logits on
    the crop warped back onto the frame (H, W) float32 (outside the crop: very negative)."""
    fh, fw = frames.shape[1:]
    affines = [crop_affine(*c) for c in crops]
    x = np.empty((len(crops), 1, *INPUT_HW), dtype=np.float32)
    for k, (f, a) in enumerate(zip(frames, affines, strict=True)):
        x[k, 0] = standardise(warp_to_input(f, a))
    return [cv2.warpAffine(z, a, (fw, fh), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                           borderMode=cv2.BORDER_CONSTANT, borderValue=_OUTSIDE)
            for a, z in zip(affines, run_network(x, net), strict=True)]


def cropped_logits(frames: np.ndarray, crops: list[tuple[np.ndarray, float] | None],
                   net: cv2.dnn.Net) -> Iterator[tuple[int, np.ndarray]]:
    """(frame index, `crop_logits`' logits on that frame) for each frame with a crop, `BATCH`
    frames at a time, in frame order: a frame's logits are 4 bytes per pixel, so a long clip's
    are never all held at once."""
    found = [i for i, c in enumerate(crops) if c is not None]
    for start in range(0, len(found), BATCH):
        idx = found[start:start + BATCH]
        yield from zip(idx, crop_logits(frames[idx], [crops[i] for i in idx], net), strict=True)


def frame_logits(frames: np.ndarray, net: cv2.dnn.Net, detect_logit: float = DETECT_LOGIT
                 ) -> tuple[list[np.ndarray | None], np.ndarray]:
    """Per grey frame (N, H, W): the segmenting pass's logits on the frame (`crop_logits`)
    at its crop from `frame_crops`, None where it has none; and `frame_crops`' (N,) bool.
    Holds every frame's logits: for choosing rules on short clips (`segment_glottis_network`
    keeps only masks)."""
    frames = np.asarray(frames, dtype=np.float32)
    crops, at_clip = frame_crops(frames, net, detect_logit)
    out: list[np.ndarray | None] = [None] * len(frames)
    for i, z in cropped_logits(frames, crops, net):
        out[i] = z
    return out, at_clip


def glottis_regions(logits: np.ndarray, mask_logit: float = MASK_LOGIT,
                    min_region_fraction: float = MIN_REGION_FRACTION) -> np.ndarray:
    """Mask (H, W) bool of a frame's logits (H, W): logit > `mask_logit`, without regions
    smaller than `min_region_fraction` of the frame."""
    h, w = logits.shape
    count, labels, stats, _ = cv2.connectedComponentsWithStats(
        (logits > mask_logit).astype(np.uint8), connectivity=8)
    keep = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] >= min_region_fraction * h * w)
    return np.isin(labels, keep[keep > 0])


def is_open(area_fraction: float, peak_logit: float, min_open_fraction: float = MIN_OPEN_FRACTION,
            min_peak_logit: float = MIN_PEAK_LOGIT) -> bool:
    """The closed-frame rule: a frame is open when its glottis regions cover at least
    `min_open_fraction` of it and their highest logit reaches `min_peak_logit`."""
    return area_fraction >= min_open_fraction and peak_logit >= min_peak_logit


def clean_mask(logits: np.ndarray, at_clip_crop: bool = False) -> np.ndarray:
    """Mask (H, W) bool of a frame's logits (H, W): `glottis_regions`, emptied where
    `is_open` says the frame is closed (at `MIN_PEAK_LOGIT_CLIP_CROP` for a frame segmented
    at the clip's crop)."""
    mask = glottis_regions(logits)
    peak = MIN_PEAK_LOGIT_CLIP_CROP if at_clip_crop else MIN_PEAK_LOGIT
    if not mask.any() or not is_open(mask.mean(), float(logits[mask].max()),
                                     min_peak_logit=peak):
        return np.zeros_like(mask)
    return mask


def segment_glottis_network(frames: np.ndarray, model: str | os.PathLike | None = None
                            ) -> np.ndarray:
    """Glottis masks (N, H, W) bool of grey frames (N, H, W) by the network at `model`
    (default: the shipped one), in the passes of the module docstring. Closed frames are
    empty masks."""
    frames = np.asarray(frames, dtype=np.float32)
    masks = np.zeros(frames.shape, dtype=bool)
    net = load_network(model)
    crops, at_clip = frame_crops(frames, net)
    for i, z in cropped_logits(frames, crops, net):
        masks[i] = clean_mask(z, bool(at_clip[i]))
    return masks
