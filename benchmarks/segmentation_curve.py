"""Held-out Dice against training steps and minutes: scores each checkpoint a training run of
`tools/train_segmenter.py --checkpoint-every N` writes, as it appears.

    python benchmarks/segmentation_curve.py --data /path/to/bagls_dev \
        --checkpoints run/checkpoints --json benchmarks/results/segmentation_curve.json \
        [--baseline vfensemble/hsv/models/glottis_unet.onnx] [--wait-for 12000]
    python benchmarks/segmentation_curve.py ... --json CURVE.json --plot curve.png
    python benchmarks/segmentation_curve.py --data ... --checkpoints ... --json CURVE.json \
        --baseline shipped.onnx --speed candidate.onnx

Each checkpoint (`step_NNNNN.onnx`, complete once its `.json` with step and training seconds
is there) is run by the shipped inference (`segment_glottis_network`, the shipped rules) on the
10 held-out recordings of the development split (`vfensemble.hsv.devset.HOLDOUT_IDS`, which
the training script never reads): mean Dice over open frames, per recording, the worst one,
those below 0.5, closed frames predicted empty, frames/s (2 OpenCV threads on a shared
machine: compare within one file). `--baseline` scores that file first as step 0 (the network
the run starts from). The JSON is rewritten (atomically) after each checkpoint. With
`--wait-for STEP` it polls until the checkpoint of that step is scored; otherwise it scores
what is there and stops.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import cv2
import numpy as np

from vfensemble.hsv.devset import HOLDOUT_IDS, dice_scores, read_recording_folder, recording_folders
from vfensemble.hsv.network import segment_glottis_network


def score_held_out(model: Path, recordings: list) -> dict:
    """Scores of the network file `model` on the held-out `recordings` (module docstring)."""
    segment_glottis_network(recordings[0].frames[:2], model)  # load outside the timing
    dice, closed, per_rec, seconds, frames = [], [], {}, 0.0, 0
    for rec in recordings:
        t0 = time.perf_counter()
        pred = segment_glottis_network(rec.frames, model)
        seconds += time.perf_counter() - t0
        frames += len(rec.frames)
        d, c = dice_scores(pred, rec.masks)
        dice.append(d)
        closed.append(c)
        per_rec[str(rec.video_id)] = round(float(d.mean()), 4)
    d, c = np.concatenate(dice), np.concatenate(closed)
    return {"held_out_dice": round(float(d.mean()), 4), "open_frames": int(d.size),
            "worst_recording_dice": min(per_rec.values()),
            "recordings_below_0.5": [k for k, v in per_rec.items() if v < 0.5],
            "closed_predicted_empty": round(float(c.mean()), 4), "closed_frames": int(c.size),
            "frames_per_s": round(frames / seconds, 1), "per_recording": per_rec}


def speed(models: dict[str, Path], recordings: list, repeats: int = 3) -> dict:
    """Frames/s of each network file on the held-out frames, timed interleaved (file A, file
    B, A, B, ...: a shared machine's load falls on both alike), median over `repeats`, and
    each file's ratio to the first one's."""
    frames = sum(len(r.frames) for r in recordings)
    times: dict[str, list[float]] = {k: [] for k in models}
    for path in models.values():
        segment_glottis_network(recordings[0].frames[:2], path)  # load outside the timing
    for _ in range(repeats):
        for name, path in models.items():
            t0 = time.perf_counter()
            for rec in recordings:
                segment_glottis_network(rec.frames, path)
            times[name].append(time.perf_counter() - t0)
    fps = {k: frames / float(np.median(v)) for k, v in times.items()}
    first = next(iter(fps.values()))
    return {"frames": frames, "repeats": repeats, "opencv_threads": 2,
            "load_average": [round(v, 2) for v in os.getloadavg()],
            "frames_per_s": {k: round(v, 1) for k, v in fps.items()},
            "ratio_to_first": {k: round(v / first, 3) for k, v in fps.items()}}


def write(path: Path, result: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=1) + "\n")
    tmp.replace(path)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--checkpoints", type=Path, required=True)
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--baseline", type=Path, default=None)
    ap.add_argument("--wait-for", type=int, default=0)
    ap.add_argument("--note", default="", help="the run's command line, kept in the JSON")
    ap.add_argument("--speed", type=Path, default=None,
                    help="time this network file against --baseline (interleaved) on the "
                         "held-out frames, store it under `speed` in the JSON and stop")
    ap.add_argument("--plot", type=Path, default=None, help="draw the JSON's curve to this "
                    "PNG and stop (no scoring)")
    ap.add_argument("--then", type=Path, default=None,
                    help="with --plot: a curve JSON of a run that continued this one")
    args = ap.parse_args()
    if args.plot is not None:
        plot(json.loads(args.json.read_text()), args.plot,
             json.loads(args.then.read_text()) if args.then else None)
        return
    cv2.setNumThreads(2)
    recordings = [read_recording_folder(f) for f in recording_folders(args.data)
                  if int(f.name.rsplit("_", 1)[-1]) in HOLDOUT_IDS]
    result = {"data": str(args.data), "holdout_ids": list(HOLDOUT_IDS), "run": args.note,
              "cpu": cpu_name(), "curve": []}
    if args.json.exists():
        result = json.loads(args.json.read_text())
    if args.speed is not None:
        result["speed"] = speed({"baseline": args.baseline, "candidate": args.speed},
                                recordings) | {"baseline": str(args.baseline),
                                               "candidate": str(args.speed)}
        write(args.json, result)
        print(json.dumps(result["speed"]), flush=True)
        return
    done = {row["step"] for row in result["curve"]}
    if args.baseline is not None and 0 not in done:
        result["curve"].append({"step": 0, "minutes": 0.0, "model": str(args.baseline)}
                               | score_held_out(args.baseline, recordings))
        write(args.json, result)
    while True:
        for meta in sorted(args.checkpoints.glob("step_*.json")):
            info = json.loads(meta.read_text())
            if info["step"] in done:
                continue
            row = {"step": info["step"], "minutes": round(info["seconds"] / 60, 2),
                   "model": str(meta.with_suffix(".onnx"))}
            row |= score_held_out(meta.with_suffix(".onnx"), recordings)
            result["curve"].append(row)
            result["curve"].sort(key=lambda r: r["step"])
            done.add(info["step"])
            write(args.json, result)
            print(f"step {row['step']} ({row['minutes']} min): held-out Dice "
                  f"{row['held_out_dice']:.3f}, worst {row['worst_recording_dice']:.3f}, "
                  f"closed empty {row['closed_predicted_empty']:.3f}, "
                  f"{row['frames_per_s']} frames/s", flush=True)
        if not args.wait_for or args.wait_for in done:
            return
        time.sleep(20)


def plot(result: dict, path: Path, then: dict | None = None) -> None:
    """Held-out Dice, the worst recording and closed frames predicted empty against training
    minutes and steps; `then`: a run continuing the first one from its end, drawn after it
    (its step 0 is the first run's last checkpoint)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curve = list(result["curve"])
    n_first = len(curve)
    if then is not None:
        last = curve[-1]
        curve += [r | {"minutes": last["minutes"] + r["minutes"], "step": last["step"] + r["step"]}
                  for r in then["curve"] if r["step"] > 0]
    minutes = [r["minutes"] for r in curve]
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    for key, style, label in (("held_out_dice", "o-", "held-out Dice (open frames)"),
                              ("worst_recording_dice", "s--", "worst held-out recording"),
                              ("closed_predicted_empty", "^:", "closed frames predicted empty")):
        ax.plot(minutes, [r[key] for r in curve], style, label=label)
    if then is not None:
        ax.axvline(minutes[n_first - 1], color="grey", lw=0.8, ls="--")
        ax.text(minutes[n_first - 1] + 0.3, 0.96, "second run", fontsize=8, color="grey")
    chosen = (result.get("candidate_checkpoint") or {}).get("step")
    for r in curve[:n_first]:
        if r["step"] == chosen:
            ax.annotate("candidate", (r["minutes"], r["held_out_dice"]), (r["minutes"] - 4, 0.70),
                        fontsize=8, arrowprops={"arrowstyle": "->", "lw": 0.8})
    ax.axhline(0.85, color="grey", lw=0.8)
    ax.text(minutes[0], 0.853, "goal 0.85", ha="left", va="bottom", fontsize=8, color="grey")
    ax.set_xlabel("training minutes (1 thread, shared 2-core machine)")
    ax.set_ylabel("score on the 10 held-out recordings")
    ax.set_ylim(0.35, 1.0)
    top = ax.secondary_xaxis("top")
    top.set_xticks(minutes[::2], [str(r["step"]) for r in curve][::2], fontsize=7)
    top.set_xlabel("steps (batch 8)")
    ax.legend(fontsize=8, loc="lower left", bbox_to_anchor=(0.35, 0.0))
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def cpu_name() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown"


if __name__ == "__main__":
    main()
