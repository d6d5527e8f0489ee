"""The temporal contrast of what each segmenter finds (`vfensemble.hsv.extract.
temporal_contrast`, the "nothing glottis-like" rule) on the shipped
clips and on made-up videos without a glottis: a static tissue texture with sensor noise,
and the same texture with a moving highlight. Writes benchmarks/results/glottis_contrast.json.

    python benchmarks/glottis_contrast.py [--json benchmarks/results/glottis_contrast.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from vfensemble.hsv.extract import MIN_TEMPORAL_CONTRAST, temporal_contrast
from vfensemble.hsv.network import segment_glottis_network
from vfensemble.hsv.segment import segment_glottis
from vfensemble.hsv.video import read_frames

CLIPS = Path(__file__).resolve().parent.parent / "datasets" / "bagls"


def no_glottis_videos(frames: int = 30, size: int = 256, seed: int = 5) -> dict[str, np.ndarray]:
    """Tissue-like videos without a glottis (grey, T × H × W uint8)."""
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur(rng.normal(0.0, 1.0, (size, size)), (0, 0), 6)
    tex = 140 + 25 * tex / tex.std()
    yy, xx = np.mgrid[0:size, 0:size]
    static = [tex + rng.normal(0, 3, (size, size)) for _ in range(frames)]
    highlight = [tex - 10 + 90 * np.exp(-((yy - size / 2 - 30 * np.sin(k / 3)) ** 2
                                          + (xx - 100 - 3 * k) ** 2) / 300.0)
                 + rng.normal(0, 3, (size, size)) for k in range(frames)]
    return {name: np.clip(np.array(v), 0, 255).astype(np.uint8)
            for name, v in (("static texture", static), ("moving highlight", highlight))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", default="benchmarks/results/glottis_contrast.json")
    args = ap.parse_args()
    videos = {p.stem: read_frames(p) for p in sorted(CLIPS.glob("clip*.mp4"))
              if not p.stem.endswith("_mask")}
    videos.update(no_glottis_videos())
    rows = []
    for name, frames in videos.items():
        for seg_name, seg in (("network", segment_glottis_network),
                              ("classical", segment_glottis)):
            masks = seg(frames)
            c = temporal_contrast(frames, masks) if masks.any() else None
            rows.append({"video": name, "glottis": name.startswith("clip"),
                         "segmenter": seg_name, "found_px": int(masks.any(axis=0).sum()),
                         "temporal_contrast": c})
            print(f"{name:17s} {seg_name:9s} contrast "
                  f"{'nothing found' if c is None else f'{c:.2f}'}", flush=True)
    out = {"min_temporal_contrast": MIN_TEMPORAL_CONTRAST, "rows": rows}
    Path(args.json).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
