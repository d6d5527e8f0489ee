"""Calibration of a setting estimator (`vfensemble/posterior/settings.py`, e.g. the shipped
`clip30`) on held-out simulated patients of the same prior seen through the same camera
(a `tools/simulate_settings.py` folder of another seed, never trained on): expected
coverage of the 50/80/95 % regions, SBC ranks, mean widths, top-class accuracy and Brier
score against the base rates, and the rule that says when a waveform cannot separate the
classes (the estimator's `separation_min`, class information 1 − H(p)/H(base rates)): per
threshold, the top-class accuracy of the patients below and above it. Also the simulated
false-alarm rate: held-out healthy patients given a pathology above 0.8.

    python benchmarks/setting_calibration.py --setting clip30 \
        --heldout out/settings_heldout [--estimator clip30] \
        [--json benchmarks/results/clip30_calibration.json] [--figure docs/clip30_calibration.png]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
from posterior_calibration import LEVELS, SBC_BINS, SBC_DRAWS, class_scores, coverage, evaluate

from vfensemble.io import write_json_atomic
from vfensemble.plane.classify import CANONICAL_CLASSES
from vfensemble.posterior import load_estimator

ROOT = Path(__file__).resolve().parent.parent
THRESHOLDS = (0.025, 0.05, 0.075, 0.1, 0.125, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5)
#: The rule's choice: the largest threshold below which the top class is right at most
#: this much more often than always answering the prior's most common class.
RULE_MARGIN = 0.05
FALSE_ALARM_P = 0.8


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def heldout_rows(folder: Path, setting: str, names: list[str]):
    """(features (N, F), true Q (N, 2), true class index (N,), members, rows) of the
    held-out folder's sustained patients with every feature finite."""
    from vfensemble.posterior.settings import read_generated

    meta, members, rows = read_generated(folder, setting)
    ok = np.isfinite(rows[names].to_numpy()).all(axis=1)
    rows = rows[ok]
    truth = np.array([CANONICAL_CLASSES.index(c) for c in rows["label"].astype(str)])
    return (rows[names].to_numpy(dtype=np.float64),
            rows[["Q_lr", "Q_ap"]].to_numpy(dtype=np.float64), truth, members, meta)


def information(probs: np.ndarray, base: np.ndarray) -> np.ndarray:
    """1 − H(p)/H(base) per row (`posterior.api.class_information`)."""
    def ent(p):
        return -(np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0)), 0.0)).sum(axis=-1)

    return 1.0 - ent(probs) / ent(base)


def calibrate(est, feats: np.ndarray, q_true: np.ndarray, truth: np.ndarray) -> dict:
    """The calibration block of one estimator on held-out patients."""
    from scipy.stats import chisquare

    t0 = time.perf_counter()
    ev = evaluate(est, feats, q_true, np.random.default_rng(0))
    n = len(feats)
    base = np.array([est.meta["class_base_rates"][c] for c in CANONICAL_CLASSES])
    cov = coverage(ev["cred"])
    sbc = {k: float(chisquare(np.histogram(ev[k], bins=SBC_BINS,
                                           range=(0, SBC_DRAWS + 1))[0]).pvalue)
           for k in ("rank_lr", "rank_ap")}
    widths = {f"{lv:g}": {"Q_lr": float(np.nanmean(ev[f"w_lr_{lv}"])),
                          "Q_ap": float(np.nanmean(ev[f"w_ap_{lv}"]))} for lv in LEVELS}
    info = information(ev["probs"], base)
    top = ev["probs"].argmax(axis=1)
    rule = {}
    for thr in THRESHOLDS:
        lo = info < thr
        rule[f"{thr:g}"] = {
            "fraction_below": float(lo.mean()),
            "top_class_accuracy_below": float((top[lo] == truth[lo]).mean()) if lo.any()
            else None,
            "top_class_accuracy_above": float((top[~lo] == truth[~lo]).mean())
            if (~lo).any() else None}
    sep = float(est.meta.get("separation_min", 0.0))
    below = info < sep
    majority = float(base.max())
    fine = [t for t in THRESHOLDS if rule[f"{t:g}"]["top_class_accuracy_below"] is not None
            and rule[f"{t:g}"]["top_class_accuracy_below"] <= majority + RULE_MARGIN]
    choice = max(fine) if fine else None
    healthy = truth == CANONICAL_CLASSES.index("healthy")
    path_max = np.delete(ev["probs"], CANONICAL_CLASSES.index("healthy"), axis=1).max(axis=1)
    return {"patients": int(n), "coverage": cov, "sbc_chi2_p": sbc, "mean_widths": widths,
            "classes": class_scores(ev["probs"], truth, base),
            "class_information": {"percentiles_5_50_95": np.percentile(
                info, [5, 50, 95]).tolist(), "rule": rule, "rule_margin": RULE_MARGIN,
                "threshold_by_the_rule": choice, "estimator_separation_min": sep,
                "cannot_separate_fraction": float(below.mean()),
                "top_class_accuracy_cannot_separate": float((top[below] == truth[below]).mean())
                if below.any() else None,
                "top_class_accuracy_separates": float((top[~below] == truth[~below]).mean())
                if (~below).any() else None},
            "healthy_patients": int(healthy.sum()),
            "healthy_false_alarm_rate": float((path_max[healthy] > FALSE_ALARM_P).mean()),
            "healthy_max_pathology_p_percentiles_50_95_99": np.percentile(
                path_max[healthy], [50, 95, 99]).tolist(),
            "eval_s": time.perf_counter() - t0,
            "_ev": ev, "_info": info}


