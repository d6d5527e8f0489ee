"""Benchmark of `tune` (issue 5 section 5): wall time and members evaluated per subject for
the thesis stages and for the global search, on the synthetic twins (256 ms at 2000 fps),
each from the nominal set. Not a test: timings on a shared machine are noisy.

    python benchmarks/tune_bench.py [--subjects H1,U1] [--budget 6000] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

from vfensemble.kernels import init
from vfensemble.params import nominal, subject, subject_ids
from vfensemble.tuning.report import tune
from vfensemble.tuning.twins import SYNTHETIC_DIR
from vfensemble.waveform import read_waveform


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--subjects", default=",".join(subject_ids()))
    ap.add_argument("--methods", default="thesis,global")
    ap.add_argument("--budget", type=int, default=6000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    init("cpu")
    from vfensemble.asymmetry import asymmetry_factors

    print("subject method members wall_s f_err_hz h_err_max_cm A_err_max_cm met "
          "Q_lr Q_lr_true", flush=True)
    for sid in args.subjects.split(","):
        wf = read_waveform(SYNTHETIC_DIR / f"{sid}.csv")
        q_true = float(asymmetry_factors(subject(sid))["Q_lr"])
        for method in args.methods.split(","):
            t0 = time.perf_counter()
            res = tune(wf, nominal(), method=method,
                       budget=args.budget if method != "thesis" else None, seed=args.seed)
            wall = time.perf_counter() - t0
            f = res.report["final"]
            print(f"{sid} {method} {res.report['members_evaluated']} {wall:.1f} "
                  f"{f['f_err_hz']:+.3f} {f['h_err_max_cm']:.4f} {f['A_err_max_cm']:.4f} "
                  f"{f['reached_tolerances']} {res.report['Q_lr']:.3f} {q_true:.3f}",
                  flush=True)


if __name__ == "__main__":
    main()
