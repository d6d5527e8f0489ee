"""`posterior(waveform)`: the amortized posterior of (Q_lr, Q_ap) (thesis eqs. 5.11-5.14)
and of the class, for a waveform like those of the population the estimator learned.

The regions are highest-density regions (HDR) of the plane at the given levels: the hull
([lo, hi] per factor) of the posterior draws inside it, and its pieces (connected parts of
the region on a grid, each with its hull and mass) where the posterior is multimodal. The
class probabilities are the posterior mass of each class region of the plane classifier
(`classify.default_classifier`): the fraction of draws it labels so.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from ..errors import WaveformError
from ..plane.classify import CANONICAL_CLASSES
from .estimator import Estimator, Mixture, credibility, hdr_threshold, load_estimator
from .observe import CHANNELS, features

LEVELS = (0.5, 0.95)
GRID = 160  # cells per axis of the grid the pieces are found on (uniform in t)
MIN_PIECE_MASS = 0.005


@dataclass
class Region:
    """One HDR: level, hull per factor, pieces [{"Q_lr": [lo, hi], "Q_ap": [lo, hi],
    "mass": m}], its log-density threshold on the plane."""

    level: float
    q_lr: tuple[float, float]
    q_ap: tuple[float, float]
    pieces: list[dict[str, Any]]
    log_threshold: float

    def to_dict(self) -> dict[str, Any]:
        return {"Q_lr": list(self.q_lr), "Q_ap": list(self.q_ap), "pieces": self.pieces}


@dataclass
class Posterior:
    """The answer for one waveform: draws (S, 2) of (Q_lr, Q_ap), their log density on the
    plane, the regions by level, the class probabilities, the estimator's description."""

    samples: np.ndarray
    log_density: np.ndarray
    regions: dict[float, Region]
    class_probabilities: dict[str, float]
    mixture: Mixture
    estimator: Estimator
    notes: list[str] = field(default_factory=list)
    class_information: float = float("nan")

    @property
    def separation_min(self) -> float:
        """The estimator's class information below which a waveform cannot separate the
        classes: chosen on its validation members (`meta["separation_rule"]`,
        tools/train_posterior.py), 0 where none was chosen."""
        return float(self.estimator.meta.get("separation_min", 0.0))

    @property
    def separates(self) -> bool:
        """Whether the waveform tells the classes apart (`separation_min`)."""
        return bool(self.class_information >= self.separation_min)

    def credibility(self, q_lr: float, q_ap: float) -> float:
        """The smallest HDR level that holds (q_lr, q_ap) (0: the mode, 1: outside all)."""
        ld = self.mixture.log_density_q(np.array([[[q_lr, q_ap]]], dtype=np.float64))
        return float(credibility(self.log_density[None], ld[:, 0])[0])

    def to_dict(self) -> dict[str, Any]:
        """The "posterior" block of report.json (without the predictive check)."""
        m = self.estimator.meta
        nets = 1 + len(m.get("ensemble", ()))
        what = "mixture density network" if nets == 1 else (
            f"ensemble of {nets} mixture density networks")
        return {"method": (f"amortized neural posterior ({what} on {len(m['features'])} "
                           f"waveform features, trained on {m['training_rows']} rows of "
                           f"simulated patients and their mirror images)"),
                "prior": f"{m['prior']} (vfensemble/data/{m['prior_file']})",
                "regions": {f"{lv:g}": r.to_dict() for lv, r in self.regions.items()},
                "class_probabilities": dict(self.class_probabilities),
                "class_information": self.class_information,
                "separates_classes": self.separates,
                "separation_min": self.separation_min,
                "estimator": m["name"],
                "samples": int(self.samples.shape[0]), "notes": list(self.notes)}


#: The shipped estimators, in the order `select_estimator` tries them.
SHIPPED = ("population_perfold", "clip30_perfold", "population", "clip30")
#: The shipped priors some estimator answers under (`tune --prior`), the default first:
#: `population_perfold` (each Appendix A set's shape per fold, docs/posterior.md section 5)
#: and `population` (each set's shape with its folds averaged).
PRIORS = ("population_perfold", "population")


def _rate_range(meta: dict[str, Any]) -> tuple[float, float]:
    v = meta["frame_rate_hz"]
    return (float(v[0]), float(v[1])) if isinstance(v, list) else (float(v), float(v))


def supports(meta: dict[str, Any]) -> str:
    """What an estimator supports, in words: "2000 Hz with 512 frames (256 ms) or more"."""
    lo, hi = _rate_range(meta)
    n = int(meta["frames"])
    rate = f"{lo:g} Hz" if lo == hi else f"{lo:g}-{hi:g} Hz"
    ms = f" ({n / lo * 1e3:g} ms)" if lo == hi else ""
    return f"{rate} with {n} frames{ms} or more"


def _rate_ok(meta: dict[str, Any], fs_hz: float) -> bool:
    lo, hi = _rate_range(meta)
    return lo * (1 - 1e-6) <= float(fs_hz) <= hi * (1 + 1e-6)


