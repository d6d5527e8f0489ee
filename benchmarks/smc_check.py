"""Tempered SMC with the exact likelihood as the check of the amortized posterior on a few
shipped calibration twins (docs/posterior.md, section 5).

Per case (a twin, or with `--patients` a patient drawn from the prior, whose generating
set lies in the prior's support): the amortized posterior (`posterior`, its 95 % region,
class probabilities and the truth's credibility); the exact likelihood of the case's own
generating set (the misfit a perfect fit leaves, about 1.04 px: the camera's 1 px noise
and rounding);
`--runs` independent tempered-SMC runs (`vfensemble.posterior.smc`, seeds 0..R-1), each
its final particles' (Q_lr, Q_ap) interval, class mix, best misfit and evidence, and the
fraction of its particles inside the amortized 50 % and 95 % regions; and the runs pooled
by their evidence (the runs as components of one posterior, weighted by Z_r). Writes
`--out` after every case and the figure `--figure` (one plane per case: the amortized
draws, each run's particles, the truth).

    python benchmarks/smc_check.py [--twins C_healthy_2,C_nodule_1,...] [--runs 3]
        [--particles 256] [--moves 3] [--patients 0] [--patient-seed 11]
        [--prior population_perfold]    # smc_check.json, _512: --prior population
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from vfensemble.errors import WaveformError
from vfensemble.io import write_json_atomic
from vfensemble.kernels import init
from vfensemble.model.params import params_from_mapping
from vfensemble.plane.classify import CANONICAL_CLASSES
from vfensemble.posterior import posterior
from vfensemble.posterior.api import PRIORS
from vfensemble.posterior.estimator import credibility
from vfensemble.posterior.likelihood import edge_log_likelihood, pixel_cm
from vfensemble.posterior.smc import EDGES_FS_HZ, tempered_smc
from vfensemble.run.simulate import simulate
from vfensemble.run.yardstick import machine
from vfensemble.tuning.twins import CALIBRATION_DIR
from vfensemble.waveform import read_waveform

ROOT = Path(__file__).resolve().parent.parent
ONSET_MS = (20.0, 80.0)


def twin_case(name: str) -> dict[str, Any]:
    """A shipped calibration twin: its frames, truth, and its generating set's edges."""
    wf = read_waveform(CALIBRATION_DIR / f"{name}.csv")
    meta = json.loads((CALIBRATION_DIR / f"{name}.json").read_text())
    ps = params_from_mapping({"absolute": meta["params_absolute"]})
    dur = ONSET_MS[1] + wf.data.shape[0] * 1000.0 / wf.fs_hz + 1.0
    res = simulate([ps], duration_ms=dur, fs_hz=EDGES_FS_HZ, progress=False)
    return {"name": name, "frames": wf.data, "fs_hz": wf.fs_hz, "class": meta["class"],
            "Q_true": [meta["Q_lr"], meta["Q_ap"]], "edges": res.edges}


def patient_cases(count: int, seed: int, prior: str) -> list[dict[str, Any]]:
    """`count` sustained patients drawn from the population `prior` (seed `seed`, never
    trained on), seen through its camera (1 px, 256 ms at 2000 frames/s)."""
    from vfensemble.plane.asymmetry import asymmetry_factors
    from vfensemble.plane.classify import default_classifier
    from vfensemble.posterior.observe import camera_frames, features
    from vfensemble.posterior.prior import load_prior

    pr = load_prior(prior)
    rng = np.random.default_rng(seed)
    ens, lat = pr.ensemble(8 * count, rng)
    dur = ONSET_MS[1] + pr.camera.duration_ms + 1.0
    res = simulate(ens, duration_ms=dur, fs_hz=EDGES_FS_HZ, progress=False)
    fine = np.where(np.isfinite(res.edges), res.edges, 0.0)
    frames = camera_frames(fine, EDGES_FS_HZ, pr.camera, lat["glottal_px"],
                           lat["noise_px"], lat["start_ms"], rng)
    ok = np.isfinite(features(frames, pr.camera.frame_rate_hz)).all(axis=1) & ~res.diverged
    q = asymmetry_factors(ens)
    labels = default_classifier().predict(q["Q_lr"], q["Q_ap"]).labels.astype(str)
    cases = []
    for i in np.flatnonzero(ok):
        try:  # the check is of the amortized answer: skip what it refuses
            posterior((frames[i], pr.camera.frame_rate_hz), prior=prior)
        except WaveformError:
            continue
        cases.append({"name": f"patient_{seed}_{i}", "frames": frames[i],
                      "fs_hz": pr.camera.frame_rate_hz, "class": str(labels[i]),
                      "Q_true": [float(q["Q_lr"][i]), float(q["Q_ap"][i])],
                      "edges": res.edges[i:i + 1]})
        if len(cases) == count:
            break
    return cases


