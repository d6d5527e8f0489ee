"""The answer when a waveform cannot be read on the plane: the population prior, said so.

Where the estimator reads a waveform but its predictive check fails (the waveform is unlike
what the population produces near its posterior: `check` module docstring), and no other
answer exists (no fit: the clip holds less than one cycle; or the profile region cannot be
computed: the best fit does not vibrate), what the data support about (Q_lr, Q_ap) and the
class is no more than what was known before them. `tune` then answers with the stated
population itself: its class probabilities are the estimator's base rates (the plane
classifier's classes over the sustained members of its training population,
`meta["class_base_rates"]`), so the class information is 0 and the answer says that the
waveform cannot separate the classes; its draws and highest-density regions are those of
the population on the plane (the bank's training members, drawn again from the prior
without simulating them: `check.regenerate`), labelled as the population's, not as a
measurement of the waveform.

The regions' density is a Gaussian mixture in t = log(Q − 1 + ε) (the estimator's own
coordinates, `estimator` module docstring) fitted to those draws by EM, so that the draws,
the regions, their pieces and the credibility of a point are computed as for a posterior.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..plane.asymmetry import asymmetry_factors
from ..plane.classify import CANONICAL_CLASSES
from .api import LEVELS, Posterior, _region
from .estimator import Estimator, Mixture

DRAWS = 4000  # population members drawn on the plane (the posterior's own draw count)
COMPONENTS = 8  # of the mixture fitted to them
EM_ITERATIONS = 60


def population_draws(est: Estimator, n: int = DRAWS) -> np.ndarray:
    """(Q_lr, Q_ap) (n, 2) of the first n members (by id) of the estimator's bank: sustained
    members of its training population, regenerated from the prior (no simulation)."""
    return _draws(est.meta["name"], n).copy()


@lru_cache(maxsize=4)
def _draws(name: str, n: int) -> np.ndarray:
    from .check import load_bank, regenerate

    bank = load_bank(name)
    ens, _, _ = regenerate(bank, np.sort(bank.ids)[:n])
    f = asymmetry_factors(ens)
    return np.stack([f["Q_lr"], f["Q_ap"]], axis=1)


def fit_mixture(t: np.ndarray, k: int, eps: float, iterations: int = EM_ITERATIONS,
                seed: int = 0) -> Mixture:
    """A k-component Gaussian mixture (full covariances) fitted to points t (S, 2) by EM,
    as a one-row `Mixture` in t (the covariances floored at 1e-4 so no component
    collapses onto a few identical points)."""
    rng = np.random.default_rng(seed)
    s = t.shape[0]
    means = t[rng.choice(s, size=k, replace=False)]
    cov = np.repeat(np.cov(t, rowvar=False)[None], k, axis=0)
    wts = np.full(k, 1.0 / k)
    for _ in range(iterations):
        log_r = np.log(wts) + _log_normal(t, means, cov)  # (S, k)
        log_r -= log_r.max(axis=1, keepdims=True)
        r = np.exp(log_r)
        r /= r.sum(axis=1, keepdims=True)  # (S, k) responsibilities
        nk = r.sum(axis=0) + 1e-12
        wts = nk / s
        means = (r.T @ t) / nk[:, None]
        d = t[:, None, :] - means[None]  # (S, k, 2)
        cov = np.einsum("sk,ski,skj->kij", r, d, d) / nk[:, None, None] + 1e-4 * np.eye(2)
    return Mixture(wts[None], means[None], np.linalg.cholesky(cov)[None], eps)


def _log_normal(t: np.ndarray, means: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """log N(t_s; mean_k, cov_k) (S, k) of points t (S, 2), 2-D Gaussians (k, 2), (k, 2, 2)."""
    d = t[:, None, :] - means[None]
    inv = np.linalg.inv(cov)
    maha = np.einsum("ski,kij,skj->sk", d, inv, d)
    return -0.5 * maha - 0.5 * np.log(np.linalg.det(cov))[None] - np.log(2 * np.pi)


def population_posterior(est: Estimator, levels: tuple[float, ...] = LEVELS,
                         notes: list[str] | None = None) -> Posterior:
    """The population prior as a `Posterior` (module docstring): its draws, their log
    density, its HDRs at `levels`, the base rates as class probabilities (class
    information 0)."""
    q = population_draws(est)
    eps = est.eps
    mix = fit_mixture(np.log(q - 1.0 + eps), COMPONENTS, eps)
    ld = mix.log_density_q(q[None])[0]
    regions = {float(lv): _region(mix, q, ld, float(lv)) for lv in levels}
    base = {c: float(est.meta["class_base_rates"][c]) for c in CANONICAL_CLASSES}
    return Posterior(q, ld, regions, base, mix, est, list(notes or []), 0.0)


def unread_block(post: Posterior, why: str, check: dict) -> dict:
    """report.json's "posterior" block for the population answer: the schema of a
    posterior's (`Posterior.to_dict`, issue 23 §4) with `method` "prior", `unreadable` (why
    the plane cannot be read from this waveform) and the failed `predictive_check`."""
    out = post.to_dict()
    m = post.estimator.meta
    out.update({
        "method": "prior",
        "unreadable": why,
        "method_detail": (f"Prior {m['prior']} (vfensemble/data/{m['prior_file']}): this "
                          f"waveform cannot be read on the plane, so the answer is what "
                          f"the population gives "
                          f"before the data: class probabilities are the base rates of the "
                          f"{m['name']} estimator's training population, the regions and "
                          f"draws those of {post.samples.shape[0]} of its sustained members"
                          f" (not a measurement of this waveform)"),
        "separates_classes": False,
        "estimator": m["name"],
        "predictive_check": check})
    return out


def population_summary(block: dict) -> str:
    """The sentence that leads the summary and report.md of a population answer."""
    return (f"the plane cannot be read from this clip ({block['unreadable']}): the answer is "
            f"the population prior, not a measurement")