@lru_cache(maxsize=len(SHIPPED))
def _shipped(name: str) -> Estimator:
    return load_estimator(name)


def select_estimator(fs_hz: float, frames: int, where: str = "waveform",
                     prior: str = PRIORS[0]) -> Estimator:
    """The first shipped estimator (`SHIPPED`) trained under `prior` (one of `PRIORS`) for
    this frame rate and at most this many frames, or WaveformError in one line naming the
    waveform's and what each supports (SpecError for a prior not in `PRIORS`)."""
    if prior not in PRIORS:
        from ..errors import SpecError

        raise SpecError(f"prior {prior!r}: no shipped estimator answers under it (shipped: "
                        f"{', '.join(PRIORS)})")
    ests = []
    for name in SHIPPED:
        est = _shipped(name)
        if est.meta["prior"] != prior:
            continue
        if _rate_ok(est.meta, fs_hz) and frames >= int(est.meta["frames"]):
            return est
        ests.append(est)
    what = " or ".join(f"{supports(e.meta)} ({e.meta['name']})" for e in ests)
    under = "" if prior == PRIORS[0] else f" under the prior {prior}"
    raise WaveformError(f"{where}: frame rate {fs_hz:g} Hz, {frames} frames "
                        f"({frames / fs_hz * 1e3:.4g} ms); the posterior estimators{under} "
                        f"support {what} (use --region-method profile)")


