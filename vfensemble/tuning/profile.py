"""The profile problem of the region (`region.py`): χ² of members against the waveform at
a given noise, with a penalty residual per constrained factor and an optional prior, as
the residual function of `optimizers.BatchLM`; and what one LM run evaluated.

χ² = w Σ (x_e − x_m)² over the member's aligned window (`Evaluation.misfit_residual`),
w = (window / n_fft) · (AR(1) factor) / σ² once the noise σ is known, 1 before (the plain
misfit the seeds are polished on). A constraint Q(x) = t adds (log Q(x) − log t) / δ,
δ = CONSTRAINT_LOG; a target NaN constrains nothing. A member that does not vibrate gets
χ² = ∞ and residuals of squared norm NON_VIBRATING, so LM moves away from it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..model.ensemble import Ensemble
from ..plane.asymmetry import factors_from_arrays
from .objective import Objective
from .space import Space

# δ: 0.5 % off the grid value of Q costs as much as one σ of noise (a stiffer penalty
# leaves LM ill-conditioned; a grid point that stops short counts at its own Q, `region`
# module docstring); a member counts for a grid point within REACHED_LOG of its value.
CONSTRAINT_LOG = 5e-3
REACHED_LOG = 1e-2
NON_VIBRATING = 1e6  # χ² given to a member that does not vibrate

Prior = Callable[[np.ndarray], np.ndarray]  # points (M, D) -> residuals (M, R)


def q_of(values: np.ndarray, n: int, body: str, aero: str) -> tuple[np.ndarray, np.ndarray]:
    """(Q_lr, Q_ap) (M,) of parameter vectors (M, P) (eqs. 5.11-5.14)."""
    ens = Ensemble(np.atleast_2d(values), n, body, aero, validate=False)
    q = factors_from_arrays(ens["m"], ens["k"])
    return np.asarray(q["Q_lr"], dtype=float), np.asarray(q["Q_ap"], dtype=float)


@dataclass
class Members:
    """Evaluated members: χ² (M,), Q_lr (M,), Q_ap (M,) and parameter vectors (M, P)."""

    chi: np.ndarray
    q_lr: np.ndarray
    q_ap: np.ndarray
    values: np.ndarray

    def __len__(self) -> int:
        return int(self.chi.size)

    def take(self, idx: np.ndarray) -> Members:
        return Members(self.chi[idx], self.q_lr[idx], self.q_ap[idx], self.values[idx])

    def copy(self) -> Members:
        return Members(*(np.array(a, copy=True) for a in
                         (self.chi, self.q_lr, self.q_ap, self.values)))

    @classmethod
    def concat(cls, parts: list[Members]) -> Members:
        return cls(*(np.concatenate([getattr(p, f) for p in parts])
                     for f in ("chi", "q_lr", "q_ap", "values")))


@dataclass(frozen=True)
class Batch:
    """The problems of one LM run: problem i searches `spaces[i]` under the constraints
    Q_lr = t_lr[i], Q_ap = t_ap[i] (NaN: none) and, with `priors`, its prior residuals."""

    spaces: list[Space]
    t_lr: np.ndarray
    t_ap: np.ndarray
    priors: list[Prior] | None = None

    @classmethod
    def free(cls, spaces: list[Space], priors: list[Prior] | None = None) -> Batch:
        """Problems without a constraint."""
        nan = np.full(len(spaces), np.nan)
        return cls(list(spaces), nan, nan.copy(), priors)


@dataclass(frozen=True)
class ProfileProblem:
    """χ² of members of `objective`'s waveform (f0-profiled) at weight `weight` (module
    docstring)."""

    objective: Objective
    weight: float = 1.0

    def evaluate(self, batch: Batch, points: np.ndarray, owner: np.ndarray, label: str
                 ) -> tuple[np.ndarray, Members]:
        """Residuals (M, R) of points (M, D), point m of problem owner[m] of `batch`, and
        the members (χ² without the penalties): one launch."""
        base = batch.spaces[0].base
        ev = self.objective(_ensemble(batch.spaces, points, owner), f"region: {label}",
                            residuals=True)
        r = ev.misfit_residual * np.sqrt(self.weight)
        bad = ~np.isfinite(r).all(axis=1)
        r[bad] = np.sqrt(NON_VIBRATING / r.shape[1])
        ql, qa = q_of(ev.values, base.n, base.body, base.aero)
        with np.errstate(invalid="ignore", divide="ignore"):
            pen_lr = np.nan_to_num((np.log(ql) - np.log(batch.t_lr[owner])) / CONSTRAINT_LOG)
            pen_ap = np.nan_to_num((np.log(qa) - np.log(batch.t_ap[owner])) / CONSTRAINT_LOG)
        chi = np.where(bad, np.inf, np.sum(r ** 2, axis=1))
        full = [r, pen_lr[:, None], pen_ap[:, None]]
        if batch.priors is not None:  # one prior per problem
            pri = np.zeros((points.shape[0], batch.priors[0](points[:1]).shape[1]))
            for k, fn in enumerate(batch.priors):
                sel = owner == k
                if sel.any():
                    pri[sel] = fn(points[sel])
            full.append(pri)
        return np.concatenate(full, axis=1), Members(chi, ql, qa, ev.values.copy())


class ProfileRun:
    """One batched LM run of a `ProfileProblem` over a `Batch`: `residuals` is the function
    `optimizers.BatchLM` calls; every member it evaluated is kept by (problem, point)
    (`lookup`, `envelope`) and, with `store`, appended there in evaluation order (the
    region's members once the noise is known)."""

    def __init__(self, problem: ProfileProblem, batch: Batch,
                 store: list[Members] | None = None) -> None:
        self.problem, self.batch, self.store = problem, batch, store
        self.seen: dict[tuple[int, bytes], tuple[float, float, float, np.ndarray]] = {}
        self.p_size = batch.spaces[0].base.to_vector().size

    def residuals(self, points: np.ndarray, owner: np.ndarray, label: str
                  ) -> tuple[np.ndarray, np.ndarray]:
        full, got = self.problem.evaluate(self.batch, points, owner, label)
        if self.store is not None:
            self.store.append(got.copy())
        for m in range(points.shape[0]):
            self.seen[(int(owner[m]), points[m].tobytes())] = (
                float(got.chi[m]), float(got.q_lr[m]), float(got.q_ap[m]), got.values[m])
        return full, np.sum(full ** 2, axis=1)

    def lookup(self, x: np.ndarray) -> Members:
        """The members at points x (K, D), point g of problem g (χ² ∞ where not seen)."""
        got = [self.seen.get((g, x[g].tobytes())) for g in range(x.shape[0])]
        return Members(np.array([v[0] if v else np.inf for v in got]),
                       np.array([v[1] if v else np.nan for v in got]),
                       np.array([v[2] if v else np.nan for v in got]),
                       np.array([v[3] if v else np.full(self.p_size, np.nan) for v in got]))

    def envelope(self, found: Members) -> Members:
        """Each problem's profile value: the smallest χ² of every member this run evaluated
        (any problem's, Jacobian or trial) that meets its constraint within REACHED_LOG, or
        `found`'s when lower; an LM run that stalls in a side basin does not set the
        profile."""
        out = found.copy()
        if not self.seen:
            return out
        vals = list(self.seen.values())
        all_c = np.array([v[0] for v in vals])
        all_l = np.log(np.array([v[1] for v in vals]))
        all_a = np.log(np.array([v[2] for v in vals]))
        t_lr, t_ap = self.batch.t_lr, self.batch.t_ap
        for g in range(len(out)):
            ok = np.isfinite(all_c)
            if np.isfinite(t_lr[g]):
                ok &= np.abs(all_l - np.log(t_lr[g])) <= REACHED_LOG
            if np.isfinite(t_ap[g]):
                ok &= np.abs(all_a - np.log(t_ap[g])) <= REACHED_LOG
            if ok.any():
                i = int(np.flatnonzero(ok)[np.argmin(all_c[ok])])
                if all_c[i] < out.chi[g] or not np.isfinite(out.chi[g]):
                    v = vals[i]
                    out.chi[g], out.q_lr[g], out.q_ap[g], out.values[g] = v
        return out


def _ensemble(spaces: list[Space], points: np.ndarray, owner: np.ndarray) -> Ensemble:
    """Members for points (M, D), point i in the space of problem owner[i]."""
    vals = np.empty((points.shape[0], spaces[0].base.to_vector().size))
    for s in np.unique([id(sp) for sp in spaces]):
        rows = np.flatnonzero(np.array([id(spaces[o]) == s for o in owner]))
        if rows.size:
            vals[rows] = spaces[int(owner[rows[0]])].ensemble(points[rows]).values
    b = spaces[0].base
    return Ensemble(vals, b.n, b.body, b.aero, validate=False)
