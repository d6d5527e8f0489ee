"""The amortized posterior estimator in numpy: a mixture density network (Bishop 1994) that
maps a waveform's summary features (`observe.FEATURES`) to a K-component Gaussian mixture
over t = (log(Q_lr − 1 + ε), log(Q_ap − 1 + ε)) (Q of thesis eqs. 5.11-5.14, both ≥ 1).

Trained by `tools/train_posterior.py` (torch, the `[train]` extra) on the population sweep;
shipped as `vfensemble/data/posterior/<name>.npz` (weights) + `.json` (what it was trained
on). Inference needs numpy only.

Densities on the plane are in (Q_lr, Q_ap): p_Q = p_t · Π_j 1/(Q_j − 1 + ε), so the
highest-density regions (`hdr_threshold`) are those of the plane, the coordinates the
report and the classifier use.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SpecError

MODELS_DIR = Path(__file__).resolve().parent.parent / "data" / "posterior"


@dataclass(frozen=True)
class Mixture:
    """Gaussian mixtures in t, one per row: weights (N, K), means (N, K, 2), Cholesky
    factors (N, K, 2, 2) lower triangular; ε of the transform."""

    weights: np.ndarray
    means: np.ndarray
    chol: np.ndarray
    eps: float

    def row(self, i: int) -> Mixture:
        return Mixture(self.weights[i:i + 1], self.means[i:i + 1], self.chol[i:i + 1],
                       self.eps)

    def log_density_t(self, t: np.ndarray) -> np.ndarray:
        """log p_t at points t (N, S, 2) of row n's mixture → (N, S)."""
        d = t[:, :, None, :] - self.means[:, None]  # (N, S, K, 2)
        l00 = self.chol[:, None, :, 0, 0]
        l10 = self.chol[:, None, :, 1, 0]
        l11 = self.chol[:, None, :, 1, 1]
        z0 = d[..., 0] / l00
        z1 = (d[..., 1] - l10 * z0) / l11
        logn = (-0.5 * (z0 ** 2 + z1 ** 2) - np.log(l00) - np.log(l11) - np.log(2 * np.pi))
        a = np.log(np.maximum(self.weights, 1e-300))[:, None] + logn
        m = a.max(axis=-1, keepdims=True)
        return (m + np.log(np.exp(a - m).sum(axis=-1, keepdims=True)))[..., 0]

    def log_density_q(self, q: np.ndarray) -> np.ndarray:
        """log p on the plane at points q = (Q_lr, Q_ap) (N, S, 2) → (N, S); −inf below 1."""
        inside = (q > 1.0 - self.eps).all(axis=-1)
        qq = np.where(inside[..., None], q, 2.0)
        lg = np.log(qq - 1.0 + self.eps)
        out = self.log_density_t(lg) - lg.sum(axis=-1)
        return np.where(inside, out, -np.inf)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n draws (N, n, 2) in (Q_lr, Q_ap) from every row's mixture; the mixture's sliver
        below 1 (t < log ε, no factor is below 1) is put on Q = 1."""
        rows, k = self.weights.shape
        cum = np.cumsum(self.weights, axis=1)
        u = rng.random((rows, n))
        comp = np.minimum((u[:, :, None] > cum[:, None, :]).sum(axis=-1), k - 1)  # (N, n)
        mu = np.take_along_axis(self.means, comp[..., None], axis=1)  # (N, n, 2)
        ch = np.take_along_axis(self.chol, comp[..., None, None], axis=1)  # (N, n, 2, 2)
        z = rng.standard_normal((rows, n, 2))
        t = mu + np.einsum("nsij,nsj->nsi", ch, z)
        return np.maximum(1.0, 1.0 - self.eps + np.exp(t))


@dataclass(frozen=True)
class Estimator:
    """A trained network (module docstring) and what it supports (`meta`); with
    `meta["ensemble"]`, also the other networks trained alike with other seeds, whose
    mixtures are pooled with equal weight (a deep ensemble, Lakshminarayanan et al. 2017:
    where the networks disagree, off the training population, the pooled posterior widens)."""

    weights: dict[str, np.ndarray]
    meta: dict[str, Any]
    path: Path
    others: tuple[dict[str, np.ndarray], ...] = ()

    @property
    def eps(self) -> float:
        return float(self.meta["eps"])

    def _one(self, w: dict[str, np.ndarray], feats: np.ndarray) -> Mixture:
        # Every network standardizes with the first one's statistics: the same rows.
        x = (feats - self.weights["feat_mean"]) / self.weights["feat_std"]
        x = np.clip(np.nan_to_num(x, nan=0.0), -8.0, 8.0)
        for i in range(int(self.meta["hidden_layers"])):
            x = x @ w[f"W{i}"].T.astype(np.float64) + w[f"b{i}"]
            x = x / (1.0 + np.exp(-x))  # SiLU
        out = x @ w["Wout"].T.astype(np.float64) + w["bout"]
        return heads(out, int(self.meta["components"]), self.eps)

    def mixture(self, feats: np.ndarray) -> Mixture:
        """The posterior mixtures of feature rows (N, F) (NaN entries read as the training
        mean: the network saw them as 0 after standardization)."""
        feats = np.asarray(feats, dtype=np.float64)
        parts = [self._one(w, feats) for w in (self.weights, *self.others)]
        m = len(parts)
        mix = Mixture(np.concatenate([p.weights for p in parts], axis=1) / m,
                      np.concatenate([p.means for p in parts], axis=1),
                      np.concatenate([p.chol for p in parts], axis=1), self.eps)
        # The temperature chosen on the validation members (`meta["temperature_rule"]`):
        # every component's spread × T.
        t = float(self.meta.get("temperature", 1.0))
        return Mixture(mix.weights, mix.means, mix.chol * t, mix.eps)


def heads(out: np.ndarray, k: int, eps: float) -> Mixture:
    """The mixture from the network's last layer (N, 6K): K logits, 2K means, 2K log
    diagonals and K off-diagonals of the Cholesky factors (the training's layout)."""
    logits = out[:, :k]
    means = out[:, k:3 * k].reshape(-1, k, 2)
    logd = np.clip(out[:, 3 * k:5 * k].reshape(-1, k, 2), -7.0, 3.0)
    off = out[:, 5 * k:6 * k]
    wts = np.exp(logits - logits.max(axis=1, keepdims=True))
    wts /= wts.sum(axis=1, keepdims=True)
    chol = np.zeros((out.shape[0], k, 2, 2))
    chol[..., 0, 0] = np.exp(logd[..., 0])
    chol[..., 1, 1] = np.exp(logd[..., 1])
    chol[..., 1, 0] = off
    return Mixture(wts, means, chol, eps)


def load_estimator(name: str) -> Estimator:
    """The shipped estimator `name` (or a path to its .npz, the .json beside it)."""
    p = Path(name)
    npz = p if p.suffix == ".npz" and p.is_file() else MODELS_DIR / f"{name}.npz"
    if not npz.is_file():
        known = ", ".join(sorted(q.stem for q in MODELS_DIR.glob("*.npz"))) or "none"
        raise SpecError(f"posterior estimator {name!r}: no such file (shipped: {known})")
    meta = json.loads(npz.with_suffix(".json").read_text())

    def read(path: Path) -> dict[str, np.ndarray]:
        with np.load(path) as z:
            return {k: z[k].astype(np.float64) if z[k].dtype.kind == "f" else z[k]
                    for k in z.files}

    others = tuple(read(npz.parent / f) for f in meta.get("ensemble", ()))
    return Estimator(read(npz), meta, npz, others)


def hdr_threshold(log_dens_samples: np.ndarray, level: float) -> np.ndarray:
    """The log density above which `level` of the posterior mass lies, estimated from the
    log densities (N, S) of S posterior draws: their (1 − level) quantile (N,)."""
    return np.quantile(log_dens_samples, 1.0 - level, axis=-1)


def credibility(log_dens_samples: np.ndarray, log_dens_point: np.ndarray) -> np.ndarray:
    """The smallest HDR level that contains a point: the fraction of draws denser than it
    (N,) (a point covered by the level-α region has credibility below α)."""
    return (log_dens_samples > log_dens_point[..., None]).mean(axis=-1)
