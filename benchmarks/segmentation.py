"""Benchmark of the glottis segmenters on the BAGLS development split.

    python benchmarks/segmentation.py --data /path/to/bagls_dev \
        [--segmenters classical,network] [--json benchmarks/results/segmentation.json] \
        [--estimate earlier_segmentation.json] [--model candidate.onnx]
    python benchmarks/segmentation.py --frames /path/to/bagls_frames_extra \
        [--json benchmarks/results/segmentation_extra.json]

`--frames`: a flat folder of single frames (`K.png`, `K_seg.png`, `K.meta`) from recordings
the network never saw (other cameras, clinics and anatomy): the network alone (the classical
segmenter needs a clip), each frame segmented on its own, scored per frame and per recording
(its "Video Id").

Scores per the split's README: Dice per frame with a non-empty expert mask, averaged over the
frames of a part; closed frames (empty expert mask) as the fraction predicted empty. Reported
for the fitting part and for the held-out part (`vfensemble.hsv.devset.HOLDOUT_IDS`), per
camera and per recording, with the frames per second of each segmenter on this machine
(OpenCV limited to 2 threads; timings on a shared machine are noisy: compare the segmenters
of one run only).

When the shipped network was trained on every development recording
(`vfensemble.hsv.network.MODEL_TRAINED_ON_HOLDOUT`), no part is a held-out score for it: its
entry says so (`trained_on`), and the held-out score of the recipe is that of the model
trained without the held-out part, kept in the JSON under `generalization_estimate`. That
entry is copied from `--estimate` (a JSON this script wrote for that model), else carried
over from the `--json` file being replaced: it cannot be measured again from the shipped
weights.

The classical segmenter works on a clip (its darkening map needs the frames of one
recording); the 50 frames of a development recording are samples, not consecutive frames,
which it is given as one clip. The network segments each frame on its own.
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np

from vfensemble.hsv.devset import HOLDOUT_IDS, dice_scores, read_recording_folder, recording_folders
from vfensemble.hsv.masks import to_mask
from vfensemble.hsv.network import MODEL_TRAINED_ON_HOLDOUT, segment_glottis_network
from vfensemble.hsv.segment import segment_glottis
from vfensemble.hsv.video import read_frames

SEGMENTERS = {"classical": segment_glottis, "network": segment_glottis_network}


def summary(dice: list[np.ndarray], closed: list[np.ndarray]) -> dict:
    d, c = np.concatenate(dice), np.concatenate(closed)
    return {"mean_dice_open": round(float(d.mean()), 4), "open_frames": int(d.size),
            "closed_predicted_empty": round(float(c.mean()), 4) if c.size else None,
            "closed_frames": int(c.size)}


def score(name: str, recordings: list, model: Path | None = None) -> dict:
    """Scores of segmenter `name` on `recordings` (module docstring); `model`: a network file
    other than the shipped one, for `network`."""
    segment = SEGMENTERS[name]
    if name == "network" and model is not None:
        segment = functools.partial(segment_glottis_network, model=model)
    rows, seconds, frames = [], 0.0, 0
    segment(recordings[0].frames[:2])  # load and warm up outside the timing
    for rec in recordings:
        t0 = time.perf_counter()
        pred = segment(rec.frames)
        seconds += time.perf_counter() - t0
        frames += len(rec.frames)
        dice, closed = dice_scores(pred, rec.masks)
        rows.append((rec, dice, closed))
    out = {"frames_per_s": round(frames / seconds, 2), "parts": {}, "cameras": {},
           "recordings": {}}
    for part, held in (("fit", False), ("held_out", True), ("all", None)):
        sel = [r for r in rows if held is None or (r[0].video_id in HOLDOUT_IDS) == held]
        s = summary([r[1] for r in sel], [r[2] for r in sel])
        per_rec = [float(r[1].mean()) for r in sel]
        s["worst_recording_dice"] = round(min(per_rec), 4)
        s["recordings_below_0.5"] = [r[0].video_id for r in sel if r[1].mean() < 0.5]
        out["parts"][part] = s
    by_camera = defaultdict(list)
    for r in rows:
        by_camera[r[0].camera].append(r)
    for camera, sel in sorted(by_camera.items()):
        out["cameras"][camera] = summary([r[1] for r in sel], [r[2] for r in sel])
    for rec, dice, closed in rows:
        out["recordings"][str(rec.video_id)] = {
            "part": "held_out" if rec.video_id in HOLDOUT_IDS else "fit", "camera": rec.camera,
            "size_hw": list(rec.frames.shape[1:]), "mean_dice_open": round(float(dice.mean()), 4),
            "closed_frames": int(closed.size), "closed_predicted_empty": int(closed.sum())}
    if name == "network" and model is not None:
        out["model"] = str(model)
        out["trained_on"] = "unknown to this script (--model): held_out is held out only if "\
                            "the model was trained without HOLDOUT_IDS"
    elif name == "network":
        out["trained_on"] = (
            "all development recordings, HOLDOUT_IDS included: not a held-out score (see "
            "generalization_estimate)" if MODEL_TRAINED_ON_HOLDOUT
            else "the fit part only: held_out is a held-out score")
    return out


def score_frames(folder: Path, model: Path | None = None) -> dict:
    """The network's scores on a flat folder of single frames (module docstring)."""
    stems = sorted((p.stem for p in folder.glob("*.png") if not p.stem.endswith("_seg")),
                   key=int)
    segment_glottis_network(np.zeros((1, 64, 64), np.float32), model)  # load outside timing
    by_rec: dict[int, list] = defaultdict(list)
    by_camera: dict[str, list] = defaultdict(list)
    seconds = 0.0
    for stem in stems:
        frame = read_frames(folder / f"{stem}.png")
        truth = to_mask(read_frames(folder / f"{stem}_seg.png"))
        meta = json.loads((folder / f"{stem}.meta").read_text())
        t0 = time.perf_counter()
        pred = segment_glottis_network(frame, model)
        seconds += time.perf_counter() - t0
        dice, closed = dice_scores(pred, truth)
        by_rec[int(meta["Video Id"])].append((dice, closed))
        by_camera[meta.get("Camera", "unknown")].append((dice, closed))
    per_rec = {vid: float(np.concatenate([d for d, _ in v]).mean())
               for vid, v in by_rec.items() if sum(d.size for d, _ in v)}
    everything = [x for v in by_rec.values() for x in v]
    out = {"data": str(folder), "frames": len(stems), "recordings": len(by_rec),
           "frames_per_s": round(len(stems) / seconds, 2),
           "all": summary([d for d, _ in everything], [c for _, c in everything])
           | {"mean_dice_per_recording": round(float(np.mean(list(per_rec.values()))), 4),
              "worst_recording_dice": round(min(per_rec.values()), 4),
              "recordings_below_0.5": sorted(v for v, d in per_rec.items() if d < 0.5)},
           "cameras": {c: summary([d for d, _ in v], [k for _, k in v])
                       for c, v in sorted(by_camera.items())},
           "per_recording": {str(v): round(d, 4) for v, d in sorted(per_rec.items())}}
    return out


