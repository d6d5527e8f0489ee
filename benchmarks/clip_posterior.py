"""The clip posterior (the default prior's `clip30_perfold`, docs/posterior.md) on real
BAGLS clips: per clip, extract (the shipped segmentation), the waveform in cm at an assumed
glottal length (BAGLS gives no calibration: `--glottal-length-cm`, default 1.5 cm as
benchmarks/real_clips.py), then `posterior.report.posterior_answer` (the estimator chosen
from the frame rate and length, its predictive check): the class probabilities, whether the
clip can separate the classes, the regions, the time. Summary: the healthy false-alarm rate
(a pathology above 0.8 on a clip the clinic calls healthy) and how many clips cannot
separate the classes.

    python benchmarks/clip_posterior.py --clips .../bagls_clips_dev \
        [--only clip99,clip432] [--jsonl benchmarks/results/clip_posterior.jsonl]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from typer.testing import CliRunner

from vfensemble.cli import app

FALSE_ALARM_P = 0.8


def extract_target(video: Path, work: Path, length_cm: float) -> tuple[dict, object | None]:
    """(row, waveform in cm or None) of a clip: `extract` into work/<clip>, the scale from
    the assumed glottal length over the sidecar's axis, then the waveform `tune` reads
    (`load_target`); a refusal is the row's "refused" and None."""
    from vfensemble.cli.tune import load_target
    from vfensemble.errors import VfError

    meta = json.loads(video.with_suffix(".meta").read_text())
    row = {"clip": video.stem, "diagnosis": (meta.get("Subject disorder status") or "").strip(),
           "fs_hz": meta.get("Sampling rate (Hz)")}
    r = CliRunner().invoke(app, ["extract", str(video), "--out", str(work / video.stem)])
    row["extract_rc"] = r.exit_code
    if r.exit_code != 0:
        row["refused"] = (r.stderr or r.stdout).strip().splitlines()[-1:]
        return row, None
    wave = work / video.stem / "waveforms.csv"
    side = json.loads(wave.with_suffix(".json").read_text())
    cm_per_px = length_cm / side["axis"]["length_px"]
    row["cm_per_px"] = cm_per_px
    try:
        return row, load_target(wave, cm_per_px)
    except VfError as exc:
        row["refused"] = str(exc)
        return row, None


def run_clip(video: Path, work: Path, length_cm: float) -> dict:
    from vfensemble.posterior.report import posterior_answer

    t0 = time.perf_counter()
    row, target = extract_target(video, work, length_cm)
    if target is None:
        return row
    t1 = time.perf_counter()
    post, block = posterior_answer(target)
    row["posterior_s"] = time.perf_counter() - t1
    row["extract_s"] = t1 - t0
    if post is None:
        row["refused"] = block["refused"]
        return row
    chk = block["predictive_check"]
    row.update({"estimator": block["estimator"],
                "class_probabilities": block["class_probabilities"],
                "class_information": block["class_information"],
                "separates_classes": block["separates_classes"],
                "region_95": {k: block["regions"]["0.95"][k] for k in ("Q_lr", "Q_ap")},
                "pieces_95": len(block["regions"]["0.95"]["pieces"]),
                "check_passed": chk.get("passed"), "check_p": chk.get("p_value"),
                "notes": block["notes"]})
    return row


def summary(rows: list[dict]) -> dict:
    done = [r for r in rows if "class_probabilities" in r]
    healthy = [r for r in done if r["diagnosis"].lower() == "healthy"]

    def path_max(r):
        return max(p for c, p in r["class_probabilities"].items() if c != "healthy")

    alarms = [r["clip"] for r in healthy if path_max(r) > FALSE_ALARM_P]
    return {"summary": True, "clips": len(rows), "answered": len(done),
            "refused": [r["clip"] for r in rows if "refused" in r],
            "healthy_answered": len(healthy), "healthy_false_alarms": alarms,
            "healthy_false_alarm_rate": len(alarms) / len(healthy) if healthy else None,
            "healthy_max_pathology_p": max((path_max(r) for r in healthy), default=None),
            "cannot_separate": sum(not r["separates_classes"] for r in done),
            "check_failed": [r["clip"] for r in done if r["check_passed"] is False],
            "top_class_counts": {c: sum(max(r["class_probabilities"],
                                            key=r["class_probabilities"].get) == c
                                        for r in done)
                                 for c in ("healthy", "nodule", "polyp", "paralysis")},
            "posterior_s_max": max((r["posterior_s"] for r in done), default=None)}


def main() -> None:
    from vfensemble.kernels import init

    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", type=Path, required=True)
    ap.add_argument("--only", default="", help="comma-separated clip stems")
    ap.add_argument("--glottal-length-cm", type=float, default=1.5)
    ap.add_argument("--work", type=Path, default=Path("recordings/clip_posterior"))
    ap.add_argument("--jsonl", type=Path,
                    default=Path("benchmarks/results/clip_posterior.jsonl"))
    args = ap.parse_args()
    init("cpu", None)
    only = {s for s in args.only.split(",") if s}
    rows = []
    for video in sorted(args.clips.glob("clip*.mp4"), key=lambda p: int(p.stem[4:])):
        if only and video.stem not in only:
            continue
        row = run_clip(video, args.work, args.glottal_length_cm)
        rows.append(row)
        print(json.dumps({k: row.get(k) for k in ("clip", "diagnosis", "class_probabilities",
                                                  "separates_classes", "check_p",
                                                  "refused")}), flush=True)
    args.jsonl.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.jsonl.with_suffix(".tmp")
    with tmp.open("w") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")
        f.write(json.dumps(summary(rows) | {"glottal_length_cm": args.glottal_length_cm})
                + "\n")
    tmp.replace(args.jsonl)
    print(json.dumps(summary(rows), indent=1))


if __name__ == "__main__":
    main()
