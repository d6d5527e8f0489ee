"""Benchmark of `tune`: wall time and members evaluated per subject for
the thesis stages and for the global search, on the synthetic twins (256 ms at 2000 fps),
each from the nominal set. Not a test: timings on a shared machine are noisy.

    python benchmarks/tune_bench.py [--subjects H1,U1] [--budget 6000] [--seed 0]

    python benchmarks/tune_bench.py --subjects P1,U1,U2,U4 --methods global \
        --budget 8000 --starts 4 --data-start --json benchmarks/results/tune_bench.jsonl

The polish comparison is benchmarks/polish_bench.py.

Results (one JSON line per tune, with the generating set's own J on the same window):
`benchmarks/results/tune_bench.jsonl`, tabulated in docs/tuning.md. On 2
shared cores a global tune of a 256 ms twin takes 45-91 s (target 3 minutes).
"""

from __future__ import annotations

import argparse
import json
import time

from vfensemble.kernels import init
from vfensemble.model.params import nominal, subject, subject_ids
from vfensemble.tuning.tune import tune
from vfensemble.tuning.twins import SYNTHETIC_DIR
from vfensemble.waveform import read_waveform


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--subjects", default=",".join(subject_ids()))
    ap.add_argument("--methods", default="thesis,global")
    ap.add_argument("--budget", type=int, default=6000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--starts", type=int, default=1)
    ap.add_argument("--data-start", action="store_true")
    ap.add_argument("--json", default=None, help="append one JSON line per tune here")
    args = ap.parse_args()
    init("cpu")
    from vfensemble.model.ensemble import Ensemble
    from vfensemble.plane.asymmetry import asymmetry_factors
    from vfensemble.tuning.objective import Objective, Tolerances, Tracker

    print("subject method members wall_s f_err_hz h_err_max_cm A_err_max_cm met "
          "Q_lr Q_lr_true Q_ap Q_ap_true J J_true", flush=True)
    for sid in args.subjects.split(","):
        wf = read_waveform(SYNTHETIC_DIR / f"{sid}.csv")
        q_true = asymmetry_factors(subject(sid))
        for method in args.methods.split(","):
            t0 = time.perf_counter()
            res = tune(wf, nominal(), method=method,
                       budget=args.budget if method != "thesis" else None, seed=args.seed,
                       starts=args.starts, data_start=args.data_start)
            wall = time.perf_counter() - t0
            f = res.report["final"]
            # The generating set's own J on the report's lengths: what a perfect search gets.
            own = Objective(wf, res.final_objective.lengths, Tolerances(), Tracker())
            j_true = float(own(Ensemble.from_sets([subject(sid)])).objective[0])
            row = {"subject": sid, "method": method, "data_start": args.data_start,
                   "starts": args.starts, "seed": args.seed,
                   "members": res.report["members_evaluated"], "wall_s": wall,
                   "f_err_hz": f["f_err_hz"], "h_err_max_cm": f["h_err_max_cm"],
                   "A_err_max_cm": f["A_err_max_cm"], "met": f["reached_tolerances"],
                   "Q_lr": res.report["Q_lr"], "Q_lr_true": float(q_true["Q_lr"]),
                   "Q_ap": res.report["Q_ap"], "Q_ap_true": float(q_true["Q_ap"]),
                   "J": f["objective"], "J_true": j_true,
                   "Q_lr_near": res.report["uncertainty"].get("Q_lr")}
            print(f"{sid} {method} {row['members']} {wall:.1f} {f['f_err_hz']:+.3f} "
                  f"{f['h_err_max_cm']:.4f} {f['A_err_max_cm']:.4f} {row['met']} "
                  f"{row['Q_lr']:.3f} {row['Q_lr_true']:.3f} {row['Q_ap']:.3f} "
                  f"{row['Q_ap_true']:.3f} {row['J']:.3f} {j_true:.3f}", flush=True)
            if args.json:
                with open(args.json, "a") as fh:
                    fh.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