def check_false_alarms(est, feats: np.ndarray) -> dict:
    """The predictive check (features alone, at each patient's own frame rate) on held-out
    patients: how often an ordinary patient of the population fails it."""
    from vfensemble.kernels import init
    from vfensemble.posterior.check import load_bank, predictive_check

    init("cpu", None)
    bank = load_bank(est.meta["name"])
    names = list(est.meta["features"])
    fs_col = names.index("log_fs") if "log_fs" in names else None
    p, secs = [], []
    for i, f in enumerate(feats):
        fs = float(np.exp(f[fs_col])) if fs_col is not None else None
        out = predictive_check(None, est, bank, seed=i, feats=f, fs_hz=fs)
        p.append(out["p_value"])
        secs.append(out["wall_s"])
    p = np.array(p)
    return {"patients": len(p), "failed": int((p < 0.01).sum()),
            "false_alarm_rate": float((p < 0.01).mean()),
            "p_percentiles_5_50_95": np.percentile(p, [5, 50, 95]).tolist(),
            "seconds_per_check_median": float(np.median(secs))}


def figure(ev: dict, info: np.ndarray, truth: np.ndarray, probs: np.ndarray, base,
           path: Path, title: str, sep_min: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    lv = np.linspace(0, 1, 101)
    n = len(ev["cred"])
    band = 2 * np.sqrt(lv * (1 - lv) / n)
    ax[0].fill_between(lv, lv - band, lv + band, color="0.85")
    ax[0].plot(lv, [(ev["cred"] < a).mean() for a in lv], "C0")
    ax[0].plot([0, 1], [0, 1], "k:", lw=0.8)
    ax[0].set(xlabel="HDR level", ylabel="fraction of patients covered",
              title=f"expected coverage ({n} held-out patients)")
    top = probs.argmax(axis=1)
    edges = np.linspace(info.min(), 1, 11)
    mid, acc, cnt = [], [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = (info >= a) & (info < b + 1e-12)
        if sel.sum() >= 10:
            mid.append(0.5 * (a + b))
            acc.append((top[sel] == truth[sel]).mean())
            cnt.append(sel.sum())
    ax[1].plot(mid, acc, "o-", color="C1")
    ax[1].axhline(base.max(), color="0.5", ls="--", label="prior's most common class")
    ax[1].axvline(float(sep_min), color="C3", ls=":", label="cannot separate below")
    ax[1].set(xlabel="class information 1 - H(p)/H(base rates)",
              ylabel="top-class accuracy", title="when the classes can be told", ylim=(0, 1))
    ax[1].legend(fontsize=8)
    bins = np.linspace(0, 1, 11)
    onehot = truth[:, None] == np.arange(probs.shape[1])[None]
    pp, oo = probs.ravel(), onehot.ravel()
    idx = np.clip(np.digitize(pp, bins) - 1, 0, 9)
    xs = [pp[idx == i].mean() for i in range(10) if (idx == i).sum() >= 20]
    ys = [oo[idx == i].mean() for i in range(10) if (idx == i).sum() >= 20]
    ax[2].plot(xs, ys, "o-", color="C2")
    ax[2].plot([0, 1], [0, 1], "k:", lw=0.8)
    ax[2].set(xlabel="class probability", ylabel="observed frequency",
              title="reliability (4 classes pooled)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--setting", default="clip30")
    ap.add_argument("--heldout", type=Path, default=ROOT / "out" / "settings_heldout")
    ap.add_argument("--estimator", default=None, help="shipped name or .npz (default: "
                                                      "the setting's name)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument("--check-patients", type=int, default=0,
                    help="also run the predictive check (features alone) on the first N "
                         "held-out patients: its false-alarm rate")
    args = ap.parse_args()
    est = load_estimator(args.estimator or args.setting)
    names = list(est.meta["features"])
    feats, q, truth, members, gen = heldout_rows(args.heldout, args.setting, names)
    res = calibrate(est, feats, q, truth)
    ev, info = res.pop("_ev"), res.pop("_info")
    res = {"setting": args.setting, "estimator": est.meta["name"], "cpu": cpu_name(),
           "heldout": {"folder": str(args.heldout), "seed": gen["seed"],
                       "members": int(len(members)),
                       "sustained_fraction": float(members["sustained"].mean())},
           "estimator_meta": {k: est.meta.get(k) for k in (
               "training_rows", "sweep_members", "train_s", "ensemble_train_s",
               "temperature", "class_base_rates", "hidden", "hidden_layers")},
           **res}
    if args.check_patients:
        res["predictive_check_heldout"] = check_false_alarms(est, feats[:args.check_patients])
    if args.figure:
        base = np.array([est.meta["class_base_rates"][c] for c in CANONICAL_CLASSES])
        figure(ev, info, truth, ev["probs"], base, args.figure,
               f"{args.setting}: {est.meta['name']} on held-out simulated patients",
               est.meta.get("separation_min", 0.0))
    if args.json:
        write_json_atomic(args.json, res)
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
