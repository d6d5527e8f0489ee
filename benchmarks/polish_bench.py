"""The global search's polish, chosen by measurement: the in-house batched
Levenberg-Marquardt (`optimizers.BatchLM` with one problem, `global_search.polish`) against
`scipy.optimize.least_squares` (trust-region reflective, box bounds) with a `jac` that
computes the forward-difference Jacobian in one launch of D points (`lsq_polish`, kept
here only for this comparison), from the same perturbed starts of the H3, P1 and U1 twins'
generating sets (settled window, WIDE_DIMENSIONS, 600 members each): J reached, members
and wall time. Not a test: timings on a shared machine are noisy.

    python benchmarks/polish_bench.py --json benchmarks/results/polish_bench.jsonl

Results: benchmarks/results/polish_bench.jsonl, summarized in benchmarks/results/polish.md.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy.optimize import least_squares

from vfensemble.kernels import init
from vfensemble.model.ensemble import Ensemble
from vfensemble.model.params import subject
from vfensemble.tuning.global_search import objective_residuals, polish
from vfensemble.tuning.objective import SETTLED, BudgetExhausted, Objective, Tolerances, Tracker
from vfensemble.tuning.optimizers import FD_STEP, LMResult, Residuals
from vfensemble.tuning.space import WIDE_DIMENSIONS, space
from vfensemble.tuning.twins import SYNTHETIC_DIR
from vfensemble.waveform import read_waveform

BUDGET = 600


def lsq_polish(residuals: Residuals, x0: np.ndarray, budget: int, label: str = "polish",
               fd_step: float = FD_STEP, ftol: float = 1e-4) -> LMResult:
    """`scipy.optimize.least_squares` (method "trf", bounds [0, 1]) from x0 (D,) for at most
    `budget` members; its `jac` computes the forward-difference Jacobian at the point just
    evaluated in one launch of D points. Never returns a point worse than its start."""
    x0 = np.clip(np.asarray(x0, dtype=np.float64), 0.0, 1.0)
    d = x0.size
    state = {"used": 0, "x": None, "r": None, "best": (np.inf, x0.copy()), "it": 0}

    def charge(n: int) -> None:
        if state["used"] + n > budget:
            raise BudgetExhausted("polish budget spent")
        state["used"] += n

    def fun(x: np.ndarray) -> np.ndarray:
        charge(1)
        state["it"] += 1
        r, _ = residuals(x[None], np.zeros(1, dtype=int), f"{label} step {state['it']}")
        c = float(np.sum(r[0] ** 2))
        if c < state["best"][0]:
            state["best"] = (c, x.copy())
        state["x"], state["r"] = x.copy(), r[0]
        return r[0]

    def jac(x: np.ndarray) -> np.ndarray:
        r0 = state["r"] if state["x"] is not None and np.array_equal(state["x"], x) else fun(x)
        h = np.where(x > 0.5, -fd_step, fd_step)
        charge(d)
        r, _ = residuals(x[None] + np.diag(h), np.zeros(d, dtype=int),
                         f"{label} step {state['it']}: Jacobian")
        return ((r - r0[None]) / h[:, None]).T

    reason = "converged"
    try:
        out = least_squares(fun, x0, jac=jac, bounds=(0.0, 1.0), method="trf",
                            ftol=ftol, xtol=1e-6, gtol=1e-8, x_scale=1.0)
        reason = out.message
    except BudgetExhausted:
        reason = "member budget reached"
    c, x = state["best"]
    return LMResult(x[None], np.array([c]), state["used"], state["it"], reason)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", default=None, help="append one JSON line per polish here")
    args = ap.parse_args()
    init("cpu")
    print("subject start method J_start J_end J_true members wall_s", flush=True)
    for sid in ("H3", "P1", "U1"):
        wf = read_waveform(SYNTHETIC_DIR / f"{sid}.csv")
        sp = space(subject(sid), WIDE_DIMENSIONS)
        j_true = float(Objective(wf, SETTLED, Tolerances(), Tracker())(
            Ensemble.from_sets([subject(sid)])).objective[0])
        for k in range(2):
            x0 = np.clip(0.5 + 0.04 * np.random.default_rng(k).standard_normal(sp.dim), 0, 1)
            for method in ("lsq", "batch"):
                obj = Objective(wf, SETTLED, Tolerances(), Tracker())
                j0 = float(obj(sp.ensemble(x0[None])).objective[0])
                t0 = time.perf_counter()
                if method == "lsq":
                    out = lsq_polish(objective_residuals(obj, sp, "polish"), x0, BUDGET)
                    j, used, why = float(out.cost[0]), out.members, out.reason
                else:
                    j, _, used, why = polish(obj, sp, x0, BUDGET)
                wall = time.perf_counter() - t0
                row = {"subject": sid, "start": k, "method": method, "J_start": j0,
                       "J_end": j, "J_true": j_true, "members": used, "wall_s": wall,
                       "reason": why}
                print(f"{sid} {k} {method} {j0:.3f} {j:.3f} {j_true:.3f} {used} {wall:.1f}",
                      flush=True)
                if args.json:
                    with open(args.json, "a") as fh:
                        fh.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
