"""Why real clips read as pathology under a clip estimator (docs/posterior.md, section 8).

The left/right asymmetry of the edges the segmentation extracts from real BAGLS clips,
beside that of the simulated patients the estimator (`--estimator`, default
`clip30_perfold`) was trained on, and its posterior of the real clips after removing,
in turn, what the glottal axis and the folds' left/right difference put into the waveform.

Per real clip (the chain of benchmarks/clip_posterior.py: `extract`, the waveform in cm at
an assumed 1.5 cm glottis, the first 30 frames) and per simulated patient of a
tools/simulate_settings.py folder (`--settings clip30`): the clip features
(`observe.clip_features`), and from their first harmonics per segment the log amplitude
ratio right/left and the phase of the right edge against the left one's mirror image
(0 for mirror-symmetric folds, whatever the phase along the glottis). The clip posterior
(features only, 2000 draws, no predictive check) of every real clip as extracted, with
each segment's edges shifted so that their mean midline is 0 (an axis off the folds'
midline), and with both folds replaced by their mean half-opening (no left/right
difference at all).

    python tools/simulate_settings.py out/settings_pf --members 50000 --settings clip30 \
        --prior population_perfold
    python benchmarks/clip_asymmetry.py --clips .../bagls_clips_dev --settings out/settings_pf \
        [--json benchmarks/results/clip_asymmetry.json]
    # under the second prior: out/settings (--prior population), --estimator clip30 \
    #   --json benchmarks/results/clip_asymmetry_population.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from clip_posterior import extract_target

from vfensemble.io import write_json_atomic

SEGMENTS = ("ventral", "medial", "dorsal")
PERCENTILES = (10, 50, 90)


def real_clips(clips: Path, work: Path, length_cm: float) -> list[dict]:
    """The clips of benchmarks/clip_posterior.py's 54 (`extract` and the waveform reader
    accept them; those with an edge the segmentation holds constant, on which the chain's
    predictive check fails, docs/real_clips.md, are left out as there): name, diagnosis,
    frame rate (Hz) and the first 30 frames (30, 6) in cm."""
    out = []
    for video in sorted(clips.glob("clip*.mp4"), key=lambda p: int(p.stem[4:])):
        row, wf = extract_target(video, work, length_cm)
        if wf is None:
            continue
        frames = np.asarray(wf.data, dtype=np.float64)[:30]
        if np.ptp(frames, axis=0).min() == 0:
            continue
        out.append({"clip": row["clip"], "diagnosis": row["diagnosis"],
                    "fs_hz": float(row["fs_hz"]), "frames": frames})
    return out


def asymmetry(f: np.ndarray, names: list[str]) -> dict[str, np.ndarray]:
    """Per segment, of clip features f (N, F): log |h1 right| / |h1 left| and the phase
    (rad) of h1 right against −h1 left."""
    def h1(ch: str) -> np.ndarray:
        return f[:, names.index(f"{ch}_h1_re")] + 1j * f[:, names.index(f"{ch}_h1_im")]

    out = {}
    with np.errstate(all="ignore"):
        for s in SEGMENTS:
            left, right = h1(f"left_{s}"), h1(f"right_{s}")
            out[f"log_amplitude_ratio_{s}"] = np.log(np.abs(right) / np.abs(left))
            out[f"phase_rad_{s}"] = np.angle(right / -left)
    return out


def percentiles(a: np.ndarray) -> list[float]:
    a = a[np.isfinite(a)]
    return [round(float(v), 3) for v in np.percentile(a, PERCENTILES)]


def top_classes(frames: np.ndarray, fs: np.ndarray, healthy: np.ndarray, est) -> dict:
    """Top-class counts (all clips, the healthy ones) and the mean p(healthy) of the
    healthy clips, of the clip posterior of waveforms `frames` (N, 30, 6)."""
    from vfensemble.posterior.api import from_features
    from vfensemble.posterior.observe import clip_features

    f = clip_features(frames, fs)
    tops, tops_h, p_h = {}, {}, []
    for i in range(len(f)):
        if not np.isfinite(f[i]).all():
            continue
        p = from_features(f[i], est, samples=2000).class_probabilities
        top = max(p, key=p.get)
        tops[top] = tops.get(top, 0) + 1
        if healthy[i]:
            tops_h[top] = tops_h.get(top, 0) + 1
            p_h.append(p["healthy"])
    return {"top_class": tops, "top_class_healthy_clips": tops_h,
            "mean_p_healthy_healthy_clips": round(float(np.mean(p_h)), 3)}


def main() -> None:
    from vfensemble.kernels import init
    from vfensemble.posterior.api import _shipped
    from vfensemble.posterior.observe import clip_features
    from vfensemble.posterior.settings import read_generated

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=Path, required=True)
    ap.add_argument("--settings", type=Path, required=True,
                    help="a tools/simulate_settings.py folder with the clip30 setting")
    ap.add_argument("--glottal-length-cm", type=float, default=1.5)
    ap.add_argument("--work", type=Path, default=Path("recordings/clip_asymmetry"))
    ap.add_argument("--json", type=Path, default=Path("benchmarks/results/clip_asymmetry.json"))
    ap.add_argument("--estimator", default="clip30_perfold",
                    help="a shipped clip estimator; --settings must hold its prior's patients")
    args = ap.parse_args()
    init("cpu", None)
    est = _shipped(args.estimator)
    names = list(est.meta["features"])
    clips = real_clips(args.clips, args.work, args.glottal_length_cm)
    x = np.stack([c["frames"] for c in clips])
    fs = np.array([c["fs_hz"] for c in clips])
    healthy = np.array([c["diagnosis"].lower() == "healthy" for c in clips])
    real = asymmetry(clip_features(x, fs), names)
    spec, _, sub = read_generated(args.settings, "clip30")
    sim_names = list(spec["setting"]["feature_names"])
    if sim_names != names:
        raise SystemExit(f"{args.settings}: its clip30 features are not {args.estimator}'s")
    if spec["prior"] != est.meta["prior"]:
        raise SystemExit(f"{args.settings}: prior {spec['prior']!r}; {args.estimator} was "
                         f"trained under {est.meta['prior']!r}")
    sim = asymmetry(sub[names].to_numpy(dtype=np.float64), names)
    sim_healthy = sub["label"].astype(str).to_numpy() == "healthy"
    table = {k: {"real_all": percentiles(real[k]), "real_healthy": percentiles(real[k][healthy]),
                 "simulated_all": percentiles(sim[k]),
                 "simulated_healthy": percentiles(sim[k][sim_healthy])} for k in real}
    mid = 0.5 * (x[..., :3] + x[..., 3:]).mean(axis=1, keepdims=True)  # (N, 1, 3)
    half = 0.5 * (x[..., 3:] - x[..., :3])
    result = {
        "what": __doc__.splitlines()[0], "estimator": args.estimator,
        "prior": est.meta["prior"],
        "percentiles": list(PERCENTILES),
        "real_clips": len(clips), "real_healthy": int(healthy.sum()),
        "simulated": len(sub), "simulated_healthy": int(sim_healthy.sum()),
        "asymmetry": table,
        "posterior": {
            "as_extracted": top_classes(x, fs, healthy, est),
            "midline_centred": top_classes(x - np.concatenate([mid, mid], axis=-1), fs,
                                           healthy, est),
            "left_right_symmetrized": top_classes(np.concatenate([-half, half], axis=-1), fs,
                                                  healthy, est)},
        "glottal_length_cm": args.glottal_length_cm,
    }
    write_json_atomic(args.json, result)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
