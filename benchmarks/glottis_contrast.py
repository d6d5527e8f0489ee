"""The "nothing glottis-like" rule (`vfensemble.hsv.extract.glottis_like`: temporal contrast,
or a dark opening whose outline moves) on real clips and on made-up videos without a glottis.

Real clips: the five shipped ones (`datasets/bagls/`) and, with `--dev`, the 64 clips of
`bagls_clips_dev/` (every one shows a glottis: a refusal there is wrong). Made-up videos:
static tissue textures of grey-level spread 25, 40 and 60 and blur 3 or 6 px with sensor
noise, and each with a moving highlight (none holds a glottis: acceptance there is wrong).
Writes benchmarks/results/glottis_contrast.json.

    python benchmarks/glottis_contrast.py [--dev /path/to/bagls_clips_dev] [--json ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from vfensemble.hsv.extract import (
    MAX_DARKNESS,
    MIN_EDGE_CONTRAST,
    MIN_TEMPORAL_CONTRAST,
    glottis_like,
)
from vfensemble.hsv.network import segment_glottis_network
from vfensemble.hsv.segment import segment_glottis
from vfensemble.hsv.video import read_frames

CLIPS = Path(__file__).resolve().parent.parent / "datasets" / "bagls"


def no_glottis_videos(frames: int = 30, size: int = 256, seed: int = 5,
                      spreads: tuple[float, ...] = (25.0,), blurs: tuple[float, ...] = (6.0,)
                      ) -> dict[str, np.ndarray]:
    """Tissue-like videos without a glottis (grey, T × H × W uint8): per grey-level spread
    and blur, a static texture with sensor noise and the same with a moving highlight."""
    out = {}
    yy, xx = np.mgrid[0:size, 0:size]
    for spread in spreads:
        for blur in blurs:
            rng = np.random.default_rng(seed)
            tex = cv2.GaussianBlur(rng.normal(0.0, 1.0, (size, size)), (0, 0), blur)
            tex = 140 + spread * tex / tex.std()
            static = [tex + rng.normal(0, 3, (size, size)) for _ in range(frames)]
            highlight = [tex - 10 + 90 * np.exp(-((yy - size / 2 - 30 * np.sin(k / 3)) ** 2
                                                  + (xx - 100 - 3 * k) ** 2) / 300.0)
                         + rng.normal(0, 3, (size, size)) for k in range(frames)]
            tag = "" if (spread, blur) == (25.0, 6.0) else f" (spread {spread:g}, blur {blur:g})"
            for name, v in ((f"static texture{tag}", static),
                            (f"moving highlight{tag}", highlight)):
                out[name] = np.clip(np.array(v), 0, 255).astype(np.uint8)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dev", type=Path, default=None, help="the bagls_clips_dev folder")
    ap.add_argument("--json", default="benchmarks/results/glottis_contrast.json")
    args = ap.parse_args()
    videos = {p.stem: (read_frames(p), "shipped") for p in sorted(CLIPS.glob("clip*.mp4"))
              if not p.stem.endswith("_mask")}
    if args.dev is not None:
        videos.update({f"dev/{p.stem}": (read_frames(p), "dev")
                       for p in sorted(args.dev.glob("clip*.mp4"))})
    videos.update({k: (v, "made-up") for k, v in no_glottis_videos(
        spreads=(25.0, 40.0, 60.0), blurs=(3.0, 6.0)).items()})
    rows = []
    for name, (frames, kind) in videos.items():
        for seg_name, seg in (("network", segment_glottis_network),
                              ("classical", segment_glottis)):
            masks = seg(frames)
            row = {"video": name, "kind": kind, "glottis": kind != "made-up",
                   "segmenter": seg_name, "found_px": int(masks.any(axis=0).sum())}
            if masks.any():
                ok, measures = glottis_like(frames.astype(np.float32), masks,
                                            dark_opening=seg_name == "network")
                row.update(measures, glottis_like=ok)
            else:
                row["glottis_like"] = None  # nothing found: "no glottis found"
            rows.append(row)
            print(json.dumps(row), flush=True)
    summary = {}
    for seg_name in ("network", "classical"):
        for kind in ("shipped", "dev", "made-up"):
            sel = [r for r in rows if r["segmenter"] == seg_name and r["kind"] == kind]
            if sel:
                summary[f"{seg_name} {kind}"] = {
                    "videos": len(sel),
                    "accepted": sum(r["glottis_like"] is True for r in sel),
                    "refused_not_glottis_like": [r["video"] for r in sel
                                                 if r["glottis_like"] is False],
                    "nothing_found": [r["video"] for r in sel if r["glottis_like"] is None]}
    out = {"rule": {"min_temporal_contrast": MIN_TEMPORAL_CONTRAST,
                    "max_darkness": MAX_DARKNESS, "min_edge_contrast": MIN_EDGE_CONTRAST},
           "summary": summary, "rows": rows}
    Path(args.json).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
