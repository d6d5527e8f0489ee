"""The chain on real clips (extract -> analyze -> tune -> classify --tuned) over a folder of
BAGLS clips with their `.meta` (the project's `bagls_clips_dev`: 64 clips of 30 frames).

    python benchmarks/real_clips.py --clips /path/to/bagls_clips_dev \
        [--tune all|clip99,clip432,...] [--budget 300] [--resume] \
        [--jsonl benchmarks/results/real_clips.jsonl]

Per clip, one JSON line: the clinic's diagnosis, the exit code and first lines of each
command, the gap's f0 and each channel's (fit, status against the gap), the flags, what is
unavailable, and the time; for the clips given to `--tune` also tune's region and class
probabilities and classify's. The last line is the summary: counts of refusals per
command, flag counts, and the healthy false-alarm rate (a pathology above 0.8 on a clip
the clinic calls healthy).

Tune runs on a pixel clip with an assumed scale: the glottal length (the axis extract
measured) is taken as `--glottal-length-cm` (default 1.5 cm; BAGLS gives no calibration),
and with a small budget (`--budget` members, region on a 3-point grid of 2 iterations) so
that a clip takes minutes, not the default's 7: the region and probabilities are those of
that budget. Commands run in-process (Typer's CliRunner), one after the other.
"""

from __future__ import annotations

import argparse
import json
import re
import time
from collections import Counter
from pathlib import Path

from typer.testing import CliRunner

from vfensemble.cli import app

ENV = {"COLUMNS": "200"}
HEALTHY = "healthy"
FALSE_ALARM_P = 0.8


def invoke(*args) -> tuple[int, str, str, float]:
    t0 = time.perf_counter()
    r = CliRunner().invoke(app, [str(a) for a in args], env=ENV)
    return r.exit_code, r.stdout, r.stderr, time.perf_counter() - t0


def probabilities(text: str) -> dict[str, float]:
    """`paralysis 0.777, healthy 0.137, ...` in a line of tune's or classify's output."""
    for line in text.splitlines():
        pairs = re.findall(r"(healthy|nodule|polyp|paralysis) ([01]\.\d+)", line)
        if len(pairs) >= 2:
            return {k: float(v) for k, v in pairs}
    return {}


def run_clip(video: Path, work: Path, tune: bool, budget: int, length_cm: float) -> dict:
    meta = json.loads(video.with_suffix(".meta").read_text())
    row = {"clip": video.stem, "diagnosis": meta.get("Subject disorder status") or "",
           "fs_hz": meta.get("Sampling rate (Hz)"), "camera": meta.get("Camera")}
    out = work / video.stem
    rc, so, se, dt = invoke("extract", video, "--out", out / "extract")
    row["extract"] = {"rc": rc, "stdout": so.splitlines()[:1], "stderr": se.strip(), "s": dt}
    if rc != 0:
        return row
    wave = out / "extract" / "waveforms.csv"
    rc, so, se, dt = invoke("analyze", wave, "--out", out / "analyze")
    row["analyze"] = {"rc": rc, "stdout": [ln for ln in so.splitlines()
                                           if not ln.startswith(" ")][:12],
                      "stderr": se.strip(), "s": dt}
    if rc == 0:
        feats = json.loads((out / "analyze" / "features.json").read_text())
        agreement = feats.get("agreement") or {}
        row["f0_gap_hz"] = feats["f0_hz"]
        row["f0_gap_uncertainty_hz"] = feats["f0_uncertainty_hz"]
        row["channels"] = {name: {"f0_hz": ch["f0_hz"],
                                  **{k: v for k, v in agreement.get("channels", {})
                                     .get(name, {}).items() if k in ("f0_fit_hz", "status")}}
                           for name, ch in feats["channels"].items()}
        row["medial_left_right"] = agreement.get("medial_left_right")
        row["flags"] = feats["flags"]
        row["unavailable"] = sorted(feats["unavailable"])
        row["cycles"] = feats["cycles"]
    if not tune:
        return row
    sidecar = json.loads((out / "extract" / "waveforms.json").read_text())
    cm_per_px = length_cm / sidecar["axis"]["length_px"]
    row["tune_cm_per_px"] = cm_per_px
    rc, so, se, dt = invoke("tune", wave, "--cm-per-px", f"{cm_per_px:.6g}", "--budget",
                            budget, "--region-grid", 3, "--region-iterations", 2,
                            "--out", out / "tune")
    row["tune"] = {"rc": rc, "stdout": so.splitlines()[:8], "stderr": se.strip(), "s": dt,
                   "probabilities": probabilities(so)}
    if rc == 0:
        row["tune"] |= answered_by(json.loads((out / "tune" / "report.json").read_text()))
        rc, so, se, dt = invoke("classify", "--tuned", out / "tune")
        row["classify"] = {"rc": rc, "stdout": so.splitlines()[:4], "stderr": se.strip(),
                           "s": dt, "probabilities": probabilities(so)}
    return row


