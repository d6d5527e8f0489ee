"""The prior's larynx in standard-normal coordinates: z ~ N(0, I) in `DIM` dimensions maps
to the random numbers of `Prior.draws` (the camera's excluded), so that a sampler can move
in z where the prior density is exp(-|z|²/2).

Continuous draws are affine in z (levels: mean + L z with L the Cholesky factor of the level
covariance; per-segment noise: sd × z); a uniform is Φ(z) (Φ the standard normal CDF), and
an index among K choices is floor(K Φ(z)). So the map is exact in distribution, piecewise
smooth, and jumps where a discrete choice (the Appendix A shape, the scaled fold, a mixture's
spread, the odd segment) changes: a random-walk proposal in z switches them with the
prior's probabilities. `from_draws` inverts the map, placing z uniformly within a discrete
choice's interval (`tempered_smc` starts from training members this way).
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr, ndtri

from .prior import N_SEG, Prior

#: (name, width) of the blocks of z, in order; widths of the per-segment and per-link noise.
BLOCKS = (("levels", 8), ("subject", 1), ("shape_m", N_SEG), ("shape_k", N_SEG),
          ("shape_kappa_s", N_SEG), ("shape_kappa", N_SEG + 1), ("fold_u", 1),
          ("fold_z", 2), ("side", 1), ("grad_u", 1), ("grad_z", 2), ("seg_u", 1),
          ("seg_fold", 1), ("seg_seg", 1), ("seg_m", 1), ("seg_k", 1),
          ("d_lo", 2 * N_SEG))
DIM = sum(w for _, w in BLOCKS)
_UNIFORM = ("fold_u", "grad_u", "seg_u")
_NORMAL = ("fold_z", "grad_z")


def _choices(prior: Prior) -> dict[str, int]:
    return {"subject": prior.shapes["m"].shape[0], "side": 2, "seg_fold": 2,
            "seg_seg": N_SEG}


def _scales(prior: Prior) -> dict[str, float]:
    sd = {f"shape_{f}": prior.shape[f"{f}_log_sd"] for f in ("m", "k", "kappa_s", "kappa")}
    return sd | {"seg_m": prior.segment["m_log_sd"], "seg_k": prior.segment["k_log_sd"],
                 "d_lo": prior.d_lo_sd_cm}


def _split(z: np.ndarray) -> dict[str, np.ndarray]:
    out, i = {}, 0
    for name, w in BLOCKS:
        out[name] = z[:, i:i + w]
        i += w
    return out


def to_draws(prior: Prior, z: np.ndarray, glottal_px: float, start_ms: float
             ) -> dict[str, np.ndarray]:
    """The `Prior.draws` of latents z (n, DIM), with the camera fixed (glottal length in px,
    first frame in ms after the start from rest) for every member."""
    z = np.atleast_2d(np.asarray(z, dtype=np.float64))
    if z.shape[1] != DIM:
        raise ValueError(f"latent: z has {z.shape[1]} columns, the prior's larynx {DIM}")
    b = _split(z)
    n = z.shape[0]
    lower = np.linalg.cholesky(prior.level_cov)
    d: dict[str, np.ndarray] = {"levels": prior.level_mean + b["levels"] @ lower.T}
    for name, k in _choices(prior).items():
        d[name] = np.minimum((ndtr(b[name][:, 0]) * k).astype(np.int64), k - 1)
    for name, sd in _scales(prior).items():
        d[name] = b[name] * sd
    d["d_lo"] = d["d_lo"].reshape(n, 2, N_SEG)
    d["seg_m"], d["seg_k"] = d["seg_m"][:, 0], d["seg_k"][:, 0]
    for name in _UNIFORM:
        d[name] = ndtr(b[name][:, 0])
    for name in _NORMAL:
        d[name] = b[name].copy()
    d["log_glottal_px"] = np.full(n, np.log(glottal_px))
    d["start_ms"] = np.full(n, float(start_ms))
    return d


def from_draws(prior: Prior, d: dict[str, np.ndarray], rng: np.random.Generator
               ) -> np.ndarray:
    """Latents z (n, DIM) whose `to_draws` are the draws `d` (a discrete choice's z drawn
    uniformly within its interval, from `rng`)."""
    n = len(d["subject"])
    lower = np.linalg.cholesky(prior.level_cov)
    b = {"levels": np.linalg.solve(lower, (d["levels"] - prior.level_mean).T).T}
    for name, k in _choices(prior).items():
        u = (np.asarray(d[name], dtype=np.float64) + rng.uniform(0.01, 0.99, n)) / k
        b[name] = ndtri(u)[:, None]
    for name, sd in _scales(prior).items():
        x = np.asarray(d[name], dtype=np.float64).reshape(n, -1)
        b[name] = x / sd if sd > 0 else np.zeros_like(x)  # a fixed part: any z maps to it
    for name in _UNIFORM:
        b[name] = ndtri(np.clip(d[name], 1e-12, 1 - 1e-12))[:, None]
    for name in _NORMAL:
        b[name] = np.asarray(d[name], dtype=np.float64)
    return np.concatenate([b[name] for name, _ in BLOCKS], axis=1)
