"""Reading high-speed video: video files, image folders and `.npy` arrays, and the capture rate.

Decoder: OpenCV headless (`cv2.VideoCapture`, FFmpeg backend). It decodes the BAGLS H.264
mp4s and avi files, ships as one wheel with no system libraries, and the same package gives the
classical segmentation tools (Otsu, morphology, connected components, contours).

The container's frame rate is never used: BAGLS containers say 10 fps for 4000 fps recordings
(datasets/bagls/README.md). The capture rate comes from `--fps` or from a BAGLS-style `.meta`
JSON beside the video (`"Sampling rate (Hz)"`); without either, reading refuses.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..errors import VideoError

# Silence OpenCV's own logging before cv2 is imported: a bad file must give one line, ours.
os.environ.setdefault("OPENCV_LOG_LEVEL", "OFF")
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

import cv2  # noqa: E402

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v")
IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp")
META_RATE_KEY = "Sampling rate (Hz)"


def read_frames(path: str | os.PathLike) -> np.ndarray:
    """Frames of a video file, image folder or `.npy` array as float32 grey (frames, H, W).

    Colour frames are converted to grey (luma). Raises `VideoError` for a missing path,
    undecodable data, inconsistent frame sizes or zero frames.
    """
    path = Path(path)
    if not path.exists():
        raise VideoError(f"{path}: no such file or folder")
    if path.is_dir():
        frames = _read_folder(path)
    elif path.suffix.lower() == ".npy":
        frames = _read_npy(path)
    else:
        frames = _read_video(path)
    if frames.shape[0] == 0:
        raise VideoError(f"{path}: zero frames")
    return frames


def _to_grey(frame: np.ndarray, path: Path) -> np.ndarray:
    if frame.ndim == 2:
        return frame.astype(np.float32)
    if frame.ndim == 3 and frame.shape[2] in (3, 4):
        # Equal channels (grey stored as colour, as in BAGLS) are taken as they are, so the
        # grey levels stay exactly those decoded.
        rgb = frame[..., :3]
        if np.array_equal(rgb[..., 0], rgb[..., 1]) and np.array_equal(rgb[..., 1], rgb[..., 2]):
            return rgb[..., 0].astype(np.float32)
        b, g, r = (rgb[..., i].astype(np.float32) for i in range(3))
        return 0.114 * b + 0.587 * g + 0.299 * r  # OpenCV order is BGR; ITU-R BT.601 luma
    raise VideoError(f"{path}: frame of shape {frame.shape} is neither grey nor colour")


def _stack(frames: list[np.ndarray], path: Path) -> np.ndarray:
    if not frames:
        return np.zeros((0, 0, 0), dtype=np.float32)
    shapes = {f.shape for f in frames}
    if len(shapes) > 1:
        raise VideoError(f"{path}: frames of different sizes {sorted(shapes)}")
    return np.stack(frames)


def _read_video(path: Path) -> np.ndarray:
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise VideoError(f"{path}: cannot decode (not a video OpenCV/FFmpeg can read)")
        frames = []
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            frames.append(_to_grey(frame, path))
    finally:
        cap.release()
    return _stack(frames, path)


def _read_folder(path: Path) -> np.ndarray:
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise VideoError(f"{path}: zero frames (no {', '.join(IMAGE_SUFFIXES)} images)")
    frames = []
    for f in files:
        img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise VideoError(f"{f}: cannot decode image")
        frames.append(_to_grey(img, f))
    return _stack(frames, path)


def _read_npy(path: Path) -> np.ndarray:
    try:
        arr = np.load(path, allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise VideoError(f"{path}: cannot read .npy ({exc})") from None
    if arr.ndim == 4 and arr.shape[-1] in (3, 4):
        return _stack([_to_grey(f, path) for f in arr], path)
    if arr.ndim != 3:
        raise VideoError(f"{path}: array of shape {arr.shape}, expected (frames, H, W)")
    if not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise VideoError(f"{path}: array of dtype {arr.dtype} is not numeric")
    return arr.astype(np.float32)


def meta_path(path: str | os.PathLike) -> Path:
    """Where a BAGLS-style `.meta` file for `path` lives: `clip0.mp4` -> `clip0.meta`,
    folder `clip0/` -> `clip0.meta` beside it."""
    path = Path(path)
    return path.parent / (path.name + ".meta") if path.is_dir() else path.with_suffix(".meta")


def capture_rate(path: str | os.PathLike, fps: float | None = None) -> tuple[float, str]:
    """Capture rate in Hz and where it came from (`"--fps"` or the `.meta` file).

    `fps` (from `--fps`) wins over the `.meta` file. The container's frame rate is only
    quoted in the error, never used (BAGLS containers say 10 fps for 4000 fps recordings).
    """
    if fps is not None:
        if not np.isfinite(fps) or fps <= 0:
            raise VideoError(f"--fps must be a positive number, got {fps}")
        return float(fps), "--fps"
    meta = meta_path(path)
    if meta.is_file():
        try:
            rate = json.loads(meta.read_text())[META_RATE_KEY]
            rate = float(rate)
        except (ValueError, KeyError, TypeError) as exc:
            raise VideoError(f"{meta}: no usable \"{META_RATE_KEY}\" ({exc!r}), so the "
                             "capture rate is unknown: give --fps") from None
        if not np.isfinite(rate) or rate <= 0:
            raise VideoError(f"{meta}: \"{META_RATE_KEY}\" must be positive, got {rate}: "
                             "fix it or give --fps")
        return rate, str(meta)
    container = _container_fps(Path(path))
    said = f" (the container says {container:g} fps, which is not trusted)" if container else ""
    raise VideoError(f"{path}: capture rate unknown{said}: give --fps or a {meta.name} file")


def _container_fps(path: Path) -> float | None:
    if not path.is_file() or path.suffix.lower() not in VIDEO_SUFFIXES:
        return None
    cap = cv2.VideoCapture(str(path))
    try:
        fps = cap.get(cv2.CAP_PROP_FPS) if cap.isOpened() else 0.0
    finally:
        cap.release()
    return float(fps) if fps and fps > 0 else None
