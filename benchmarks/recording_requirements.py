"""What a recording must hold (the posterior issue, section 6): the width of the 95 %
region and the top-class accuracy as functions of duration, camera noise, frame rate and
the number of probe positions along the glottis, one thing varied at a time around the
baseline (1 px, 256 ms, 2000 frames/s, 3 probes; `posterior.settings.RECORDING`).

One estimator per setting (one mixture density network, `--hidden` units, trained by
tools/train_posterior.py --setting on the same simulated patients, seen through each
setting's camera: tools/simulate_settings.py), each calibrated on the same held-out
patients (another seed) so that the widths are those of calibrated regions. Writes
benchmarks/results/recording_requirements.json and docs/recording_requirements.png and
prints the docs table.

    python tools/simulate_settings.py out/settings --members 50000 --settings rec
    python tools/simulate_settings.py out/settings_heldout --members 3000 --seed 8 \
        --settings rec
    python benchmarks/recording_requirements.py [--epochs 15 --hidden 64 --members 20000]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from setting_calibration import calibrate, cpu_name, heldout_rows

from vfensemble.io import write_json_atomic
from vfensemble.posterior import load_estimator
from vfensemble.posterior.settings import RECORDING

ROOT = Path(__file__).resolve().parent.parent
#: (panel, x value, unit) of every setting: what it varies against the baseline.
AXES = {
    "rec_30f_4k": ("duration", 7.5, "ms"), "rec_64ms": ("duration", 64, "ms"),
    "rec_128ms": ("duration", 128, "ms"), "rec_base": ("baseline", None, ""),
    "rec_1s": ("duration", 1000, "ms"), "rec_noise_0.5": ("noise", 0.5, "px"),
    "rec_noise_2": ("noise", 2, "px"), "rec_4k": ("frame rate", 4000, "Hz"),
    "rec_8k": ("frame rate", 8000, "Hz"), "rec_probes_5": ("probes", 5, ""),
    "rec_probes_7": ("probes", 7, ""),
}
BASELINE = {"duration": 256, "noise": 1, "frame rate": 2000, "probes": 3}


def train(name: str, args) -> Path:
    out = args.work / name
    npz = out / f"{name}.npz"
    if not npz.exists():
        cmd = [sys.executable, str(ROOT / "tools" / "train_posterior.py"), str(args.train),
               "--setting", name, "--name", name, "--out", str(out), "--epochs",
               str(args.epochs), "--hidden", str(args.hidden), "--batch", "1024", "--lr",
               "3e-3", "--max-members", str(args.members), "--no-bank"]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return npz


def generation_times(folder: Path) -> dict:
    rows = [json.loads(line) for line in (folder / "timing.jsonl").read_text().splitlines()]
    keys = sorted({k for r in rows for k in r if k.endswith("_s")})
    return {"shards_logged": len(rows), **{k: float(sum(r.get(k, 0.0) for r in rows))
                                           for k in keys}}


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base = next(r for r in rows if r["setting"] == "rec_base")
    panels = ("duration", "noise", "frame rate", "probes")
    fig, ax = plt.subplots(2, 4, figsize=(15, 6.5), sharey="row")
    for j, panel in enumerate(panels):
        pts = sorted([(r["x"], r) for r in rows if r["panel"] == panel]
                     + [(BASELINE[panel], base)], key=lambda t: t[0])
        x = [p[0] for p in pts]
        w_lr = [p[1]["width_95"]["Q_lr"] for p in pts]
        w_ap = [p[1]["width_95"]["Q_ap"] for p in pts]
        acc = [p[1]["top_class_accuracy"] for p in pts]
        ax[0, j].plot(x, w_ap, "o-", label="Q_ap")
        ax[0, j].plot(x, w_lr, "s-", label="Q_lr")
        ax[1, j].plot(x, acc, "o-", color="C2", label="top class right")
        ax[1, j].axhline(base["majority_rate"], color="0.5", ls="--",
                         label="prior's most common class")
        for a in ax[:, j]:
            a.axvline(BASELINE[panel], color="0.8", lw=4, zorder=0)
            if panel in ("duration", "frame rate"):
                a.set_xscale("log")
            a.set_xticks(x)
            a.set_xticklabels([f"{v:g}" for v in x])
            a.minorticks_off()
        unit = {"duration": "ms", "noise": "px rms", "frame rate": "frames/s",
                "probes": "positions along the glottis"}[panel]
        ax[1, j].set_xlabel(f"{panel} ({unit})")
        ax[0, j].set_title(f"{panel} (others at baseline)")
    ax[0, 0].set_ylabel("mean width of the 95 % region")
    ax[1, 0].set_ylabel("top-class accuracy (held out)")
    ax[1, 0].set_ylim(0, 1)
    ax[0, 0].legend()
    ax[1, 0].legend(fontsize=8, loc="lower right")
    fig.suptitle("What a recording must hold: calibrated posteriors, one estimator per "
                 "setting, one thing varied at a time (grey: baseline 256 ms, 1 px, "
                 "2000 frames/s, 3 probes)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown(res: dict) -> str:
    thr = res["settings"][0].get("cannot_separate_threshold", res["settings"][0].get(
        "separation_min", 0.0))
    head = ("| setting | varied | 95 % width Q_lr | 95 % width Q_ap | top class right | "
            f"Brier (base rates) | class information below {thr:g} | coverage 50/80/95 % |\n"
            "|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in res["settings"]:
        var = ("baseline" if r["panel"] == "baseline"
               else f"{r['panel']} {r['x']:g} {r['unit']}".strip())
        cov = "/".join(f"{100 * r['coverage'][k]:.1f}" for k in ("0.5", "0.8", "0.95"))
        lines.append(f"| {r['setting']} | {var} | {r['width_95']['Q_lr']:.3f} | "
                     f"{r['width_95']['Q_ap']:.3f} | {r['top_class_accuracy']:.3f} | "
                     f"{r['brier']:.3f} ({r['brier_base_rates']:.3f}) | "
                     f"{100 * r['cannot_separate_fraction']:.0f} % | {cov} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--train", type=Path, default=ROOT / "out" / "settings")
    ap.add_argument("--heldout", type=Path, default=ROOT / "out" / "settings_heldout")
    ap.add_argument("--work", type=Path, default=ROOT / "out" / "rec_est")
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--hidden", type=int, default=64)
    ap.add_argument("--members", type=int, default=20000,
                    help="train on the members with id below this (of the folder's)")
    ap.add_argument("--json", type=Path,
                    default=ROOT / "benchmarks" / "results" / "recording_requirements.json")
    ap.add_argument("--figure", type=Path,
                    default=ROOT / "docs" / "recording_requirements.png")
    ap.add_argument("--markdown", action="store_true", help="print the table and stop")
    args = ap.parse_args()
    if args.markdown:
        print(markdown(json.loads(args.json.read_text())))
        return
    common = float(load_estimator("clip30").meta["separation_min"])
    rows = []
    for name in RECORDING:
        t0 = time.perf_counter()
        est = load_estimator(str(train(name, args)))
        names = list(est.meta["features"])
        feats, q, truth, members, gen = heldout_rows(args.heldout, name, names)
        cal = calibrate(est, feats, q, truth)
        info = cal.pop("_info")
        cal.pop("_ev")
        panel, x, unit = AXES[name]
        row = {"setting": name, "panel": panel, "x": x, "unit": unit,
               **RECORDING[name].describe(), "features": len(names),
               "training_rows": est.meta["training_rows"], "train_s": est.meta["train_s"],
               "temperature": est.meta["temperature"], "heldout_patients": cal["patients"],
               "coverage": {k: v["empirical"] for k, v in cal["coverage"].items()},
               "width_95": cal["mean_widths"]["0.95"],
               "width_50": cal["mean_widths"]["0.5"],
               "top_class_accuracy": cal["classes"]["top_class_accuracy"],
               "majority_rate": cal["classes"]["chance_accuracy_majority"],
               "brier": cal["classes"]["brier"],
               "brier_base_rates": cal["classes"]["brier_base_rates"],
               "mean_p_true": cal["classes"]["mean_p_true"],
               "separation_min": est.meta.get("separation_min", 0.0),
               "cannot_separate_fraction_own_rule": float(
                   (info < est.meta.get("separation_min", 0.0)).mean()),
               # One threshold for every setting (the shipped clip30's), so that the
               # column compares recordings, not the rule's noise per setting.
               "cannot_separate_fraction": float((info < common).mean()),
               "cannot_separate_threshold": common,
               "healthy_false_alarm_rate": cal["healthy_false_alarm_rate"],
               "wall_s": time.perf_counter() - t0}
        rows.append(row)
        print(json.dumps({k: row[k] for k in ("setting", "coverage", "width_95",
                                              "top_class_accuracy")}), flush=True)
    res = {"cpu": cpu_name(), "threads": 2,
           "network": {"hidden": args.hidden, "hidden_layers": 3, "components": 8,
                       "epochs": args.epochs, "networks_per_setting": 1},
           "training_members": args.members,
           "generated_members": int(json.loads((args.train / "settings.json").read_text())[
               "members"]),
           "heldout_members": int(json.loads((args.heldout / "settings.json").read_text())[
               "members"]),
           "generation_s": generation_times(args.train),
           "settings": rows}
    write_json_atomic(args.json, res)
    figure(rows, args.figure)
    print(markdown(res))


if __name__ == "__main__":
    main()
