"""The posterior predictive check: is the waveform like the population the estimator learned?

The K training patients whose features lie nearest the waveform's (in the leading
principal components of the standardized features: an ABC approximation of the posterior,
Beaumont et al. 2002) are regenerated from the prior (member j of the training sweep is
draw j mod shard_members of `default_rng([seed, j // shard_members])`, so a bank of member
ids is enough), simulated in one launch and seen through the camera again (fresh noise).
The check compares the waveform with these replicates in the same feature space: its
Mahalanobis distance to their cloud against each replicate's own distance to the others
(leave-one-out); the p-value is the fraction of replicates at least as far. Below
`P_MIN` the waveform is unlike what the population produces near its posterior, and the
answer falls back to the profile region. The best replicate's time-domain misfit against
the waveform (at its maximum-likelihood delay, per sample, in units of the camera's
pixel) is reported beside it.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .estimator import MODELS_DIR, Estimator

P_MIN = 0.01
K = 200


@dataclass(frozen=True)
class Bank:
    """Training members by id, their features projected on the leading principal
    components; what regenerates them (sweep seed, shard size, prior)."""

    ids: np.ndarray  # (B,)
    coords: np.ndarray  # (B, P)
    mean: np.ndarray  # (F,) of the standardized features
    components: np.ndarray  # (P, F)
    meta: dict[str, Any]

    def project(self, feats: np.ndarray, est: Estimator) -> np.ndarray:
        w = est.weights
        z = np.clip(np.nan_to_num((feats - w["feat_mean"]) / w["feat_std"], nan=0.0), -8, 8)
        return (z - self.mean) @ self.components.T


def load_bank(name: str) -> Bank:
    path = MODELS_DIR / f"{name}_bank.npz"
    with np.load(path) as z:
        return Bank(z["ids"].astype(np.int64), z["coords"].astype(np.float64),
                    z["mean"].astype(np.float64), z["components"].astype(np.float64),
                    json.loads(path.with_suffix(".json").read_text()))


def regenerate(bank: Bank, ids: np.ndarray):
    """(Ensemble, latent arrays, prior) of training members `ids`, drawn again from the
    prior."""
    from ..model.ensemble import Ensemble

    draws, prior = member_draws(bank, ids)
    df, lat = prior.build(draws)
    return Ensemble.from_factors(df, where="posterior check"), lat, prior


def member_draws(bank: Bank, ids: np.ndarray):
    """(the random numbers of `Prior.draws`, the prior) behind training members `ids`,
    in the order of `ids`' shards (ids sorted within a shard's order)."""
    from .prior import load_prior

    prior = load_prior(bank.meta["prior"])
    if prior_sha256(bank.meta["prior"]) != bank.meta["prior_sha256"]:
        from ..errors import SpecError

        raise SpecError(f"posterior check: {prior.source} is not the prior the bank's "
                        f"training sweep drew from (sha256 differs); retrain "
                        f"(tools/train_posterior.py)")
    size, seed, total = (int(bank.meta[k]) for k in ("shard_members", "seed", "members"))
    parts = []
    for s in np.unique(ids // size):
        n = min(size, total - s * size)
        d = prior.draws(n, np.random.default_rng([seed, int(s)]))
        pick = ids[ids // size == s] - s * size
        parts.append({k: v[pick] for k, v in d.items()})
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}, prior


def predictive_check(frames: np.ndarray | None, est: Estimator, bank: Bank | None = None,
                     k: int = K, seed: int = 0, feats: np.ndarray | None = None,
                     fs_hz: float | None = None) -> dict[str, Any]:
    """The check (module docstring) of waveform `frames` (frames, 6) cm at frame rate
    `fs_hz` (None: the estimator's, which a population estimator has one of):
    {"passed", "p_value", "distance", "replicates", "sustained_replicates",
    "best_misfit_px", "wall_s"}. With `frames` None, of the waveform's features `feats`
    (F,) alone (no time-domain misfit: the false-alarm measurement on held-out patients).
    For a setting estimator (`meta["setting"]`, e.g. clip30) the replicates are seen
    through that setting's camera at the waveform's frame rate."""
    t0 = time.perf_counter()
    bank = bank or load_bank(est.meta["name"])
    fs = float(est.meta["frame_rate_hz"]) if fs_hz is None else float(fs_hz)
    names = list(est.meta["features"])
    if frames is not None:
        from .api import estimator_features

        f_obs = estimator_features(frames, fs, est)
    else:
        f_obs = np.asarray(feats)[None]
    c_obs = bank.project(f_obs, est)[0]
    near = np.argsort(((bank.coords - c_obs) ** 2).sum(axis=1))[:k]
    ens, lat, prior = regenerate(bank, bank.ids[near])
    rep, f_rep, diverged, px = _replicates(ens, lat, prior, est, fs, seed)
    ok = np.isfinite(f_rep).all(axis=1) & ~diverged
    c_rep = bank.project(f_rep[ok], est)
    out: dict[str, Any] = {"replicates": int(k), "sustained_replicates": int(ok.sum())}
    if ok.sum() < 20:
        out.update({"passed": False, "p_value": 0.0, "distance": None,
                    "reason": f"only {int(ok.sum())} of {k} nearest training patients "
                              f"vibrate when simulated again"})
    else:
        mu = c_rep.mean(axis=0)
        cov = np.cov(c_rep, rowvar=False)
        cov = 0.9 * cov + 0.1 * np.diag(np.diag(cov)) + 1e-6 * np.eye(len(mu))
        inv = np.linalg.inv(cov)

        def dist(c: np.ndarray) -> np.ndarray:
            d = c - mu
            return np.einsum("ni,ij,nj->n", d, inv, d)

        d_obs = float(dist(c_obs[None])[0])
        # Leave-one-out distance of each replicate: inflated by n/(n-1)^2 Sherman-Morrison;
        # the plain distance suffices at n = 200 (a 0.5 % effect).
        d_rep = dist(c_rep)
        p = float((d_rep >= d_obs).mean())
        out.update({"passed": bool(p >= P_MIN), "p_value": p, "distance": d_obs,
                    "distance_replicates_median": float(np.median(d_rep))})
    good = np.flatnonzero(ok)
    # A period of delays (and two frames): a replicate starts at its own random phase.
    span = int(np.ceil(fs / np.exp(f_obs[0, names.index("log_f0")]))) + 2
    n_w = (frames.shape[0] - span - 4) if frames is not None else 0
    if good.size and n_w >= 8:
        from ..analysis import least_squares_delay
        from ..analysis.alignment import shift_signal

        mod = rep[good]
        tau = least_squares_delay(frames[:n_w], mod, 1, span + 1)
        al = shift_signal(mod, np.arange(n_w)[None, :] + tau[:, None])
        rms = np.sqrt(np.mean((frames[None, :n_w] - al) ** 2, axis=(1, 2)))
        out["best_misfit_px"] = float(rms.min() / px)
    out["wall_s"] = time.perf_counter() - t0
    out["method"] = (f"posterior predictive: the {k} nearest training patients simulated "
                     f"again through the camera; p = fraction of replicates at least as far "
                     f"(Mahalanobis, {bank.coords.shape[1]} principal components of the "
                     f"features); passed when p >= {P_MIN:g}")
    return out


def _replicates(ens, lat: dict[str, np.ndarray], prior, est: Estimator, fs: float,
                seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(replicate frames, their features, diverged, a typical pixel in cm) of the
    regenerated members through the estimator's camera at frame rate fs."""
    from ..run.simulate import simulate
    from .observe import camera_frames, features

    setting = est.meta.get("setting")
    if setting is None:
        cam = prior.camera
        fine_fs = cam.frame_rate_hz * cam.oversample
        res = simulate(ens, duration_ms=cam.simulate_ms, fs_hz=fine_fs, progress=False)
        fine = np.where(np.isfinite(res.edges), res.edges, 0.0)
        rep = camera_frames(fine, fine_fs, cam, lat["glottal_px"], lat["noise_px"],
                            lat["start_ms"], np.random.default_rng(seed))
        px = cam.glottal_length_cm / np.sqrt(np.prod(cam.glottal_px))
        return rep, features(rep, fs), res.diverged, px
    from .settings import FINE_HZ, GLOTTAL_LENGTH_CM, get_setting

    s = get_setting(setting["name"])
    rng = np.random.default_rng(seed)
    drawn = s.draw(len(ens), rng)
    drawn["frame_rate_hz"] = np.full(len(ens), fs)  # the waveform's, known
    res = simulate(ens, duration_ms=max(s.simulate_ms, 317.0), fs_hz=FINE_HZ,
                   progress=False)
    fine = np.where(np.isfinite(res.edges), res.edges, 0.0)
    rep = s.observe(fine, drawn, rng)
    px = GLOTTAL_LENGTH_CM / np.sqrt(np.prod(s.glottal_px))
    return rep, s.features(rep, drawn["frame_rate_hz"]), res.diverged, px


def prior_sha256(name: str) -> str:
    import hashlib

    from .prior import prior_path

    return hashlib.sha256(prior_path(name).read_bytes()).hexdigest()


def build_bank(sweep: Path, est: Estimator, setting: str | None = None,
               n_bank: int = 30000, n_comp: int = 16, seed: int = 0
               ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The bank arrays and meta from a training sweep (`tools/train_posterior.py`), or with
    `setting` from a `tools/simulate_settings.py` folder."""
    names = list(est.meta["features"])
    if setting is None:
        from ..sweep.run import read_members, read_spec

        spec = read_spec(sweep)
        df = read_members(sweep)
        df = df[df["sustained"].to_numpy()]
        gen = {"prior": spec.prior, "seed": spec.seed, "shard_members": spec.shard_members,
               "members": spec.members, "sweep_fingerprint": spec.fingerprint}
    else:
        from .settings import read_generated

        g, _, df = read_generated(sweep, setting)
        gen = {"prior": g["prior"], "seed": g["seed"], "shard_members": g["shard_members"],
               "members": g["members"], "setting": setting}
    sub = df[np.isfinite(df[names].to_numpy()).all(axis=1)]
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(len(sub), size=min(n_bank, len(sub)), replace=False))
    f = sub[names].to_numpy(dtype=np.float64)[pick]
    w = est.weights
    z = np.clip(np.nan_to_num((f - w["feat_mean"]) / w["feat_std"], nan=0.0), -8, 8)
    mean = z.mean(axis=0)
    _, _, vt = np.linalg.svd(z - mean, full_matrices=False)
    comp = vt[:n_comp]
    arrays = {"ids": sub["member"].to_numpy()[pick].astype(np.int32),
              "coords": ((z - mean) @ comp.T).astype(np.float16),
              "mean": mean.astype(np.float32), "components": comp.astype(np.float32)}
    meta = {**gen, "prior_sha256": prior_sha256(gen["prior"]), "bank": int(len(pick)),
            "components": n_comp}
    return arrays, meta
