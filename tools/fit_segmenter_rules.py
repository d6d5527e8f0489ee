"""Choose the network segmenter's inference rules on the fitting part of the BAGLS
development split, never on `vfensemble.hsv.devset.HOLDOUT_IDS`, unless
`--include-holdout` is given (for a network trained on all recordings: the final fit, which
has no held-out score of its own).

    python tools/fit_segmenter_rules.py --data /path/to/bagls_dev [--model net.onnx] \
        [--json benchmarks/results/segmenter_rules.json] [--include-holdout]

Six rules of `vfensemble.hsv.network` are searched on a grid: the locating pass's
`DETECT_LOGIT`, the segmenting pass's `MASK_LOGIT` and `MIN_REGION_FRACTION`, and the
closed-frame rule's `MIN_OPEN_FRACTION`, `MIN_PEAK_LOGIT` and `MIN_PEAK_LOGIT_CLIP_CROP` (for
frames segmented at the clip's crop). A grid point scores the mean Dice over open frames
(non-empty expert mask), less the shortfall of the fraction of closed frames predicted empty
below `CLOSED_TARGET` (the issue asks for both; the target keeps a margin over its 0.8 for
recordings not tuned on). Leave-one-recording-out cross-validation says what the choice
is worth on recordings it was not made on: for each fitting recording, the grid point best
on the other recordings segments it, and the pooled frames are scored. Prints the best grid
point on all fitting recordings (the values to ship) with its scores, those of the rules
before, and the cross-validated ones. Grid points that segment anything on flat noise
frames (no glottis) are not eligible.
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np

from vfensemble.hsv import network
from vfensemble.hsv.devset import HOLDOUT_IDS, dice_scores, read_recording_folder, recording_folders

DETECT = (0.0, 1.0, 2.0, 3.0)
MASK = (-0.5, 0.0, 0.5, 1.0)
MIN_REGION = (0.0, 5e-5, 2e-4)
MIN_OPEN = (0.0, 2.5e-4, 5e-4, 1e-3, 2e-3)
MIN_PEAK = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0)
MIN_PEAK_CLIP = (6.0, 7.0, 8.0, 10.0)
CLOSED_TARGET = 0.9  # closed frames predicted empty, with a margin over the 0.8


def candidates(recording, logits: tuple[list, np.ndarray], mask_logit: float,
               min_region: float) -> list[tuple]:
    """Per frame: (Dice if kept or None for a closed expert mask, area fraction, peak logit,
    segmented at the clip's crop) of its glottis regions (area 0 where no crop was found),
    from `network.frame_logits`' pair."""
    out = []
    for i, (z, at_clip) in enumerate(zip(*logits, strict=True)):
        truth = recording.masks[i]
        mask = network.glottis_regions(z, mask_logit, min_region) if z is not None else None
        if mask is None or not mask.any():
            out.append((0.0 if truth.any() else None, 0.0, -np.inf, at_clip))
            continue
        dice = dice_scores(mask[None], truth[None])[0]
        out.append((float(dice[0]) if dice.size else None, float(mask.mean()),
                    float(z[mask].max()), at_clip))
    return out


def tallies(frames: list[tuple], min_open: float, min_peak: float, min_peak_clip: float
            ) -> np.ndarray:
    """(Dice sum, open frames, closed frames predicted empty, closed frames) of one recording."""
    t = np.zeros(4)
    for dice, area, peak, at_clip in frames:
        keep = area > 0 and network.is_open(area, peak, min_open,
                                            min_peak_clip if at_clip else min_peak)
        if dice is None:
            t[2:] += (not keep, 1)
        else:
            t[:2] += (dice if keep else 0.0, 1)
    return t


def score(t: np.ndarray) -> tuple[float, float, float]:
    """(score, mean Dice over open frames, fraction of closed frames predicted empty) of
    pooled tallies: the score is the Dice less the shortfall of closed frames predicted empty
    below `CLOSED_TARGET`."""
    dice, closed = t[0] / max(t[1], 1), t[2] / max(t[3], 1)
    return dice - max(0.0, CLOSED_TARGET - closed), dice, closed


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--model", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--include-holdout", action="store_true",
                    help="fit on all recordings, the held-out ones too (for a network trained "
                         "on all of them)")
    args = ap.parse_args()
    recordings = [read_recording_folder(f) for f in recording_folders(args.data)
                  if args.include_holdout or int(f.name.rsplit("_", 1)[-1]) not in HOLDOUT_IDS]
    net = network.load_network(args.model)
    # Frames without any glottis-like structure (flat tissue with noise) must stay empty: a
    # grid point that segments one is not eligible.
    flat = 120 + np.random.default_rng(0).normal(0, 3, (4, 256, 256))
    flat_bad: set[tuple] = set()
    # per grid point: tallies (recordings, 4)
    table: dict[tuple, np.ndarray] = {}
    for detect in DETECT:
        logits = [network.frame_logits(r.frames, net, detect) for r in recordings]
        flat_logits = network.frame_logits(flat, net, detect)
        for mask_logit, min_region in itertools.product(MASK, MIN_REGION):
            flat_frames = [(None, float(m.mean()), float(z[m].max()) if m.any() else -np.inf,
                            at_clip)
                           for z, at_clip in zip(*flat_logits, strict=True) if z is not None
                           for m in [network.glottis_regions(z, mask_logit, min_region)]]
            frames = [candidates(r, z, mask_logit, min_region)
                      for r, z in zip(recordings, logits, strict=True)]
            for rule in itertools.product(MIN_OPEN, MIN_PEAK, MIN_PEAK_CLIP):
                g = (detect, mask_logit, min_region, *rule)
                table[g] = np.array([tallies(f, *rule) for f in frames])
                if tallies(flat_frames, *rule)[2] < len(flat_frames):
                    flat_bad.add(g)
        print(f"detect logit {detect} done", flush=True)
    grid = [g for g in table if g not in flat_bad]
    best = max(grid, key=lambda g: score(table[g].sum(axis=0))[0])
    cv = np.zeros(4)
    chosen: dict[str, int] = {}
    for k in range(len(recordings)):
        g = max(grid, key=lambda g: score(table[g].sum(axis=0) - table[g][k])[0])
        chosen[str(g)] = chosen.get(str(g), 0) + 1
        cv += table[g][k]
    names = ("detect_logit", "mask_logit", "min_region_fraction", "min_open_fraction",
             "min_peak_logit", "min_peak_logit_clip_crop")

    def scored(t: np.ndarray) -> dict:
        s = score(t)
        return {"score": round(s[0], 4), "mean_dice_open": round(s[1], 4),
                "closed_predicted_empty": round(s[2], 4)}

    before = (network.DETECT_LOGIT, network.MASK_LOGIT, network.MIN_REGION_FRACTION,
              network.MIN_OPEN_FRACTION, network.MIN_PEAK_LOGIT,
              network.MIN_PEAK_LOGIT_CLIP_CROP)
    result = {
        "model": str(args.model or network.default_model().name),
        "recordings": len(recordings),
        "held_out_included": args.include_holdout,
        "grid": dict(zip(names, (DETECT, MASK, MIN_REGION, MIN_OPEN, MIN_PEAK, MIN_PEAK_CLIP),
                         strict=True)),
        "score": f"mean Dice over open fitting frames less the shortfall of closed fitting "
                 f"frames predicted empty below {CLOSED_TARGET}",
        "best": dict(zip(names, best, strict=True)) | scored(table[best].sum(axis=0)),
        "rules_before": dict(zip(names, before, strict=True))
        | (scored(table[before].sum(axis=0)) if before in table else {}),
        "leave_one_recording_out": scored(cv),
        "choices_per_fold": chosen,
        "grid_points_segmenting_flat_noise": len(flat_bad),
    }
    print(json.dumps(result, indent=1))
    if args.json is not None:
        tmp = args.json.with_suffix(".tmp")
        tmp.write_text(json.dumps(result, indent=1) + "\n")
        tmp.replace(args.json)


if __name__ == "__main__":
    main()
