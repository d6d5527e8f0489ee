"""Optimizers over a batch objective on [0, 1]^D: every call of the objective is one kernel
launch for a whole batch of points.

- `CMA`: ask/tell CMA-ES (Hansen's reference implementation, the `cma` package: weighted
  recombination, cumulative step-size adaptation, rank-one and rank-μ updates, boundary
  handling by its `BoundTransform`), one population per `ask`.
- `BatchLM`: Levenberg-Marquardt on K least-squares problems at once (the profiles of
  `region.py`): per iteration one launch holds the forward-difference Jacobians of all K
  (K (D + 1) points) and one launch their trial steps

      (JᵀJ + λ diag(JᵀJ)) δ = −Jᵀ r     (Marquardt 1963, scaled damping)

  for several λ each, keeping each problem's best trial; λ shrinks after a success and
  grows after a failure.

`BatchLM` with one problem is also the global search's polish: against
`scipy.optimize.least_squares` with a one-launch Jacobian it reached a lower J from 4 of 6
perturbed twin starts in 1.7 times less wall time (benchmarks/polish_bench.py,
benchmarks/results/polish.md).

A residual function maps points (M, D) of problems `owner` (M,) to residuals (M, R) in one
launch; rows that are not
finite (a member that does not vibrate) are replaced by a constant vector of the same
squared norm as the member's objective (`finite_rows`), so that every optimizer sees the
penalty of `scoring` and moves away from it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cma
import numpy as np

from .objective import BudgetExhausted

# Forward-difference step in [0, 1] coordinates: 0.4 % of a factor spanning [1/2, 2].
# Smaller steps see the kinks of the contact switching.
FD_STEP = 3e-3
LAMBDA0 = 1e-2
TRIAL_LAMBDAS = (1e-2, 1.0, 100.0)  # multiples of the current λ

# (points (M, D), owner (M,) the problem index of each point, label) -> (residual (M, R)
# with finite rows, objective (M,)): one launch.
Residuals = Callable[[np.ndarray, np.ndarray, str], tuple[np.ndarray, np.ndarray]]


def finite_rows(residual: np.ndarray, objective: np.ndarray) -> np.ndarray:
    """`residual` (M, R) with every non-finite row replaced by √(J/R) in each entry."""
    r = np.array(residual, dtype=np.float64)
    bad = ~np.isfinite(r).all(axis=1)
    if bad.any():
        r[bad] = np.sqrt(np.asarray(objective, dtype=np.float64)[bad] / r.shape[1])[:, None]
    return r


class CMA:
    """Ask/tell CMA-ES over [0, 1]^D from `x0` with step `sigma0` and population `popsize`;
    repeatable for a given seed."""

    def __init__(self, x0: np.ndarray, sigma0: float, popsize: int, seed: int) -> None:
        opts = {"popsize": int(popsize), "bounds": [0.0, 1.0], "seed": int(seed) + 1,
                "verbose": -9, "tolx": 1e-5 * sigma0, "tolfun": 0.0, "tolflatfitness": 10**6}
        self.es = cma.CMAEvolutionStrategy(np.asarray(x0, dtype=np.float64), sigma0, opts)
        self.popsize = int(popsize)

    def ask(self) -> np.ndarray:
        """The next population (popsize, D), inside the box."""
        return np.array(self.es.ask())

    def tell(self, x: np.ndarray, f: np.ndarray) -> None:
        self.es.tell(list(x), [float(v) for v in f])

    @property
    def generation(self) -> int:
        return int(self.es.countiter)

    def stopped(self) -> str:
        """Why the strategy stops by its own criteria ('' while it goes on)."""
        return ", ".join(f"{k}" for k in self.es.stop())


@dataclass
class LMResult:
    """Best point (K, D) and squared residual norm (K,) of each problem, members used."""

    x: np.ndarray
    cost: np.ndarray
    members: int
    iterations: int
    reason: str


class BatchLM:
    """Levenberg-Marquardt on K problems at once (module docstring) in the box [0, 1]^D.
    `residuals` (a `Residuals`) evaluates the points of all problems in one launch."""

    def __init__(self, residuals: Residuals, fd_step: float = FD_STEP,
                 trial_lambdas: tuple = TRIAL_LAMBDAS, rtol: float = 1e-3,
                 max_failures: int = 3) -> None:
        self.residuals = residuals
        self.fd_step = fd_step
        self.trial_lambdas = trial_lambdas
        self.rtol = rtol
        self.max_failures = max_failures

    def members_per_iteration(self, d: int) -> int:
        return d + 1 + len(self.trial_lambdas)

    def run(self, x0: np.ndarray, budget: float, label: str = "LM",
            max_iterations: int = 50,
            on_iteration: Callable[[np.ndarray, int], None] | None = None) -> LMResult:
        """From x0 (K, D) for at most `budget` members; `on_iteration(best x (K, D), it)`
        after every iteration."""
        x = np.clip(np.atleast_2d(np.asarray(x0, dtype=np.float64)), 0.0, 1.0).copy()
        k, d = x.shape
        lam = np.full(k, LAMBDA0)
        fails = np.zeros(k, dtype=int)
        active = np.ones(k, dtype=bool)
        best_x, best_c = x.copy(), np.full(k, np.inf)
        used, it, reason = 0, 0, "iteration limit"
        t = len(self.trial_lambdas)
        while active.any() and it < max_iterations:
            act = np.flatnonzero(active)
            if used + act.size * (d + 1 + t) > budget:
                reason = "member budget reached"
                break
            it += 1
            h = np.where(x[act] > 0.5, -self.fd_step, self.fd_step)  # away from the bound
            pts = np.concatenate([np.vstack([x[a][None], x[a][None] + np.diag(h[n])])
                                  for n, a in enumerate(act)])
            try:
                r, _ = self.residuals(pts, np.repeat(act, d + 1),
                                      f"{label} iteration {it}: Jacobians")
            except BudgetExhausted:
                reason = "member budget reached"
                break
            used += pts.shape[0]
            r = r.reshape(act.size, d + 1, -1)
            r0 = r[:, 0]
            c0 = np.sum(r0 ** 2, axis=1)
            better = c0 < best_c[act]
            best_c[act[better]], best_x[act[better]] = c0[better], x[act[better]]
            jac = (r[:, 1:] - r0[:, None]) / h[:, :, None]  # (A, D, R)
            trials = np.empty((act.size, t, d))
            for n in range(act.size):
                jtj = jac[n] @ jac[n].T
                g = jac[n] @ r0[n]
                scale = np.maximum(np.diag(jtj), 1e-12 * max(np.diag(jtj).max(), 1e-300))
                for q, mult in enumerate(self.trial_lambdas):
                    try:
                        step = np.linalg.solve(jtj + lam[act[n]] * mult * np.diag(scale), -g)
                    except np.linalg.LinAlgError:
                        step = np.zeros(d)
                    trials[n, q] = np.clip(x[act[n]] + step, 0.0, 1.0)
            try:
                rt, _ = self.residuals(trials.reshape(-1, d), np.repeat(act, t),
                                       f"{label} iteration {it}: steps")
            except BudgetExhausted:
                reason = "member budget reached"
                break
            used += act.size * t
            ct = np.sum(rt ** 2, axis=1).reshape(act.size, t)
            for n, a in enumerate(act):
                q = int(np.argmin(ct[n]))
                if ct[n, q] < c0[n]:
                    gain = (c0[n] - ct[n, q]) / max(c0[n], 1e-300)
                    x[a] = trials[n, q]
                    if ct[n, q] < best_c[a]:
                        best_c[a], best_x[a] = ct[n, q], trials[n, q]
                    lam[a] = max(lam[a] * self.trial_lambdas[q], 1e-9)
                    fails[a] = 0
                    if gain < self.rtol:
                        active[a] = False
                else:
                    fails[a] += 1
                    lam[a] = min(lam[a] * 1e3, 1e9)
                    if fails[a] >= self.max_failures:
                        active[a] = False
            if not active.any():
                reason = "converged"
            if on_iteration is not None:
                on_iteration(best_x, it)
        return LMResult(best_x, best_c, used, it, reason)