def answered_by(rep: dict) -> dict:
    """What answered the clip's region: the posterior (its 95 % region, class probabilities,
    predictive check and what it says the clip can tell) or, where it refused or its check
    failed, the profile region (its box and pieces)."""
    post = rep.get("posterior") or {}
    out: dict = {"posterior_method": post.get("method"), "posterior_refused": post.get("refused"),
                 "predictive_check": post.get("predictive_check")}
    r95 = (post.get("regions") or {}).get("0.95")
    if r95:
        out["posterior_region_95"] = {"Q_lr": r95["Q_lr"], "Q_ap": r95["Q_ap"],
                                      "pieces": len(r95["pieces"])}
    if post.get("class_probabilities"):
        out["posterior_class_probabilities"] = post["class_probabilities"]
    for key in ("separates_classes", "class_information", "estimator", "wall_s"):
        if key in post:
            out[f"posterior_{key}"] = post[key]
    reg = rep.get("asymmetry_region")
    if reg:
        out["profile_region"] = {k: reg.get(k) for k in ("Q_lr", "Q_ap")} | {
            "pieces": len(reg.get("pieces") or [])}
    if post.get("method") == "prior":  # the plane cannot be read: the population answers
        out["posterior_unreadable"] = post.get("unreadable")
    if (rep.get("profile_region") or {}).get("unavailable"):
        out["profile_region_unavailable"] = rep["profile_region"]["unavailable"]
    out["answered_by"] = (
        "prior (plane cannot be read)" if post.get("method") == "prior" else
        "profile region" if reg and (not r95 or not (
            post.get("predictive_check") or {}).get("passed")) else
        "posterior" if r95 else None)
    return out


