"""Global search: CMA-ES in numpy over bounded factors, one ensemble launch per generation
(issue 5 section 3).

Search space (`space(base)`), relative to a base set, each coordinate scaled to [0, 1]:
cover mass m, body-cover stiffness k, chain stiffness κ (anchors included) and collision
stiffness c per fold and segment (shared by both layers, as in Appendix A) as log-factors in
[1/2, 2] (c, κ_s in [1/3, 3]); coupling κ_s per fold and segment; a shift of the rest
positions d per fold, layer and segment (±0.06 cm); Ps as a log-factor in [1/2, 2]; the
damping ratios ζ_open in [1/2, 2] and ζ_closed in [0.4, 2.5] (factors shared by all cover
masses, as in Appendix A).
The base set sits at the centre (0.5) of every coordinate. Boundaries: mirror reflection.

CMA-ES after Hansen (2016, "The CMA Evolution Strategy: A Tutorial"): weighted recombination
of the best half, cumulative step-size adaptation, rank-one and rank-μ covariance updates;
IPOP restarts (Auger & Hansen 2005) from the best point so far, population doubled and step
size reset, whenever a run stalls (no relative improvement of 1e-4 in 40 generations) or its
step size collapses, while member budget is left.
Every draw comes from one seeded numpy Generator, and the kernel is deterministic, so a run
is repeatable for a given seed. Objective: `objective.Objective` (thesis error variables,
aligned time-domain and spectral errors, non-vibrating members penalized).

Local phase: the last `polish_fraction` (half) of the budget goes to a Levenberg-Marquardt
descent from the best point (`local.polish`: J is a sum of squares, and near a minimum a
Gauss-Newton step gets in a few launches what CMA-ES needs hundreds of generations for),
then to basin hops around the best point, each ended by a short polish (`_hops`).
Measured on the P1 twin (settled window, data-driven start, 6000 members, polish only):
J 2.27 / 2.57 / 1.32 after CMA-ES for seeds 0 / 1 / 2, 1.10 / 1.74 / 0.81 after the polish
(324-864 members, a few seconds each); the generating set's own J is 0.62.

The objective runs with the f0 profile (`objective.Objective(fit_f0=True)`): every member
is compared at the common mass scale that matches its f0 to the experiment's, which removes
the narrowest valley of J (0.4 Hz of f0 per 0.2 % of a mass) from the search.

Uncertainty: the near-optimal members (J within 5 % of the best) of every generation give
the spread of each parameter and of (Q_lr, Q_ap) (`report.uncertainty`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..ensemble import Ensemble
from ..params import ParameterSet, column_names
from ..waveform import Waveform
from .local import TRIAL_LAMBDAS, polish
from .objective import FINE, Lengths, Objective, Tolerances, Tracker
from .thesis import StageResult

# Share of the budget kept for the local phase: the polish, then basin hops.
POLISH_FRACTION = 0.5
HOP_SIGMA = 0.03
HOP_BUDGET = 600

# (field, kind, low, high): "log" factors on the base value, "add" shifts in cm.
DIMENSIONS = (("m", "log", 0.5, 2.0), ("k", "log", 0.5, 2.0), ("kappa", "log", 0.5, 2.0),
              ("kappa_s", "log", 1 / 3, 3.0), ("c", "log", 1 / 3, 3.0),
              ("d", "add", -0.02, 0.02), ("Ps", "log", 0.5, 2.0))
# Option: rest positions per layer and up to 0.06 cm, and the damping ratios (ζ_open,
# ζ_closed, thesis 4.2-4.4, one factor each) searched too. The Appendix A sets differ from
# nominal there (P1: d_R_up,3 is 0.053 cm past nominal, ζ_closed 0.7 against 0.4; with
# nominal ζ the P1 set does not vibrate), so DIMENSIONS cannot hold the set that made a twin.
WIDE_DIMENSIONS = DIMENSIONS[:5] + (("d_layer", "add", -0.06, 0.06), ("Ps", "log", 0.5, 2.0),
                                    ("zeta_open", "log", 0.5, 2.0),
                                    ("zeta_closed", "log", 0.4, 2.5))


@dataclass(frozen=True)
class Space:
    """The bounded coordinates of the search around `base`: names (D,), bounds (D, 2)."""

    base: ParameterSet
    names: list[str]
    fields: list[str]
    kinds: list[str]
    index: list[tuple]
    lo: np.ndarray
    hi: np.ndarray

    @property
    def dim(self) -> int:
        return len(self.names)

    def ensemble(self, x: np.ndarray) -> Ensemble:
        """Members for points x (N, D) in [0, 1]^D."""
        x = np.asarray(x, dtype=np.float64)
        n_mem = x.shape[0]
        val = self.lo + (self.hi - self.lo) * x  # log-factor or shift
        fields = {f: np.repeat(np.asarray(getattr(self.base, f), dtype=np.float64)[None],
                               n_mem, axis=0) for f in set(self.fields)}
        for j, (f, kind, idx) in enumerate(zip(self.fields, self.kinds, self.index,
                                               strict=True)):
            sel = (slice(None),) + idx
            if kind == "log":
                fields[f][sel] = fields[f][sel] * np.exp(val[:, j]).reshape(
                    (-1,) + (1,) * (fields[f][sel].ndim - 1))
            else:
                fields[f][sel] = fields[f][sel] + val[:, j].reshape(
                    (-1,) + (1,) * (fields[f][sel].ndim - 1))
        b = self.base
        return Ensemble.from_arrays(b.n, b.body, b.aero, base=b, size=n_mem, **fields)


def space(base: ParameterSet, dims: tuple = DIMENSIONS) -> Space:
    """Per fold and segment coordinates of `dims` (both layers share a coordinate, except
    "d_layer": d per fold, layer and segment)."""
    n = base.n
    names, fields, kinds, index, lo, hi = [], [], [], [], [], []
    for f, kind, a, b in dims:
        if f in ("Ps", "zeta_open", "zeta_closed"):
            entries = [(f, ())]
        elif f == "d_layer":
            f = "d"
            entries = [(f"d_{'LR'[fo]}_{lay}_{i + 1}", (fo, li, i)) for fo in range(2)
                       for li, lay in enumerate(("lo", "up")) for i in range(n)]
        elif f == "kappa_s":
            cols = column_names("kappa_s", n)
            entries = [(cols[fo * n + i], (fo, i)) for fo in range(2) for i in range(n)]
        else:
            size = n + 1 if f == "kappa" else n
            if f == "kappa" and not np.any(np.asarray(base.kappa) > 0):
                continue  # no longitudinal chain (the n = 1 models)
            entries = [(f"{f}_{'LR'[fo]}_{i + 1}", (fo, slice(None), i))
                       for fo in range(2) for i in range(size)]
        for name, idx in entries:
            names.append(name)
            fields.append(f)
            kinds.append(kind)
            index.append(idx)
            lo.append(np.log(a) if kind == "log" else a)
            hi.append(np.log(b) if kind == "log" else b)
    return Space(base, names, fields, kinds, index, np.array(lo), np.array(hi))


@dataclass(frozen=True)
class Tied:
    """A low-dimensional subspace of `full`: coordinate g sets every full coordinate in
    `groups[g]` to its value, so the base set is still the centre (0.5)."""

    full: Space
    groups: list[list[int]]
    names: list[str]

    @property
    def dim(self) -> int:
        return len(self.groups)

    def expand(self, u: np.ndarray) -> np.ndarray:
        """Full-space points (N, D) for subspace points u (N, G)."""
        u = np.asarray(u, dtype=np.float64)
        x = np.full((u.shape[0], self.full.dim), 0.5)
        for g, idx in enumerate(self.groups):
            x[:, idx] = u[:, g:g + 1]
        return x

    def ensemble(self, u: np.ndarray) -> Ensemble:
        return self.full.ensemble(self.expand(u))


def tied(sp: Space) -> Tied:
    """Per-fold factors: m per fold, k with κ per fold (the Appendix A sets scale κ with k),
    κ_s, c, Ps, ζ_open, ζ_closed each one factor, d per fold and segment (both layers).
    15 coordinates for n = 3 instead of 47 (WIDE_DIMENSIONS): CMA-ES converges on the
    fold-level scalings in far fewer members; the per-segment factors come after."""
    keys: dict[str, list[int]] = {}
    for j, name in enumerate(sp.names):
        parts = name.split("_")
        if parts[0] in ("m", "k") or (parts[0] == "kappa" and parts[1] in "LR"):
            key = f"{'m' if parts[0] == 'm' else 'k'}_{parts[1]}"
        elif parts[0] == "d":
            key = f"d_{parts[1]}_{parts[-1]}"
        elif parts[0] == "c" or name.startswith("kappa_s"):
            key = "c" if parts[0] == "c" else "kappa_s"
        else:
            key = name
        keys.setdefault(key, []).append(j)
    return Tied(sp, list(keys.values()), list(keys))


def reflect(x: np.ndarray) -> np.ndarray:
    """Mirror points into [0, 1] (period 2)."""
    y = np.mod(x, 2.0)
    return np.where(y > 1.0, 2.0 - y, y)


@dataclass
class CMAState:
    mean: np.ndarray
    sigma: float
    cov: np.ndarray
    p_sigma: np.ndarray
    p_c: np.ndarray
    generation: int = 0


def global_search(target: Waveform, base: ParameterSet, tol: Tolerances, tracker: Tracker,
                  *, budget: int = 6000, seed: int = 0, popsize: int | None = None,
                  sigma0: float = 0.15, lengths: Lengths = FINE, dt_ms: float | None = None,
                  stall_generations: int = 40, restarts: int = 4,
                  tied_fraction: float = 0.0, sigma_full: float = 0.08,
                  dims: tuple = DIMENSIONS, polish_fraction: float = POLISH_FRACTION,
                  fit_f0: bool = True, time_weight: float | None = None) -> StageResult:
    """CMA-ES from `base` (the centre of the space) for at most `budget` members, restarted
    (IPOP: population doubled, step size reset) from the best point so far whenever a run
    stalls or its step size collapses, while budget is left (Auger & Hansen 2005).

    Option, staged: the first `tied_fraction` of the budget searches the per-fold subspace
    (`tied`), the rest all coordinates around its best with step `sigma_full`. Measured on
    the P1 twin from nominal (WIDE_DIMENSIONS, 6000 members, seed 0): J 3.56 staged against
    6.8 unstaged (the generating set's own J is 2.6), but Q_lr 1.021 against the true 1.167:
    J does not pin Q_lr, so this is not the default (with it U1's Q_lr at budget 2200 is
    1.357 instead of 1.107)."""
    sp = space(base, dims)
    obj = Objective(target, lengths, tol, tracker, dt_ms, fit_f0=fit_f0,
                    time_weight=time_weight)
    m0, t0 = tracker.members, tracker.wall_s
    rng = np.random.default_rng(seed)
    d = sp.dim
    lam = popsize or max(16, 4 + int(3 * np.log(d)))
    actions: list[str] = []
    # The centre (the base set) first, so the search never returns worse than its start.
    ev = obj(sp.ensemble(np.full((1, d), 0.5)), "global: start")
    best = (float(ev.objective[0]), np.full(d, 0.5), ev.row(0))
    if not ev.sustained[0]:
        actions.append("global: the start set does not vibrate; the search begins from it "
                       "with non-vibrating members penalized")
    sub = tied(sp)
    tied_budget = int(tied_fraction * budget)
    if tied_fraction > 0 and sub.dim < d and tied_budget >= lam:
        lam_t = popsize or max(16, 4 + int(3 * np.log(sub.dim)))
        # The tied subspace's best so far: the centre (the base set) to begin with.
        best_t = (best[0], np.full(sub.dim, 0.5), best[2])
        for run in range(restarts + 1):
            left = tied_budget - (tracker.members - m0)
            if left < lam_t:
                break
            best_t, reason = _cma_run(obj, sub, best_t, lam_t, sigma0, rng, left,
                                      stall_generations, label=f"global: tied run {run + 1}")
            actions.append(f"global tied run {run + 1} ({sub.dim} per-fold coordinates, "
                           f"population {lam_t}): {reason}; best J {best_t[0]:.4g}")
            if reason.startswith("member budget"):
                break
            lam_t *= 2
        if best_t[0] < best[0]:
            best = (best_t[0], sub.expand(best_t[1][None])[0], best_t[2])
        sigma0 = sigma_full
    local = int(polish_fraction * budget)
    # Too small a share for one Jacobian and its trial steps: CMA-ES spends it all.
    local = local if local >= sp.dim + 1 + len(TRIAL_LAMBDAS) else 0
    cma_budget = budget - local
    for run in range(restarts + 1):
        left = cma_budget - (tracker.members - m0)
        if left < lam:
            break
        best, reason = _cma_run(obj, sp, best, lam, sigma0, rng, left, stall_generations,
                                label=f"global: run {run + 1}")
        actions.append(f"global run {run + 1} (population {lam}): {reason}; best J "
                       f"{best[0]:.4g}")
        if reason.startswith("member budget"):
            break
        lam *= 2
    left = budget - (tracker.members - m0)
    if polish_fraction > 0 and left >= sp.dim + 1 + len(TRIAL_LAMBDAS):
        j_before = best[0]
        polished, reason = polish(obj, sp, best[1], left, label="global: polish")
        if polished[0] < best[0]:
            best = polished
        actions.append(f"global polish (Levenberg-Marquardt): {reason}; J {j_before:.4g} -> "
                       f"{best[0]:.4g}")
        best, hop_note = _hops(obj, sp, best, rng, budget - (tracker.members - m0))
        if hop_note:
            actions.append(hop_note)
    # The objective's best member over every call (masses as compared, `fit_f0`): at least
    # as good as the runs' best, which only counts improvements of 1e-4 relative.
    ps = obj.best_set.replace(name=f"{base.name or 'set'} (global)")
    r = obj.best_row
    reached = (r["sustained"] and abs(r["f_err_hz"]) <= tol.f_hz
               and r["h_err_max_cm"] <= tol.h_cm and r["A_err_max_cm"] <= tol.a_cm)
    return StageResult("global", ps, r, tracker.members - m0, tracker.wall_s - t0,
                       bool(reached), actions, obj)


def _hops(obj: Objective, sp: Space, best: tuple[float, np.ndarray, dict],
          rng: np.random.Generator, budget: int) -> tuple[tuple[float, np.ndarray, dict], str]:
    """Basin hopping (Wales & Doye 1997) with the polish as the local step: perturb the best
    point by N(0, HOP_SIGMA²) per coordinate, polish for at most HOP_BUDGET members, keep it
    when J is lower; until `budget` is spent. The landscape is a crowd of narrow basins
    (contact patterns, regimes), where a polished hop reaches a neighbouring basin's floor
    in a few hundred members. U1 twin from the data-driven start: J 5.93 after one polish,
    1.37 at Q_lr 1.140 (true 1.140) after 6 hops (2019 members)."""
    hops, accepted, used = 0, 0, 0
    j_start = best[0]
    while budget - used >= sp.dim + 1 + len(TRIAL_LAMBDAS):
        hops += 1
        x0 = np.clip(best[1] + HOP_SIGMA * rng.standard_normal(sp.dim), 0.0, 1.0)
        m0 = obj.tracker.members
        cand, _ = polish(obj, sp, x0, min(HOP_BUDGET, budget - used),
                         label=f"global: hop {hops}", max_failures=2)
        used += obj.tracker.members - m0
        if cand[0] < best[0]:
            best, accepted = cand, accepted + 1
    if hops == 0:
        return best, ""
    return best, (f"global hops (basin hopping, step {HOP_SIGMA:g}): {accepted} of {hops} "
                  f"accepted ({used} members); J {j_start:.4g} -> {best[0]:.4g}")


def _cma_run(obj: Objective, sp: Space | Tied, best: tuple[float, np.ndarray, dict], lam: int,
             sigma0: float, rng: np.random.Generator, budget: int, stall_generations: int,
             label: str) -> tuple[tuple[float, np.ndarray, dict], str]:
    """One CMA-ES run (Hansen 2016) of population `lam` centred on the best point so far;
    returns the (J, x, row) best over this run and the runs before, and why it stopped."""
    d = sp.dim
    mu = lam // 2
    w = np.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
    w /= w.sum()
    mu_eff = 1.0 / np.sum(w ** 2)
    c_sigma = (mu_eff + 2) / (d + mu_eff + 5)
    d_sigma = 1 + 2 * max(0.0, np.sqrt((mu_eff - 1) / (d + 1)) - 1) + c_sigma
    c_c = (4 + mu_eff / d) / (d + 4 + 2 * mu_eff / d)
    c_1 = 2 / ((d + 1.3) ** 2 + mu_eff)
    c_mu = min(1 - c_1, 2 * (mu_eff - 2 + 1 / mu_eff) / ((d + 2) ** 2 + mu_eff))
    chi_n = np.sqrt(d) * (1 - 1 / (4 * d) + 1 / (21 * d * d))
    best_j, best_x, best_row = best
    st = CMAState(best_x.copy(), sigma0, np.eye(d), np.zeros(d), np.zeros(d))
    used, stall = 0, 0
    while used + lam <= budget:
        vals, vecs = np.linalg.eigh(st.cov)
        vals = np.maximum(vals, 1e-20)
        b_d = vecs * np.sqrt(vals)
        z = rng.standard_normal((lam, d))
        y = z @ b_d.T
        x = reflect(st.mean + st.sigma * y)
        # The reflected point is the one evaluated and the one the update learns from.
        y = (x - st.mean) / st.sigma
        ev = obj(sp.ensemble(x), f"{label} generation {st.generation + 1}")
        used += lam
        order = np.argsort(ev.objective, kind="stable")
        if ev.objective[order[0]] < best_j * (1 - 1e-4):
            best_j, best_x = float(ev.objective[order[0]]), x[order[0]].copy()
            best_row = ev.row(int(order[0]))
            stall = 0
        else:
            stall += 1
        y_sel = y[order[:mu]]
        y_w = w @ y_sel
        st.mean = reflect(st.mean + st.sigma * y_w)
        inv_sqrt = vecs @ np.diag(1 / np.sqrt(vals)) @ vecs.T
        st.p_sigma = ((1 - c_sigma) * st.p_sigma
                      + np.sqrt(c_sigma * (2 - c_sigma) * mu_eff) * inv_sqrt @ y_w)
        st.generation += 1
        h_sig = (np.linalg.norm(st.p_sigma) / np.sqrt(1 - (1 - c_sigma) ** (2 * st.generation))
                 < (1.4 + 2 / (d + 1)) * chi_n)
        st.p_c = (1 - c_c) * st.p_c + h_sig * np.sqrt(c_c * (2 - c_c) * mu_eff) * y_w
        rank_mu = (y_sel.T * w) @ y_sel
        st.cov = ((1 - c_1 - c_mu) * st.cov
                  + c_1 * (np.outer(st.p_c, st.p_c) + (1 - h_sig) * c_c * (2 - c_c) * st.cov)
                  + c_mu * rank_mu)
        st.cov = 0.5 * (st.cov + st.cov.T)
        st.sigma *= float(np.exp((c_sigma / d_sigma) * (np.linalg.norm(st.p_sigma) / chi_n - 1)))
        st.sigma = min(st.sigma, 0.5)
        if st.sigma < 1e-5:
            return (best_j, best_x, best_row), (f"step size converged after {st.generation} "
                                                "generations")
        if stall >= stall_generations:
            return (best_j, best_x, best_row), (f"no improvement in {stall} generations; "
                                                f"stopped after {st.generation} generations")
    return (best_j, best_x, best_row), (f"member budget reached after {st.generation} "
                                        f"generations ({used} members)")
