"""Calibration of the amortized posterior (docs/posterior.md): on held-out simulated
patients drawn from the prior and never trained on (by default the per-fold prior's
benchmarks/specs/population_perfold_heldout.toml; 1 px noise, 256 ms at 2000 frames/s),
the expected coverage of the 50/80/95 % highest-density regions (Hermans et al. 2022),
SBC rank histograms of Q_lr and Q_ap (Talts et al. 2018), the top-class accuracy and
Brier score against the prior's base rates, the mean region widths; the same on the 8
calibration twins beside the profile region's numbers
(benchmarks/results/region_calibration.jsonl) and on the thesis twins; the inference
time with the predictive check. Writes benchmarks/results/posterior_perfold_calibration.json
and docs/posterior_calibration_perfold.png.

    vfensemble sweep benchmarks/specs/population_perfold_heldout.toml --out out/perfold_heldout
    python benchmarks/posterior_calibration.py --training out/perfold_1e6
    # the second prior's estimator:
    python benchmarks/posterior_calibration.py --estimator population \
        --heldout out/population_heldout --heldout-spec benchmarks/specs/population_heldout.toml \
        --training out/population --json benchmarks/results/posterior_calibration.json \
        --figure docs/posterior_calibration.png --prior-figure docs/posterior_prior.png
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from vfensemble.io import write_json_atomic
from vfensemble.plane.classify import CANONICAL_CLASSES, default_classifier
from vfensemble.posterior import load_estimator, posterior
from vfensemble.posterior.estimator import credibility, hdr_threshold
from vfensemble.posterior.observe import FEATURES
from vfensemble.tuning.twins import CALIBRATION_DIR, SYNTHETIC_DIR
from vfensemble.waveform import read_waveform

LEVELS = (0.5, 0.8, 0.95)
DRAWS = 2000
SBC_DRAWS = 99
SBC_BINS = 20
ROOT = Path(__file__).resolve().parent.parent


def heldout(path: Path, spec_path: Path = ROOT / "benchmarks/specs/population_heldout.toml"):
    from vfensemble.sweep.run import read_members, run_sweep
    from vfensemble.sweep.spec import load_spec

    spec = load_spec(spec_path)
    t0 = time.perf_counter()
    if not (path / "sweep.json").exists():
        run_sweep(spec, path, resume=path.exists(), progress=False)
    df = read_members(path)
    return df, time.perf_counter() - t0


def evaluate(est, feats: np.ndarray, q_true: np.ndarray, rng: np.random.Generator,
             chunk: int = 250) -> dict[str, np.ndarray]:
    """Per patient: the credibility of the truth, SBC ranks, HDR widths, class
    probabilities (N, 4)."""
    clf = default_classifier()
    out: dict[str, list] = {"cred": [], "rank_lr": [], "rank_ap": [], "probs": []}
    for lv in LEVELS:
        out[f"w_lr_{lv}"] = []
        out[f"w_ap_{lv}"] = []
    for s in range(0, len(feats), chunk):
        mix = est.mixture(feats[s:s + chunk])
        qt = q_true[s:s + chunk]
        q = mix.sample(DRAWS, rng)
        ld = mix.log_density_q(q)
        ld_t = mix.log_density_q(qt[:, None, :])[:, 0]
        out["cred"].append(credibility(ld, ld_t))
        sb = q[:, :SBC_DRAWS]
        out["rank_lr"].append((sb[..., 0] < qt[:, None, 0]).sum(axis=1))
        out["rank_ap"].append((sb[..., 1] < qt[:, None, 1]).sum(axis=1))
        for lv in LEVELS:
            thr = hdr_threshold(ld, lv)
            inside = ld >= thr[:, None]
            for j, name in ((0, "lr"), (1, "ap")):
                v = np.where(inside, q[..., j], np.nan)
                out[f"w_{name}_{lv}"].append(np.nanmax(v, axis=1) - np.nanmin(v, axis=1))
        lab = clf.predict(q[..., 0].ravel(), q[..., 1].ravel()).labels.astype(str).reshape(
            q.shape[:2])
        out["probs"].append(np.stack([(lab == c).mean(axis=1) for c in CANONICAL_CLASSES],
                                     axis=1))
    return {k: np.concatenate(v) for k, v in out.items()}


def class_scores(probs: np.ndarray, truth: np.ndarray, base: np.ndarray) -> dict:
    onehot = (truth[:, None] == np.arange(len(CANONICAL_CLASSES))[None]).astype(float)
    top = probs.argmax(axis=1)
    return {"top_class_accuracy": float((top == truth).mean()),
            "chance_accuracy_majority": float(base.max()),
            "chance_accuracy_uniform": 1.0 / len(CANONICAL_CLASSES),
            "brier": float(((probs - onehot) ** 2).sum(axis=1).mean()),
            "brier_base_rates": float(((base[None] - onehot) ** 2).sum(axis=1).mean()),
            "mean_p_true": float((probs * onehot).sum(axis=1).mean())}


def lookalike_waveforms(out: Path) -> Path:
    """Twins (`twins.make_twin`, seed 2012 + index) of the look-alike sets, written to `out`
    with their true (Q_lr, Q_ap) in the sidecar."""
    from vfensemble.data import SYNTHETIC
    from vfensemble.model.params import load_toml
    from vfensemble.plane.asymmetry import asymmetry_factors
    from vfensemble.tuning.twins import make_twin
    from vfensemble.waveform import write_waveform

    out.mkdir(parents=True, exist_ok=True)
    for i, toml in enumerate(sorted((SYNTHETIC / "lookalikes").glob("*.toml"))):
        ps = load_toml(toml)
        wf = make_twin(ps, 2012 + i)
        q = asymmetry_factors(ps)
        wf.meta.update({"Q_lr": float(q["Q_lr"]), "Q_ap": float(q["Q_ap"]),
                        "class": "lookalike"})
        write_waveform(wf, out, toml.stem, parquet=False)
    return out


def coverage(cred: np.ndarray) -> dict[str, dict]:
    """Expected coverage per level of patients' truth credibilities `cred` (N,), with its
    binomial standard error and whether it lies within 3 points of the level."""
    n = len(cred)
    return {f"{lv:g}": {"empirical": float((cred < lv).mean()),
                        "binomial_se": float(np.sqrt(lv * (1 - lv) / n)),
                        "within_3_points": bool(abs((cred < lv).mean() - lv) <= 0.03)}
            for lv in LEVELS}


def twins(est, folder: Path, region_rows: dict[str, dict] | None) -> list[dict]:
    clf = default_classifier()
    rows = []
    for csv in sorted(folder.glob("*.csv")):
        wf = read_waveform(csv)
        meta = json.loads(csv.with_suffix(".json").read_text())
        if "Q_lr" in meta:
            q_true = (meta["Q_lr"], meta["Q_ap"])
        else:
            from vfensemble.model.params import subject
            from vfensemble.plane.asymmetry import asymmetry_factors

            f = asymmetry_factors(subject(csv.stem))
            q_true = (float(f["Q_lr"]), float(f["Q_ap"]))
        true_class = str(np.atleast_1d(clf.predict(q_true[0], q_true[1]).labels)[0])
        t0 = time.perf_counter()
        post = posterior(wf, estimator=est)
        dt = time.perf_counter() - t0
        from vfensemble.posterior.check import predictive_check

        chk = predictive_check(np.asarray(wf.data[:512]), est)
        cred = post.credibility(*q_true)
        r95, r50 = post.regions[0.95], post.regions[0.5]
        row = {"twin": csv.stem, "group": meta.get("class", meta.get("group", "")),
               "Q_lr_true": q_true[0], "Q_ap_true": q_true[1], "plane_class": true_class,
               "credibility": cred, "covered_95": bool(cred < 0.95),
               "covered_50": bool(cred < 0.5),
               "hull_covers_95": bool(r95.q_lr[0] <= q_true[0] <= r95.q_lr[1]
                                      and r95.q_ap[0] <= q_true[1] <= r95.q_ap[1]),
               "width_Q_lr_95": r95.q_lr[1] - r95.q_lr[0],
               "width_Q_ap_95": r95.q_ap[1] - r95.q_ap[0],
               "width_Q_lr_50": r50.q_lr[1] - r50.q_lr[0],
               "width_Q_ap_50": r50.q_ap[1] - r50.q_ap[0],
               "region_95": r95.to_dict(), "region_50": r50.to_dict(),
               "class_probabilities": post.class_probabilities,
               "p_true_class": post.class_probabilities[true_class],
               "top_class": max(post.class_probabilities, key=post.class_probabilities.get),
               "inference_s": dt,
               "check": {k: chk[k] for k in ("passed", "p_value", "best_misfit_px",
                                            "wall_s") if k in chk},
               "inference_with_check_s": dt + chk["wall_s"]}
        if region_rows and csv.stem in region_rows:
            r = region_rows[csv.stem]
            row["profile"] = {"covers": bool(r["covers_Q_lr"] and r["covers_Q_ap"]),
                              "width_Q_lr": r["width_Q_lr"], "width_Q_ap": r["width_Q_ap"],
                              "class_probabilities": r["class_probabilities"],
                              "p_true_class": r["class_probabilities"].get(true_class),
                              "wall_s": r.get("tune_s", 0) + r.get("region_s", 0)}
        rows.append(row)
    return rows


def figure(res: dict, ev: dict, probs: np.ndarray, truth: np.ndarray, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 4, figsize=(17, 4.2))
    lv = np.linspace(0.02, 0.98, 49)
    emp = [(ev["cred"] < a).mean() for a in lv]
    n = len(ev["cred"])
    band = 1.96 * np.sqrt(lv * (1 - lv) / n)
    ax[0].fill_between(lv, lv - band, lv + band, color="0.85", label="95 % binomial band")
    ax[0].plot([0, 1], [0, 1], "k--", lw=0.8)
    ax[0].plot(lv, emp, "C0", lw=2, label="posterior HDR")
    ax[0].set(xlabel="credibility level", ylabel="empirical coverage",
              title=f"Expected coverage, {n} held-out patients")
    ax[0].legend(loc="upper left", fontsize=8)
    for a, key, name in ((ax[1], "rank_lr", "Q_lr"), (ax[2], "rank_ap", "Q_ap")):
        h = np.histogram(ev[key], bins=SBC_BINS, range=(0, SBC_DRAWS + 1))[0]
        a.bar(np.arange(SBC_BINS), h, width=1.0, color="C1", edgecolor="w")
        e = n / SBC_BINS
        a.axhline(e, color="k", lw=0.8)
        a.axhspan(e - 2 * np.sqrt(e), e + 2 * np.sqrt(e), color="0.85", zorder=0)
        a.set(xlabel=f"rank of the true {name} among {SBC_DRAWS} draws (binned)",
              ylabel="patients", title=f"SBC ranks, {name}")
    p = probs.ravel()
    y = (truth[:, None] == np.arange(probs.shape[1])[None]).ravel()
    edges = np.linspace(0, 1, 11)
    idx = np.clip(np.digitize(p, edges) - 1, 0, 9)
    mids, freq, cnt = [], [], []
    for b in range(10):
        s = idx == b
        if s.sum() >= 10:
            mids.append(p[s].mean())
            freq.append(y[s].mean())
            cnt.append(s.sum())
    ax[3].plot([0, 1], [0, 1], "k--", lw=0.8)
    ax[3].plot(mids, freq, "o-", color="C2")
    ax[3].set(xlabel="predicted class probability", ylabel="observed frequency",
              title=(f"Class reliability: top-class {res['classes']['top_class_accuracy']:.2f}"
                     f" (majority {res['classes']['chance_accuracy_majority']:.2f})"))
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def check_false_alarms(path: Path, spec: Path, n: int, estimator: str) -> dict:
    """The predictive check on the first n held-out patients (in the population by
    construction): the fraction it fails is its false-alarm rate, the fraction of ordinary
    patients `tune` would send to the profile region."""
    from vfensemble.kernels import init
    from vfensemble.posterior.check import load_bank, predictive_check

    init("cpu", None)
    df, _ = heldout(path, spec)
    ok = df["sustained"].to_numpy() & np.isfinite(df[list(FEATURES)].to_numpy()).all(axis=1)
    feats = df.loc[ok, list(FEATURES)].to_numpy(dtype=np.float64)[:n]
    est = load_estimator(estimator)
    bank = load_bank(est.meta["name"])
    p, wall = [], []
    for i, f in enumerate(feats):
        c = predictive_check(None, est, bank, seed=i, feats=f)
        p.append(c["p_value"])
        wall.append(c["wall_s"])
    p = np.array(p)
    return {"patients": int(len(p)), "failed": int((p < 0.01).sum()),
            "false_alarm_rate": float((p < 0.01).mean()),
            "p_value_percentiles_5_50_95": np.percentile(p, [5, 50, 95]).tolist(),
            "mean_wall_s": float(np.mean(wall))}


def prior_figure(sweep: Path, path: Path) -> dict:
    """The prior's implied distribution on the plane: the training population's members,
    sustained ones by their plane class, the others grey; returns the numbers drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vfensemble.plane.classify import CLASS_COLORS
    from vfensemble.sweep.run import read_members

    df = read_members(sweep)
    fig, ax = plt.subplots(1, 2, figsize=(12, 5))
    sus = df["sustained"].to_numpy()
    sel = np.random.default_rng(0).random(len(df)) < min(1.0, 20000 / len(df))
    ax[0].scatter(df.loc[sel & ~sus, "Q_lr"], df.loc[sel & ~sus, "Q_ap"], s=1, c="0.75",
                  label=f"not sustained ({(~sus).mean():.0%})", rasterized=True)
    for c in CANONICAL_CLASSES:
        m = sel & sus & (df["label"].astype(str) == c).to_numpy()
        ax[0].scatter(df.loc[m, "Q_lr"], df.loc[m, "Q_ap"], s=1,
                      color=np.array(CLASS_COLORS[c]) / 255, label=c, rasterized=True)
    ax[0].set(xlim=(1, 2.2), ylim=(1, 3.5), xlabel="Q_lr", ylabel="Q_ap",
              title=f"Prior population on the plane ({len(df)} members, {sel.sum()} drawn)")
    ax[0].legend(markerscale=8, fontsize=8)
    bins = [np.linspace(1, 2.2, 25), np.linspace(1, 3.5, 26)]
    h_all = np.histogram2d(df["Q_lr"], df["Q_ap"], bins=bins)[0]
    h_sus = np.histogram2d(df.loc[sus, "Q_lr"], df.loc[sus, "Q_ap"], bins=bins)[0]
    with np.errstate(invalid="ignore"):
        frac = np.where(h_all >= 20, h_sus / h_all, np.nan)
    im = ax[1].pcolormesh(bins[0], bins[1], frac.T, vmin=0, vmax=1, cmap="viridis")
    fig.colorbar(im, ax=ax[1], label="fraction sustained (cells with >= 20 members)")
    ax[1].set(xlabel="Q_lr", ylabel="Q_ap", title="Sustained fraction of the population")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    lab = df.loc[sus, "label"].astype(str)
    return {"members": int(len(df)), "sustained_fraction": float(sus.mean()),
            "class_mix_sustained": {c: float((lab == c).mean()) for c in CANONICAL_CLASSES},
            "Q_lr_percentiles_5_50_95": np.percentile(df.loc[sus, "Q_lr"], [5, 50, 95]).tolist(),
            "Q_ap_percentiles_5_50_95": np.percentile(df.loc[sus, "Q_ap"], [5, 50, 95]).tolist()}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--heldout", type=Path, default=ROOT / "out" / "perfold_heldout")
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results"
                    / "posterior_perfold_calibration.json")
    ap.add_argument("--figure", type=Path,
                    default=ROOT / "docs" / "posterior_calibration_perfold.png")
    ap.add_argument("--training", type=Path, default=ROOT / "out" / "perfold_1e6")
    ap.add_argument("--prior-figure", type=Path,
                    default=ROOT / "docs" / "posterior_prior_perfold.png",
                    help="where the prior's implied (Q_lr, Q_ap) of --training is drawn")
    ap.add_argument("--check-patients", type=int, default=0,
                    help="only run the predictive check on the first N held-out patients "
                         "(its false-alarm rate) and add it to an existing --json")
    ap.add_argument("--estimator", default="population_perfold",
                    help="a shipped estimator's name or a candidate's .npz (its .json beside)")
    ap.add_argument("--heldout-spec", type=Path,
                    default=ROOT / "benchmarks/specs/population_perfold_heldout.toml",
                    help="the held-out patients' sweep (the estimator's prior, another seed)")
    ap.add_argument("--markdown", action="store_true",
                    help="print the docs tables of an existing --json and stop")
    args = ap.parse_args()
    if args.markdown:
        print(markdown(json.loads(args.json.read_text())))
        return
    if args.check_patients:
        res = json.loads(args.json.read_text())
        res["predictive_check_heldout"] = check_false_alarms(
            args.heldout, args.heldout_spec, args.check_patients, args.estimator)
        write_json_atomic(args.json, res)
        print(json.dumps(res["predictive_check_heldout"], indent=1))
        return
    est = load_estimator(args.estimator)
    df, sweep_s = heldout(args.heldout, args.heldout_spec)
    ok = df["sustained"].to_numpy() & np.isfinite(df[list(FEATURES)].to_numpy()).all(axis=1)
    sub = df[ok]
    feats = sub[list(FEATURES)].to_numpy(dtype=np.float64)
    q_true = sub[["Q_lr", "Q_ap"]].to_numpy(dtype=np.float64)
    truth = np.array([CANONICAL_CLASSES.index(c) for c in sub["label"].astype(str)])
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    ev = evaluate(est, feats, q_true, rng)
    eval_s = time.perf_counter() - t0
    n = len(feats)
    base = np.array([est.meta["class_base_rates"][c] for c in CANONICAL_CLASSES])
    cov = coverage(ev["cred"])
    sbc = {}
    for key in ("rank_lr", "rank_ap"):
        h = np.histogram(ev[key], bins=SBC_BINS, range=(0, SBC_DRAWS + 1))[0]
        from scipy.stats import chisquare

        sbc[key] = {"histogram": h.tolist(), "chi2_p_uniform": float(chisquare(h).pvalue)}
    widths = {f"{lv:g}": {"Q_lr": float(np.nanmean(ev[f"w_lr_{lv}"])),
                          "Q_ap": float(np.nanmean(ev[f"w_ap_{lv}"]))} for lv in LEVELS}
    res = {"heldout": {"patients": n, "members": int(len(df)),
                       "sustained_fraction": float(df["sustained"].mean()),
                       "spec": str(args.heldout_spec.resolve().relative_to(ROOT)),
                       "sweep_s_if_run": sweep_s},
           "estimator": {k: est.meta[k] for k in ("name", "prior", "training_rows",
                                                   "sweep_members", "sustained_fraction",
                                                   "train_s", "class_base_rates")},
           "coverage": cov, "sbc": sbc, "mean_widths": widths,
           "classes": class_scores(ev["probs"], truth, base),
           "classes_by_true_class": {
               c: {**class_scores(ev["probs"][truth == i], truth[truth == i], base),
                   "patients": int((truth == i).sum())}
               for i, c in enumerate(CANONICAL_CLASSES) if (truth == i).any()},
           "draws": DRAWS, "eval_s": eval_s}
    print(json.dumps({k: res[k] for k in ("coverage", "mean_widths", "classes")}, indent=1),
          flush=True)
    region_rows = {}
    rc = ROOT / "benchmarks" / "results" / "region_calibration.jsonl"
    if rc.exists():
        for line in rc.read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                region_rows[r["twin"]] = r
    from vfensemble.kernels import init

    init("cpu", None)
    cal = twins(est, CALIBRATION_DIR, region_rows)
    thesis = twins(est, SYNTHETIC_DIR, None)
    res["calibration_twins"] = cal
    res["thesis_twins"] = thesis
    res["lookalike_twins"] = twins(est, lookalike_waveforms(ROOT / "out" / "lookalike_twins"),
                                   None)

    def summary(rows: list[dict]) -> dict:
        with_prof = [r for r in rows if "profile" in r]
        return {"covered_95": int(sum(r["covered_95"] for r in rows)),
                "covered_50": int(sum(r["covered_50"] for r in rows)), "twins": len(rows),
                "mean_width_Q_lr_95": float(np.mean([r["width_Q_lr_95"] for r in rows])),
                "mean_width_Q_ap_95": float(np.mean([r["width_Q_ap_95"] for r in rows])),
                "top_class_right": int(sum(r["top_class"] == r["plane_class"] for r in rows)),
                "mean_p_true_class": float(np.mean([r["p_true_class"] for r in rows])),
                "mean_inference_s": float(np.mean([r["inference_s"] for r in rows])),
                "max_inference_with_check_s": float(max(r["inference_with_check_s"]
                                                        for r in rows)),
                "check_passed": int(sum(bool(r["check"]["passed"]) for r in rows)),
                "profile": ({"covered": int(sum(r["profile"]["covers"] for r in with_prof)),
                             "mean_width_Q_lr": float(np.mean(
                                 [r["profile"]["width_Q_lr"] for r in with_prof])),
                             "mean_width_Q_ap": float(np.mean(
                                 [r["profile"]["width_Q_ap"] for r in with_prof])),
                             "mean_p_true_class": float(np.mean(
                                 [r["profile"]["p_true_class"] or 0.0 for r in with_prof])),
                             "mean_wall_s": float(np.mean(
                                 [r["profile"]["wall_s"] for r in with_prof]))}
                            if with_prof else None)}

    res["calibration_twins_summary"] = summary(cal)
    res["thesis_twins_summary"] = summary(thesis)
    res["lookalike_twins_summary"] = summary(res["lookalike_twins"])
    if (args.training / "sweep.json").exists():
        res["prior_population"] = prior_figure(args.training, args.prior_figure)
    write_json_atomic(args.json, res)
    figure(res, ev, ev["probs"], truth, args.figure)
    print(json.dumps({k: res[k] for k in ("heldout", "coverage", "mean_widths", "classes",
                                          "calibration_twins_summary",
                                          "thesis_twins_summary",
                                          "lookalike_twins_summary")}, indent=1))