def check_supported(data: np.ndarray, fs_hz: float, units: str, est: Estimator,
                    where: str = "waveform") -> tuple[np.ndarray, list[str]]:
    """The frames (frames, 6) the estimator reads, or WaveformError in one line naming
    what differs from what it was trained on (frame rate, length, channels, units,
    amplitude scale). A longer waveform is cut to its first frames (said in the notes)."""
    m = est.meta
    lo, _ = _rate_range(m)
    need_n = int(m["frames"])
    notes: list[str] = []
    x = np.asarray(data, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != len(CHANNELS):
        raise WaveformError(f"{where}: {x.shape[-1] if x.ndim == 2 else x.shape} channels; "
                            f"the posterior estimator supports the {len(CHANNELS)} edges "
                            f"{', '.join(CHANNELS)}")
    if units != m["units"]:
        raise WaveformError(f"{where}: units {units!r}; the posterior estimator supports "
                            f"{m['units']!r} (calibrated displacements)")
    if not _rate_ok(m, fs_hz):
        only = " only" if isinstance(m["frame_rate_hz"], float | int) else ""
        raise WaveformError(f"{where}: frame rate {fs_hz:g} Hz; the posterior estimator "
                            f"{m['name']} supports {supports(m).split(' with ')[0]}{only} "
                            f"(use --region-method profile)")
    if x.shape[0] < need_n:
        raise WaveformError(f"{where}: {x.shape[0]} frames ({x.shape[0] / fs_hz * 1e3:g} "
                            f"ms); the posterior estimator {m['name']} supports "
                            f"{supports(m)} (use --region-method profile)")
    if x.shape[0] > need_n:
        notes.append(f"the first {need_n} of {x.shape[0]} frames are read (the estimator "
                     f"{m['name']} was trained on {need_n})")
        x = x[:need_n]
    if not np.isfinite(x).all():
        raise WaveformError(f"{where}: holds non-finite values; the posterior estimator "
                            f"needs every frame")
    return x, notes


def estimator_features(x: np.ndarray, fs_hz: float, est: Estimator) -> np.ndarray:
    """The features (1, F) estimator `est` reads of frames x (frames, 6) at fs_hz."""
    setting = est.meta.get("setting")
    if setting is None:
        with np.errstate(all="ignore"):
            return features(x[None], float(fs_hz))
    from .settings import get_setting

    return get_setting(setting["name"]).features(x[None], float(fs_hz))


def posterior(waveform: Any, *, estimator: str | Estimator = "auto",
              prior: str = PRIORS[0], samples: int = 4000,
              levels: tuple[float, ...] = LEVELS, seed: int = 0) -> Posterior:
    """The posterior of (Q_lr, Q_ap) and the class for a `Waveform` (or (data, fs_hz)):
    `samples` draws, HDRs at `levels`. `estimator` "auto" takes the shipped one trained
    under `prior` for the waveform's frame rate and length (`select_estimator`; under
    `population_perfold`, the default: population_perfold at 2000 Hz and 512 frames or
    more, clip30_perfold at 3000-8000 Hz and 30 frames or more; under `population`:
    population and clip30 alike). Refuses
    (WaveformError, one line) a waveform no estimator was trained for (`check_supported`)
    or whose amplitude or f0 lies outside the training population's 0.1-99.9 % range."""
    if isinstance(waveform, tuple):
        data, fs, units, where = waveform[0], waveform[1], "cm", "waveform"
    else:
        data, fs, units = waveform.data, waveform.fs_hz, waveform.units
        where = getattr(waveform, "path", "") or "waveform"
    if isinstance(estimator, Estimator):
        est = estimator
    elif estimator == "auto":
        est = select_estimator(float(fs), int(np.shape(data)[0]), where, prior)
    else:
        est = load_estimator(estimator)
    x, notes = check_supported(data, fs, units, est, where)
    f = estimator_features(x, float(fs), est)
    names = est.meta["features"]
    if not np.isfinite(f).all():
        raise WaveformError(f"{where}: no first harmonic of the glottal opening (no "
                            f"sustained vibration); the posterior estimator was trained on "
                            f"sustained vibration only")
    for key, what in (("log_g1", "first-harmonic amplitude of the opening"),
                      ("log_f0", "f0 of the opening")):
        if f"{key}_range" not in est.meta:
            continue
        v = float(f[0, names.index(key)])
        lo, hi = est.meta[f"{key}_range"]
        if not lo <= v <= hi:
            unit = "cm" if key == "log_g1" else "Hz"
            raise WaveformError(
                f"{where}: {what} {np.exp(v):.4g} {unit} lies outside the "
                f"{np.exp(lo):.4g}-{np.exp(hi):.4g} {unit} of the training population "
                f"(scale or units wrong?); use --region-method profile")
    return from_features(f[0], est, samples=samples, levels=levels, seed=seed, notes=notes)


def from_features(feat: np.ndarray, est: Estimator, *, samples: int = 4000,
                  levels: tuple[float, ...] = LEVELS, seed: int = 0,
                  notes: list[str] | None = None) -> Posterior:
    """`posterior` from one feature row (F,) (no checks: the calibration's entry point)."""
    from ..plane.classify import default_classifier

    mix = est.mixture(np.asarray(feat, dtype=np.float64)[None])
    rng = np.random.default_rng(seed)
    q = mix.sample(samples, rng)  # (1, S, 2)
    ld = mix.log_density_q(q)[0]
    regions = {float(lv): _region(mix, q[0], ld, float(lv)) for lv in levels}
    labels = default_classifier().predict(q[0, :, 0], q[0, :, 1]).labels.astype(str)
    probs = {c: float(np.mean(labels == c)) for c in CANONICAL_CLASSES}
    return Posterior(q[0], ld, regions, probs, mix, est, list(notes or []),
                     class_information(probs, est.meta["class_base_rates"]))


def class_information(probs: dict[str, float], base: dict[str, float]) -> float:
    """1 − H(p)/H(base rates) (entropies in nats): 0 when the class probabilities are as
    uncertain as the prior's base rates, 1 when one class is certain (negative when more
    uncertain than the prior)."""
    def entropy(p: np.ndarray) -> float:
        p = p[p > 0]
        return float(-(p * np.log(p)).sum())

    h_base = entropy(np.array([base[c] for c in CANONICAL_CLASSES]))
    return 1.0 - entropy(np.array([probs[c] for c in CANONICAL_CLASSES])) / h_base


def _region(mix: Mixture, q: np.ndarray, ld: np.ndarray, level: float) -> Region:
    """The HDR at `level` (module docstring) from draws q (S, 2) and their log densities."""
    from scipy import ndimage

    thr = float(hdr_threshold(ld[None], level)[0])
    inside = q[ld >= thr]
    eps = mix.eps
    t = np.log(q - 1.0 + eps)
    lo, hi = t.min(axis=0), t.max(axis=0)
    pad = 0.05 * (hi - lo) + 1e-6
    ax = [np.linspace(lo[j] - pad[j], hi[j] + pad[j], GRID) for j in range(2)]
    tl, ta = np.meshgrid(ax[0], ax[1], indexing="ij")
    grid_q = np.stack([np.exp(tl), np.exp(ta)], axis=-1) + 1.0 - eps  # (G, G, 2)
    lgq = mix.log_density_q(grid_q.reshape(1, -1, 2))[0].reshape(GRID, GRID)
    # Mass of a cell: p_Q dQ = p_t dt (uniform cells in t).
    cell = np.exp(mix.log_density_t(np.stack([tl, ta], -1).reshape(1, -1, 2))[0]).reshape(
        GRID, GRID) * (ax[0][1] - ax[0][0]) * (ax[1][1] - ax[1][0])
    lab, n_lab = ndimage.label(lgq >= thr)
    pieces = []
    for i in range(1, n_lab + 1):
        sel = lab == i
        mass = float(cell[sel].sum())
        if mass < MIN_PIECE_MASS:
            continue
        pq = grid_q[sel]
        pieces.append({"Q_lr": [float(pq[:, 0].min()), float(pq[:, 0].max())],
                       "Q_ap": [float(pq[:, 1].min()), float(pq[:, 1].max())],
                       "mass": mass})
    pieces.sort(key=lambda p: -p["mass"])
    return Region(level, (float(inside[:, 0].min()), float(inside[:, 0].max())),
                  (float(inside[:, 1].min()), float(inside[:, 1].max())), pieces, thr)
