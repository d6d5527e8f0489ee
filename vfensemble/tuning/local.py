"""Local polish: Levenberg-Marquardt on the least-squares form of the objective, one ensemble
launch per Jacobian and one per set of trial steps.

J is a sum of squares (`objective.Objective.compare`, residuals=True: J = |r|²), so near a
minimum a Gauss-Newton step converges far faster than a population search: CMA-ES learns
a 47 × 47 covariance from samples, while here each iteration spends D + 1 members on a
forward-difference Jacobian (the base point and D perturbed points, all in one launch) and
a handful on trial steps

    (JᵀJ + λ diag(JᵀJ)) δ = −Jᵀ r     (Marquardt 1963, scaled damping)

for several λ at once (a second launch), keeping the best trial. λ shrinks after a
success and grows after a failure; the polish stops when J improves by less than
`rtol` relative over an iteration, when no λ improves `max_failures` times in a row, or
when its member budget is spent. It never returns a point worse than its start.

The coordinates are those of the global search (`global_search.Space`, [0, 1] per
coordinate); steps are clipped to the box.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .objective import BudgetExhausted, Objective

if TYPE_CHECKING:  # the search space is global_search's, which calls this module
    from .global_search import Space, Tied

# In [0, 1] coordinates: 0.4 % of a factor spanning [1/2, 2]. Smaller steps see the kinks
# of the contact switching (P1 twin: J 2.18 at 1e-3, 2.11 at 3e-3 from the same start).
FD_STEP = 3e-3
LAMBDA0 = 1e-2
TRIAL_LAMBDAS = (1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0)  # multiples of the current λ


def polish(obj: Objective, sp: Space | Tied, x0: np.ndarray, budget: int, *,
           label: str = "local", rtol: float = 1e-4, max_failures: int = 3,
           fd_step: float = FD_STEP) -> tuple[tuple[float, np.ndarray, dict], str]:
    """Levenberg-Marquardt from x0 (D,) in [0, 1]^D for at most `budget` members; returns
    ((J, x, row) of the best point, why it stopped)."""
    d = sp.dim
    x = np.clip(np.asarray(x0, dtype=np.float64), 0.0, 1.0)
    lam = LAMBDA0
    used, failures, it = 0, 0, 0
    best: tuple[float, np.ndarray, dict] | None = None
    reason = "member budget reached"
    while used + d + 1 + len(TRIAL_LAMBDAS) <= budget:
        it += 1
        # Forward differences away from the nearer bound, base point first.
        h = np.where(x > 0.5, -fd_step, fd_step)
        pts = np.vstack([x[None], x[None] + np.diag(h)])
        try:
            ev = obj(sp.ensemble(pts), f"{label} iteration {it}: Jacobian", residuals=True)
        except BudgetExhausted:
            reason = "member budget reached"
            break
        used += d + 1
        r0 = ev.residual[0]
        j0 = float(ev.objective[0])
        if best is None or j0 < best[0]:
            best = (j0, x.copy(), ev.row(0))
        if not np.all(np.isfinite(r0)):
            reason = "the start point does not vibrate"
            break
        cols = ev.residual[1:]
        jac = np.where(np.isfinite(cols), cols - r0[None], 0.0).T / h[None]  # (R, D)
        jtj = jac.T @ jac
        g = jac.T @ r0
        scale = np.maximum(np.diag(jtj), 1e-12 * max(np.diag(jtj).max(), 1e-300))
        trials = []
        for mult in TRIAL_LAMBDAS:
            try:
                step = np.linalg.solve(jtj + lam * mult * np.diag(scale), -g)
            except np.linalg.LinAlgError:
                step = np.zeros(d)
            trials.append(np.clip(x + step, 0.0, 1.0))
        try:
            tv = obj(sp.ensemble(np.array(trials)), f"{label} iteration {it}: steps")
        except BudgetExhausted:
            reason = "member budget reached"
            break
        used += len(trials)
        k = int(np.argmin(tv.objective))
        jt = float(tv.objective[k])
        if jt < j0:
            gain = (j0 - jt) / max(j0, 1e-300)
            x = trials[k]
            best = (jt, x.copy(), tv.row(k)) if jt < best[0] else best
            lam = max(lam * TRIAL_LAMBDAS[k], 1e-9)
            failures = 0
            if gain < rtol:
                reason = (f"relative improvement {gain:.2g} below {rtol:g} after {it} "
                          "iterations")
                break
        else:
            failures += 1
            lam = min(lam * 1e3, 1e9)
            if failures >= max_failures:
                reason = f"no step improved {failures} times in a row after {it} iterations"
                break
    if best is None:
        ev = obj(sp.ensemble(x[None]), f"{label}: start")
        best = (float(ev.objective[0]), x.copy(), ev.row(0))
    return best, f"{reason} ({used} members)"
