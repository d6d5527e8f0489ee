"""Calibration of the region: `tune` with its region on every
calibration twin (vfensemble/data/synthetic/calibration: sets not in the thesis, two per
class, made at the tuning model's own RK4 step, 1 px noise), each from the nominal set, as
the CLI's default `tune` with its region runs (the data-driven start, then the global search).
Per twin: the region, whether it covers the true (Q_lr, Q_ap), its widths, the class
probabilities, the tune's and the region's wall time (the tune without its region is the
baseline of the same run); and the coverage count. Not a test: a shared machine is noisy.

    python benchmarks/region_calibration.py [--names C_healthy_1,...] [--budget 3000] \
        [--grid 7] [--iterations 8] --json benchmarks/results/region_calibration.jsonl
"""

from __future__ import annotations

import argparse
import json
import time

from vfensemble.kernels import init
from vfensemble.model.ensemble import Ensemble
from vfensemble.model.params import ParameterSet, nominal, params_from_mapping
from vfensemble.tuning.objective import Objective, Tracker
from vfensemble.tuning.scoring import FINE, SETTLED, Tolerances
from vfensemble.tuning.spec import RegionSpec
from vfensemble.tuning.tune import tune
from vfensemble.tuning.twins import CALIBRATION_DIR, calibration_sets
from vfensemble.waveform import read_waveform


def covers(iv: list, q: float) -> bool:
    return bool(iv) and iv[0] <= q <= iv[1]


def fmt(iv: list) -> str:
    return f"[{iv[0]:.3f},{iv[1]:.3f}]" if iv else "[]"


def fit_quality(wf, sets: dict[str, ParameterSet], lengths) -> dict[str, float]:
    """Each set's residual sum of squares over the aligned window per sample, in units of
    the twin's true noise variance (1.0: fits as well as the camera allows): tells a search
    that stopped in a worse basin (the truth's value lower than the fit's) from a region
    that misses a truth it could have seen."""
    sigma = wf.meta["noise_px_rms"] * wf.meta["pixel_cm"]
    obj = Objective(wf, lengths, Tolerances(), Tracker(), fit_f0=True)
    out = {}
    for name, ps in sets.items():
        ev = obj(Ensemble.from_sets([ps]), f"calibration: {name}",
                 residuals=True)
        out[name] = float(ev.misfit_cm2[0] / (obj.lengths.n_fft * obj.exp.shape[1])
                          / sigma ** 2)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--names", default=",".join(calibration_sets()))
    ap.add_argument("--budget", type=int, default=3000)
    # The CLI's defaults (RegionSpec): the benchmark measures the tune a user runs.
    ap.add_argument("--grid", type=int, default=RegionSpec.n_lr)
    ap.add_argument("--iterations", type=int, default=RegionSpec.max_iterations)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-data-start", action="store_true",
                    help="the thesis stages first, as `tune --no-data-start` (the CLI's "
                         "default with a region is the data-driven start)")
    ap.add_argument("--starts", type=int, default=1,
                    help="independent global searches, each with the whole --budget")
    ap.add_argument("--json", default=None, help="append one JSON line per twin here")
    args = ap.parse_args()
    init("cpu")
    spec = RegionSpec.of_grid(args.grid, args.iterations)
    hits = {"Q_lr": 0, "Q_ap": 0, "both": 0}
    names = args.names.split(",")
    print("twin class Q_lr_true Q_lr_region Q_ap_true Q_ap_region covers pieces "
          "p_true tune_s region_s", flush=True)
    for name in names:
        wf = read_waveform(CALIBRATION_DIR / f"{name}.csv")
        truth = wf.meta
        t0 = time.perf_counter()
        data_start = not args.no_data_start
        res = tune(wf, nominal(), method="both", budget=args.budget * args.starts,
                   seed=args.seed, region=spec, data_start=data_start, starts=args.starts)
        wall = time.perf_counter() - t0
        reg, rep = res.region, res.report
        c_lr, c_ap = covers(reg.q_lr, truth["Q_lr"]), covers(reg.q_ap, truth["Q_ap"])
        hits["Q_lr"] += c_lr
        hits["Q_ap"] += c_ap
        hits["both"] += c_lr and c_ap
        row = {"twin": name, "class": truth["class"], "Q_lr_true": truth["Q_lr"],
               "Q_ap_true": truth["Q_ap"], "region": reg.to_json(),
               "covers_Q_lr": c_lr, "covers_Q_ap": c_ap,
               "width_Q_lr": (reg.q_lr[1] - reg.q_lr[0]) if reg.q_lr else None,
               "width_Q_ap": (reg.q_ap[1] - reg.q_ap[0]) if reg.q_ap else None,
               "class_probabilities": reg.class_probabilities, "point": rep["point"],
               "best_fit": {k: rep["best_fit"][k] for k in ("Q_lr", "Q_ap")},
               "tolerances_met": rep["final"]["reached_tolerances"],
               "objective": rep["final"]["objective"],
               "tune_s": wall - reg.wall_s, "region_s": reg.wall_s,
               "tune_members": rep["members_evaluated"], "data_start": data_start,
               "starts": args.starts,
               "fit_quality": fit_quality(wf, {"truth": params_from_mapping(
                   {"absolute": truth["params_absolute"]}), "tuned": res.best,
                   **({"parsimonious": reg.parsimonious} if reg.parsimonious else {})},
                   SETTLED if data_start else FINE), "region_members": reg.members,
               # The profiles themselves (region.parquet's columns), for plots.
               "profile": {k: [v if isinstance(v, str) else float(v) for v in col]
                           for k, col in reg.frame()[["profile", "Q_lr", "Q_ap",
                                                      "delta_chi2", "reached"]].items()}}
        print(f"{name} {truth['class']} {truth['Q_lr']:.3f} {fmt(reg.q_lr)} "
              f"{truth['Q_ap']:.3f} {fmt(reg.q_ap)} {int(c_lr)}{int(c_ap)} "
              f"{len(reg.pieces)} {reg.class_probabilities[truth['class']]:.3f} "
              f"{row['tune_s']:.0f} {reg.wall_s:.0f} rss/noise "
              + " ".join(f"{k} {v:.3f}" for k, v in row["fit_quality"].items()), flush=True)
        if args.json:
            with open(args.json, "a") as fh:
                fh.write(json.dumps(row) + "\n")
    print(f"coverage: Q_lr {hits['Q_lr']}/{len(names)}, Q_ap {hits['Q_ap']}/{len(names)}, "
          f"both {hits['both']}/{len(names)}", flush=True)


if __name__ == "__main__":
    main()