def markdown(res: dict) -> str:
    """The tables of docs/posterior.md from the results."""
    c = res["coverage"]
    w = res["mean_widths"]
    lines = ["| level | expected coverage | binomial s.e. | mean width Q_lr | mean width Q_ap |",
             "|---|---|---|---|---|"]
    for lv in ("0.5", "0.8", "0.95"):
        lines.append(f"| {float(lv):.0%} | {c[lv]['empirical']:.3f} | "
                     f"{c[lv]['binomial_se']:.3f} | {w[lv]['Q_lr']:.3f} | {w[lv]['Q_ap']:.3f} |")
    k = res["classes"]
    lines += ["", "| classes | value |", "|---|---|",
              f"| top-class accuracy | {k['top_class_accuracy']:.3f} |",
              f"| chance: majority class / uniform | {k['chance_accuracy_majority']:.3f} / "
              f"{k['chance_accuracy_uniform']:.3f} |",
              f"| Brier score / with the base rates | {k['brier']:.3f} / "
              f"{k['brier_base_rates']:.3f} |",
              f"| mean p(true class) | {k['mean_p_true']:.3f} |"]
    lines += ["", "| true class | patients | top-class accuracy | mean p(true class) |",
              "|---|---|---|---|"]
    for cl, v in res["classes_by_true_class"].items():
        lines.append(f"| {cl} | {v.get('patients', '')} | {v['top_class_accuracy']:.3f} | "
                     f"{v['mean_p_true']:.3f} |")
    lines += ["", "| twin | true Q_lr, Q_ap (class) | posterior 95 % Q_lr | Q_ap | covered "
              "(credibility) | p(true class), top | profile 95 % Q_lr width, Q_ap width, "
              "covered, p(true) |", "|---|---|---|---|---|---|---|"]
    for r in res["calibration_twins"]:
        p = r.get("profile") or {}
        prof = (f"{p['width_Q_lr']:.2f}, {p['width_Q_ap']:.2f}, "
                f"{'yes' if p['covers'] else 'no'}, {p['p_true_class'] or 0:.2f}" if p else "-")
        lines.append(
            f"| {r['twin']} | {r['Q_lr_true']:.3f}, {r['Q_ap_true']:.3f} ({r['plane_class']}) | "
            f"[{r['region_95']['Q_lr'][0]:.3f}, {r['region_95']['Q_lr'][1]:.3f}] | "
            f"[{r['region_95']['Q_ap'][0]:.3f}, {r['region_95']['Q_ap'][1]:.3f}] | "
            f"{'yes' if r['covered_95'] else 'no'} ({r['credibility']:.3f}) | "
            f"{r['p_true_class']:.2f}, {r['top_class']} | {prof} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