def one_case(case: dict[str, Any], runs: int, particles: int, moves: int, prior: str):
    frames, fs, q_true = case["frames"], case["fs_hz"], case["Q_true"]
    post = posterior((frames, fs), prior=prior)
    lik = edge_log_likelihood(case["edges"], EDGES_FS_HZ, frames, fs, pixel_cm(frames), 1.0,
                              ONSET_MS)
    row: dict[str, Any] = {
        "case": case["name"], "class": case["class"], "Q_true": list(q_true),
        "amortized": {"0.95": post.regions[0.95].to_dict(),
                      "class_probabilities": post.class_probabilities,
                      "credibility_of_truth": post.credibility(*q_true)},
        # What a perfect fit scores: the truth's own edges (the camera's noise and rounding).
        "truth_fit": {"log_lik": float(lik.log_lik[0]), "rms_px": float(lik.rms_px[0])},
        "runs": []}
    samples = []
    for seed in range(runs):
        t0 = time.perf_counter()
        res = tempered_smc(frames, fs, prior=prior, particles=particles, moves=moves,
                           seed=seed, onset_ms=ONSET_MS,
                           log=lambda s, n=case["name"], r=seed: print(f"{n} run {r}: {s}",
                                                                        flush=True))
        ld = post.mixture.log_density_q(res.q[None])[0]
        cred = credibility(post.log_density[None], ld[None])[0]
        run = res.to_dict() | {
            "seed": seed, "load": list(os.getloadavg()), "wall_s": time.perf_counter() - t0,
            "final_temperature": res.temperatures[-1] if res.temperatures else 0.0,
            "Q_median": np.median(res.q, axis=0).tolist(),
            "class_probabilities": res.class_probabilities(CANONICAL_CLASSES),
            "in_amortized_0.5": float(np.mean(cred < 0.5)),
            "in_amortized_0.95": float(np.mean(cred < 0.95))}
        row["runs"].append(run)
        samples.append(res.q)
    row["pooled"] = pooled(row["runs"], samples, q_true)
    return row, samples, post


def pooled(runs: list[dict], samples: list[np.ndarray], q_true) -> dict[str, Any]:
    """The runs as one posterior, each weighted by its evidence."""
    lz = np.array([r["log_evidence"] for r in runs])
    w = np.exp(lz - lz.max())
    w /= w.sum()
    probs = {c: float(sum(wi * r["class_probabilities"][c] for wi, r in zip(w, runs,
                                                                           strict=True)))
             for c in CANONICAL_CLASSES}
    q = np.concatenate(samples)
    qw = np.concatenate([np.full(len(s), wi / len(s)) for s, wi in zip(samples, w,
                                                                       strict=True)])
    box = {}
    for j, key in enumerate(("Q_lr", "Q_ap")):
        order = np.argsort(q[:, j])
        cum = np.cumsum(qw[order])
        box[key] = [float(q[order[np.searchsorted(cum, 0.025)], j]),
                    float(q[order[min(np.searchsorted(cum, 0.975), len(q) - 1)], j])]
    covered = all(box[k][0] <= v <= box[k][1] for k, v in zip(("Q_lr", "Q_ap"), q_true,
                                                               strict=True))
    return {"weights": w.tolist(), "class_probabilities": probs, "interval_0.95": box,
            "covers_truth": bool(covered),
            "runs_apart": bool(np.ptp([r["Q_median"][0] for r in runs]) > 0.05
                               or np.ptp([r["Q_median"][1] for r in runs]) > 0.1)}


def figure(rows: list[dict], data: dict[str, tuple], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(rows), figsize=(4.2 * len(rows), 4.0), squeeze=False)
    for ax, row in zip(axes[0], rows, strict=True):
        samples, post = data[row["case"]]
        ax.scatter(post.samples[:, 0], post.samples[:, 1], s=2, c="0.75",
                   label="amortized draws")
        for r, (run, q) in enumerate(zip(row["runs"], samples, strict=True)):
            ax.scatter(q[:, 0], q[:, 1], s=6, label=f"SMC seed {r} (rms "
                       f"{run['rms_px']['min']:.2f} px, w {row['pooled']['weights'][r]:.2f})")
        ax.plot(*row["Q_true"], "k*", ms=14, label="truth")
        ax.set_title(f"{row['case']} ({row['class']})")
        ax.set_xlabel("Q_lr")
        ax.set_ylabel("Q_ap")
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--twins", default="C_healthy_2,C_nodule_1,C_paralysis_1,C_polyp_2")
    ap.add_argument("--patients", type=int, default=0,
                    help="also this many held-out patients drawn from the prior")
    ap.add_argument("--patient-seed", type=int, default=11)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--particles", type=int, default=256)
    ap.add_argument("--moves", type=int, default=3)
    ap.add_argument("--prior", default=PRIORS[0],
                    help="the prior of both the SMC and the amortized posterior "
                         "(smc_check.json, smc_check_512.json: population; "
                         "smc_check_perfold.json: population_perfold)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/smc_check.json")
    ap.add_argument("--figure", type=Path, default=ROOT / "docs/smc_check.png")
    a = ap.parse_args()
    init("cpu")
    res: dict[str, Any] = {"machine": machine(), "prior": a.prior, "particles": a.particles,
                           "moves": a.moves, "runs": a.runs, "onset_ms": list(ONSET_MS),
                           "cases": []}
    cases = [twin_case(n) for n in a.twins.split(",") if n]
    cases += patient_cases(a.patients, a.patient_seed, a.prior) if a.patients else []
    data = {}
    for case in cases:
        row, samples, post = one_case(case, a.runs, a.particles, a.moves, a.prior)
        res["cases"].append(row)
        data[case["name"]] = (samples, post)
        write_json_atomic(a.out, res)
        figure(res["cases"], data, a.figure)


if __name__ == "__main__":
    main()