def summary(rows: list[dict]) -> dict:
    def refused(cmd):
        return [r["clip"] for r in rows if cmd in r and r[cmd]["rc"] != 0]

    analysed = [r for r in rows if "f0_gap_hz" in r]
    flagged_channels = sum(ch.get("status") in ("half", "double", "disagrees")
                           for r in analysed for ch in r["channels"].values())
    medial = [r for r in analysed if r.get("medial_left_right")]
    healthy_tuned = [r for r in rows if r["diagnosis"].strip().lower() == HEALTHY
                     and r.get("classify", {}).get("probabilities")]
    alarms = [r["clip"] for r in healthy_tuned
              if any(p > FALSE_ALARM_P for k, p in r["classify"]["probabilities"].items()
                     if k != "healthy")]
    return {
        "summary": True, "clips": len(rows),
        "extract_refused": refused("extract"), "analyze_refused": refused("analyze"),
        "tuned": sum("tune" in r for r in rows), "tune_refused": refused("tune"),
        "classify_refused": refused("classify"),
        "f0_unavailable": [r["clip"] for r in analysed if r["f0_gap_hz"] is None],
        "f0_flagged_short": [r["clip"] for r in analysed
                             if any(f.startswith("f0: ") for f in r["flags"])],
        "channels_flagged": flagged_channels,
        "clips_with_a_flagged_channel": sum(any(ch.get("status") in ("half", "double",
                                                                     "disagrees")
                                                for ch in r["channels"].values())
                                            for r in analysed),
        "medial_pairs_compared": len(medial),
        "medial_pairs_flagged": [r["clip"] for r in medial
                                 if not r["medial_left_right"]["agrees"]],
        "answered_by": dict(Counter(r["tune"].get("answered_by") for r in rows
                                    if r.get("tune", {}).get("rc") == 0)),
        "separates_classes": [r["clip"] for r in rows
                              if r.get("tune", {}).get("posterior_separates_classes")],
        "cannot_separate": sum(r.get("tune", {}).get("posterior_separates_classes") is False
                               for r in rows),
        "plane_unreadable": [r["clip"] for r in rows
                             if r.get("tune", {}).get("posterior_unreadable")],
        "largest_class_healthy_clips": dict(Counter(
            max(r["classify"]["probabilities"].items(), key=lambda kv: kv[1])[0]
            for r in healthy_tuned)),
        "healthy_tuned": len(healthy_tuned), "healthy_false_alarms": alarms,
        "healthy_false_alarm_rate": (len(alarms) / len(healthy_tuned)
                                     if healthy_tuned else None),
        "seconds": {cmd: sum(r[cmd]["s"] for r in rows if cmd in r)
                    for cmd in ("extract", "analyze", "tune", "classify")},
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", type=Path, required=True)
    ap.add_argument("--tune", default="", help="comma-separated clip stems to tune, or all")
    ap.add_argument("--resume", action="store_true",
                    help="keep the clips of an interrupted run (the .partial file beside --jsonl)")
    ap.add_argument("--budget", type=int, default=300)
    ap.add_argument("--glottal-length-cm", type=float, default=1.5)
    ap.add_argument("--work", type=Path, default=Path("recordings/real_clips"))
    ap.add_argument("--jsonl", type=Path, default=Path("benchmarks/results/real_clips.jsonl"))
    ap.add_argument("--redo", default="",
                    help="comma-separated clips to run again; the other rows of --jsonl are kept")
    ap.add_argument("--table", action="store_true",
                    help="print the markdown table of the --jsonl file and stop")
    args = ap.parse_args()
    if args.table:
        print(table([json.loads(ln) for ln in args.jsonl.read_text().splitlines()
                     if "summary" not in json.loads(ln)]))
        return
    videos = sorted(args.clips.glob("clip*.mp4"), key=lambda p: int(p.stem[4:]))
    if args.redo:  # run these clips again, keep the other rows of --jsonl as they are
        redo = set(args.redo.split(","))
        kept = [json.loads(ln) for ln in args.jsonl.read_text().splitlines()]
        kept = [r for r in kept if "summary" not in r and r["clip"] not in redo]
        args.jsonl.with_suffix(".partial").write_text(
            "".join(json.dumps(r) + "\n" for r in kept))
        args.resume = True
    to_tune = ({v.stem for v in videos} if args.tune == "all"
               else {s for s in args.tune.split(",") if s})
    # Rows so far go to a .partial file as each clip ends, so that a stopped run resumes
    # (--resume) instead of starting over; the JSONL itself is replaced at the end.
    partial = args.jsonl.with_suffix(".partial")
    args.jsonl.parent.mkdir(parents=True, exist_ok=True)
    rows = ([json.loads(ln) for ln in partial.read_text().splitlines()]
            if args.resume and partial.exists() else [])
    done = {r["clip"] for r in rows}
    with partial.open("a" if args.resume else "w") as f:
        for video in videos:
            if video.stem in done:
                continue
            row = run_clip(video, args.work, video.stem in to_tune, args.budget,
                           args.glottal_length_cm)
            rows.append(row)
            f.write(json.dumps(row) + "\n")
            f.flush()
            print(json.dumps({k: row.get(k) for k in ("clip", "diagnosis", "f0_gap_hz")}
                             | {c: row[c]["rc"] for c in ("extract", "analyze", "tune",
                                                          "classify") if c in row}), flush=True)
    rows.sort(key=lambda r: int(r["clip"][4:]))
    tmp = args.jsonl.with_suffix(".tmp")
    with tmp.open("w") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")
        f.write(json.dumps(summary(rows) | {"tune_budget": args.budget,
                                            "glottal_length_cm": args.glottal_length_cm,
                                            "tuned_clips": sorted(to_tune),
                                            "cpu": cpu_name()}) + "\n")
    tmp.replace(args.jsonl)
    partial.unlink()


def table(rows: list[dict]) -> str:
    """The markdown table of docs/real_clips.md: one row per clip (healthy first)."""
    def f0(r):
        if "f0_gap_hz" not in r:
            return "-"
        flagged = [k for k, ch in r["channels"].items()
                   if ch.get("status") in ("half", "double", "disagrees")]
        gap = "unavailable" if r["f0_gap_hz"] is None else f"{r['f0_gap_hz']:.0f} Hz"
        return f"{gap} ({len(flagged)})"

    def answer(r):
        t = r.get("tune")
        if t is None:
            return "not tuned"
        if t["rc"] != 0:
            return f"tune refused: {t['stderr'].split(': ', 2)[-1][:90]}"
        if t.get("answered_by") == "posterior":
            g = t["posterior_region_95"]
            sep = "" if t.get("posterior_separates_classes") else "; cannot separate the classes"
            return (f"posterior 95 %: Q_lr [{g['Q_lr'][0]:.2f}, {g['Q_lr'][1]:.2f}], Q_ap "
                    f"[{g['Q_ap'][0]:.2f}, {g['Q_ap'][1]:.2f}]{sep}")
        if t.get("answered_by", "").startswith("prior"):
            why = t["posterior_unreadable"]
            why = ("less than one cycle, no fit" if "fewer than 1 cycles" in why else
                   "the fit does not vibrate, no profile region" if "does not vibrate" in why
                   else why.split("; ")[0])
            p = t["predictive_check"].get("p_value")
            return (f"plane cannot be read ({why}; posterior check failed, p = {p:.3f}): "
                    f"population prior; cannot separate the classes")
        g = t.get("profile_region") or {}
        why = "posterior refused" if t.get("posterior_refused") else "check failed"
        return (f"profile ({why}): Q_lr [{g['Q_lr'][0]:.2f}, {g['Q_lr'][1]:.2f}], Q_ap "
                f"[{g['Q_ap'][0]:.2f}, {g['Q_ap'][1]:.2f}]" if g.get("Q_lr") else why)

    def probs(r):
        p = r.get("classify", {}).get("probabilities")
        if not p:
            return "-"
        return ", ".join(f"{k} {v:.2f}" for k, v in sorted(p.items(), key=lambda kv: -kv[1]))

    out = ["| clip | diagnosis | f0 of the gap (flagged edges) | what answered | class "
           "probabilities (classify --tuned) | rc (extract, analyze, tune, classify) | tune |",
           "|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["diagnosis"].strip().lower() != HEALTHY,
                                         int(r["clip"][4:]))):
        rcs = ", ".join(str(r[c]["rc"]) if c in r else "-"
                        for c in ("extract", "analyze", "tune", "classify"))
        secs = f"{r['tune']['s']:.0f} s" if "tune" in r else "-"
        out.append(f"| {r['clip']} | {r['diagnosis'].strip() or '(empty)'} | {f0(r)} | "
                   f"{answer(r)} | {probs(r)} | {rcs} | {secs} |")
    return "\n".join(out)


def cpu_name() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown"


if __name__ == "__main__":
    main()