def estimate(path: Path) -> dict:
    """The `generalization_estimate` entry from a JSON of this script: copied when it has one,
    else made from its network entry (which must be of a model trained on the fit part)."""
    old = json.loads(path.read_text())
    if "generalization_estimate" in old:
        return old["generalization_estimate"]
    net = old["segmenters"]["network"]
    if net.get("trained_on", "the fit part").startswith("all"):
        raise SystemExit(f"{path}: segmenters.network was trained on every recording: it "
                         "holds no held-out score to keep")
    return {"model": "the network trained on the 27 fit recordings only (HOLDOUT_IDS kept "
                     "out of training and every choice), before the shipped model was "
                     "fine-tuned on all 37 (vfensemble/hsv/models/README.md, runs 1-6)",
            "parts": {k: v for k, v in net["parts"].items() if k in ("fit", "held_out")},
            "recordings": {k: {"part": v["part"], "mean_dice_open": v["mean_dice_open"],
                               "closed_frames": v["closed_frames"],
                               "closed_predicted_empty": v["closed_predicted_empty"]}
                           for k, v in net["recordings"].items()}}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=None)
    ap.add_argument("--frames", type=Path, default=None,
                    help="a flat folder of single frames of unseen recordings (K.png, "
                         "K_seg.png, K.meta): the network's generalization")
    ap.add_argument("--segmenters", default="classical,network")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--estimate", type=Path, default=None,
                    help="a JSON of this script for the network trained without the held-out "
                         "part: its held-out score is kept as generalization_estimate")
    ap.add_argument("--model", type=Path, default=None,
                    help="score this network file instead of the shipped one (a candidate "
                         "from tools/train_segmenter.py; the shipped rules apply)")
    args = ap.parse_args()
    cv2.setNumThreads(2)
    if args.frames is not None:
        result = score_frames(args.frames, args.model)
        a = result["all"]
        print(f"network on {result['frames']} frames of {result['recordings']} unseen "
              f"recordings: Dice {a['mean_dice_open']:.3f} over {a['open_frames']} open frames "
              f"(per recording {a['mean_dice_per_recording']:.3f}, worst "
              f"{a['worst_recording_dice']:.3f}, {len(a['recordings_below_0.5'])} below 0.5), "
              f"closed empty {a['closed_predicted_empty']} of {a['closed_frames']}, "
              f"{result['frames_per_s']:.1f} frames/s")
        if args.json is not None:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(result, indent=1) + "\n")
        return
    if args.data is None:
        raise SystemExit("give --data (a development split) or --frames (single frames)")
    kept = None
    if MODEL_TRAINED_ON_HOLDOUT and "network" in args.segmenters.split(","):
        source = args.estimate if args.estimate is not None else args.json
        if source is None or not source.exists():
            raise SystemExit("the shipped network was trained on every recording: give "
                             "--estimate (or a --json file that holds generalization_estimate)")
        kept = estimate(source)  # read before the --json file is replaced
    recordings = [read_recording_folder(f) for f in recording_folders(args.data)]
    result = {"data": str(args.data), "holdout_ids": list(HOLDOUT_IDS),
              "scoring": "Dice per open frame, averaged over frames; closed frames: fraction "
                         "predicted empty", "segmenters": {}}
    for name in args.segmenters.split(","):
        r = score(name, recordings, args.model)
        result["segmenters"][name] = r
        for part, s in r["parts"].items():
            seen = name == "network" and MODEL_TRAINED_ON_HOLDOUT and part != "fit"
            label = f"{part} (trained on)" if seen else part
            print(f"{name:9s} {label:8s} Dice {s['mean_dice_open']:.3f} (worst recording "
                  f"{s['worst_recording_dice']:.3f}), closed empty "
                  f"{s['closed_predicted_empty']:.3f}, {r['frames_per_s']:.1f} frames/s",
                  flush=True)
    if kept is not None:
        result["generalization_estimate"] = kept
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.json.with_suffix(".tmp")
        tmp.write_text(json.dumps(result, indent=1) + "\n")
        tmp.replace(args.json)


if __name__ == "__main__":
    main()
