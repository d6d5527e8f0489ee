"""The population prior: a shipped TOML (`vfensemble/data/priors/population.toml`, its
comments say what each number means) and a seeded sampler of it.

A draw is an Appendix A-style row of factors on the nominal set (thesis eq. 3.10; the
reading of `Ensemble.from_factors`) plus the camera's settings for that patient, so a
member is reproducible from (seed, member id) alone: shard s of a sweep draws from
`numpy.random.default_rng([seed, s])`.

The shape along the glottis is one of the 14 Appendix A sets' (TOML `[shape] source`):
both folds that set's fold mean (`appendix_a_symmetrized`, the shipped prior) or each fold
its own (`appendix_a`, which keeps the sets' left/right patterns; docs/posterior.md,
section 5).

Class-free, not class-conditional: the class of a patient is the plane classifier's label
at its (Q_lr, Q_ap) (thesis eqs. 5.11-5.14), and no lesion base rates of an unselected
population are known; a class-conditional prior would put the thesis cohort's 4/2/4/4
class mix (a selected sample) into every posterior. Asymmetry instead comes from scale
mixtures, so that near-symmetric and strongly asymmetric folds both have mass.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SpecError
from ..model.params import FOLD_KEYS

PRIORS_DIR = Path(__file__).resolve().parent.parent / "data" / "priors"
#: Per-subject level variables (log of the mean factor; Ps absolute), in this order.
LEVELS = ("m", "k", "kappa_s", "kappa", "c", "zeta_open", "zeta_closed", "Ps")
N_SEG = 3
#: [shape] source: the 14 sets' shapes along the glottis per fold, or both folds their mean.
SHAPE_SOURCES = ("appendix_a_symmetrized", "appendix_a")
#: Camera columns of a draw (`Prior.sample`): glottal length (px), noise (px), first frame (ms).
CAMERA_COLUMNS = ("glottal_px", "noise_px", "start_ms")


@dataclass(frozen=True)
class Camera:
    """What the camera does to a patient's edges (thesis 5.1; `observe.camera_frames`)."""

    frame_rate_hz: float
    frames: int
    glottal_px: tuple[float, float]
    glottal_length_cm: float
    noise_px: float
    start_ms: tuple[float, float]
    oversample: int

    @property
    def duration_ms(self) -> float:
        return self.frames * 1000.0 / self.frame_rate_hz

    @property
    def simulate_ms(self) -> float:
        """Simulated time that holds the latest first frame and every frame after it."""
        return self.start_ms[1] + self.duration_ms + 2000.0 / self.frame_rate_hz


@dataclass(frozen=True)
class Prior:
    """A resolved prior (module docstring): level mean (8,) and covariance (8, 8) in log
    units, the shape, asymmetry, rest and camera settings of the TOML."""

    name: str
    source: str
    level_mean: np.ndarray
    level_cov: np.ndarray
    shape: dict[str, float]
    fold: dict[str, float]
    gradient: dict[str, float]
    segment: dict[str, float]
    shapes: dict[str, np.ndarray]  # Appendix A shapes per fold, (14, 2, 3) or (14, 2, 4)
    d_offset_cm: np.ndarray  # (3,) d_up - d_lo per segment (the table's median)
    d_lo_sd_cm: float
    camera: Camera
    widen: float

    def sample(self, n: int, rng: np.random.Generator) -> tuple[Any, dict[str, np.ndarray]]:
        """n draws: (factor rows as a DataFrame for `Ensemble.from_factors`, the latent
        draws and camera settings as arrays (n,))."""
        return self.build(self.draws(n, rng))

    def draws(self, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """The random numbers behind n draws, in the order `rng` yields them (so that a
        training member is regenerated from its id): `build` turns them into rows.

        levels (n, 8) log units; subject (n,) index of the Appendix A shape; shape_m,
        shape_k, shape_kappa_s (n, 3) and shape_kappa (n, 4) log noise; fold_u, grad_u
        (n,) uniforms choosing the mixtures' large spread, fold_z, grad_z (n, 2) standard
        normals (log m, log k); side (n,) the scaled fold; seg_u (n,) uniform choosing
        whether one segment differs, seg_fold, seg_seg (n,) which, seg_m, seg_k (n,) its
        log factors; d_lo (n, 2, 3) cm rest-position noise; log_glottal_px, start_ms (n,).
        """
        d: dict[str, np.ndarray] = {
            "levels": rng.multivariate_normal(self.level_mean, self.level_cov, size=n,
                                              method="cholesky"),
            "subject": rng.integers(0, self.shapes["m"].shape[0], n)}
        for f in ("m", "k", "kappa_s", "kappa"):
            d[f"shape_{f}"] = rng.normal(0.0, self.shape[f"{f}_log_sd"],
                                         (n, self.shapes[f].shape[-1]))
        d["fold_u"], d["fold_z"] = rng.random(n), rng.standard_normal((n, 2))
        d["side"] = rng.integers(0, 2, n)
        d["grad_u"], d["grad_z"] = rng.random(n), rng.standard_normal((n, 2))
        d["seg_u"] = rng.random(n)
        d["seg_fold"], d["seg_seg"] = rng.integers(0, 2, n), rng.integers(0, N_SEG, n)
        d["seg_m"] = rng.normal(0.0, self.segment["m_log_sd"], n)
        d["seg_k"] = rng.normal(0.0, self.segment["k_log_sd"], n)
        d["d_lo"] = rng.normal(0.0, self.d_lo_sd_cm, (n, 2, N_SEG))
        lo_px, hi_px = self.camera.glottal_px
        d["log_glottal_px"] = rng.uniform(np.log(lo_px), np.log(hi_px), n)
        d["start_ms"] = rng.uniform(*self.camera.start_ms, n)
        return d

    def build(self, d: dict[str, np.ndarray]) -> tuple[Any, dict[str, np.ndarray]]:
        """(factor rows, latent draws and camera settings) of the random numbers `d`
        (`draws`; module docstring)."""
        import pandas as pd

        lv, subj = d["levels"], d["subject"]
        n = len(subj)
        # The shape along the glottis of one Appendix A set (per fold, or symmetrized),
        # with log-normal noise per segment / link, the same on both folds.
        sh = {f: self.shapes[f][subj] + d[f"shape_{f}"][:, None, :]
              for f in ("m", "k", "kappa_s", "kappa")}
        log_m = lv[:, 0, None, None] + sh["m"]  # (n, 2, 3)
        log_k = lv[:, 1, None, None] + sh["k"]
        log_ks = lv[:, 2, None, None] + sh["kappa_s"]  # (n, 2, 3)
        link = sh["kappa"]  # (n, 2, 4) around the level

        def mixture(part: dict[str, float], u: np.ndarray, z: np.ndarray) -> np.ndarray:
            sd = np.where(u < part["p_large"], part["large_log_sd"], part["small_log_sd"])
            return z * sd[:, None]

        # A whole fold scaled (the fold drawn at random).
        fold_mk = mixture(self.fold, d["fold_u"], d["fold_z"])
        side = d["side"]
        rows = np.arange(n)
        log_m[rows, side] += fold_mk[:, 0, None]
        log_k[rows, side] += fold_mk[:, 1, None]
        # An anterior/posterior gradient on both folds: segment i x g^(i/(n-1) - 1/2).
        grad = mixture(self.gradient, d["grad_u"], d["grad_z"])
        expo = np.arange(N_SEG) / (N_SEG - 1) - 0.5
        log_m += grad[:, 0, None, None] * expo
        log_k += grad[:, 1, None, None] * expo
        # One segment of one fold heavier or laxer.
        has = d["seg_u"] < self.segment["p"]
        s_m = np.where(has, d["seg_m"], 0.0)
        s_k = np.where(has, d["seg_k"], 0.0)
        log_m[rows, d["seg_fold"], d["seg_seg"]] += s_m
        log_k[rows, d["seg_fold"], d["seg_seg"]] += s_k
        d_lo = self.shapes["d_lo"][subj] + d["d_lo"]
        cam = {"glottal_px": np.exp(d["log_glottal_px"]),
               "noise_px": np.full(n, self.camera.noise_px), "start_ms": d["start_ms"]}
        cols: dict[str, np.ndarray] = {}
        for f, fk in enumerate(FOLD_KEYS):
            for i in range(N_SEG):
                cols[f"m_{fk}_{i + 1}"] = np.exp(log_m[:, f, i])
                cols[f"k_{fk}_{i + 1}"] = np.exp(log_k[:, f, i])
                cols[f"kappa_s_{fk}_{i + 1}"] = np.exp(log_ks[:, f, i])
                cols[f"d_{fk}_lo_{i + 1}"] = d_lo[:, f, i]
                cols[f"d_{fk}_up_{i + 1}"] = d_lo[:, f, i] + self.d_offset_cm[i]
            for j in range(N_SEG + 1):
                cols[f"kappa_{fk}_{j + 1}"] = np.exp(lv[:, 3] + link[:, f, j])
        cols["c"] = np.exp(lv[:, 4])
        cols["zeta_open"] = np.exp(lv[:, 5])
        cols["zeta_closed"] = np.exp(lv[:, 6])
        cols["Ps"] = np.exp(lv[:, 7])
        lat = {"shape_subject": subj.astype(np.float64),
               "fold_side": side.astype(np.float64), "fold_log_m": fold_mk[:, 0],
               "fold_log_k": fold_mk[:, 1], "grad_log_m": grad[:, 0],
               "grad_log_k": grad[:, 1], "seg_log_m": s_m, "seg_log_k": s_k,
               "Ps": cols["Ps"], **cam}
        return pd.DataFrame(cols), lat

    def ensemble(self, n: int, rng: np.random.Generator):
        """(Ensemble of n draws, latent arrays): `sample` read by `Ensemble.from_factors`."""
        from ..model.ensemble import Ensemble

        df, lat = self.sample(n, rng)
        return Ensemble.from_factors(df, where=f"prior {self.name}"), lat


def prior_path(name: str) -> Path:
    """The TOML of `name`: a file, or a prior shipped in the package (`population_perfold`,
    `population`)."""
    p = Path(name)
    if p.is_file():
        return p
    stem = name[:-5] if name.endswith(".toml") else name
    shipped = PRIORS_DIR / f"{stem}.toml"
    if "/" not in stem and shipped.is_file():
        return shipped
    known = ", ".join(sorted(q.stem for q in PRIORS_DIR.glob("*.toml")))
    raise SpecError(f"prior {name!r}: no such file and no shipped prior (shipped: {known})")


def load_prior(name: str) -> Prior:
    """Read and resolve a prior TOML (module docstring); SpecError names file and field."""
    from ..io import read_toml
    from ..model.params import read_subjects

    path = prior_path(name)
    doc = read_toml(path, SpecError)
    where = str(path)

    def table(key: str) -> dict[str, Any]:
        parts = key.split(".")
        t: Any = doc
        for p in parts:
            t = t.get(p) if isinstance(t, dict) else None
        if not isinstance(t, dict):
            raise SpecError(f"{where}: [{key}] missing")
        return t

    def num(t: dict[str, Any], key: str, sect: str, lo: float = 0.0, hi: float = np.inf
            ) -> float:
        v = t.get(key)
        if (not isinstance(v, int | float) or isinstance(v, bool) or not np.isfinite(v)
                or not lo <= v <= hi):
            raise SpecError(f"{where}: [{sect}] {key} = {v!r} must be a number in "
                            f"[{lo:g}, {hi:g}]")
        return float(v)

    def pair(t: dict[str, Any], key: str, sect: str) -> tuple[float, float]:
        v = t.get(key)
        if (not isinstance(v, list) or len(v) != 2 or not all(
                isinstance(x, int | float) and not isinstance(x, bool) for x in v)
                or not 0 < v[0] <= v[1]):
            raise SpecError(f"{where}: [{sect}] {key} = {v!r} must be [lo, hi], 0 < lo <= hi")
        return float(v[0]), float(v[1])

    lv = table("levels")
    if lv.get("source") != "appendix_a":
        raise SpecError(f"{where}: [levels] source = {lv.get('source')!r}; supported: "
                        f"'appendix_a'")
    widen = num(lv, "widen", "levels", 0.1, 10.0)
    ridge = num(lv, "ridge_log_sd", "levels", 0.0, 1.0)
    df = read_subjects()
    per = []
    for f in LEVELS:
        if f == "kappa":
            cols = [f"kappa_{fk}_{j}" for fk in FOLD_KEYS for j in range(1, N_SEG + 2)]
        elif f in ("m", "k", "kappa_s"):
            cols = [f"{f}_{fk}_{i}" for fk in FOLD_KEYS for i in range(1, N_SEG + 1)]
        else:
            cols = [f]
        per.append(np.log(df[cols].to_numpy(dtype=np.float64)).mean(axis=1))
    x = np.stack(per, axis=1)  # (14, 8)
    mean = x.mean(axis=0)
    cov = np.cov(x, rowvar=False) * widen ** 2 + np.eye(len(LEVELS)) * ridge ** 2
    d_lo = np.stack([df[[f"d_{fk}_lo_{i}" for i in range(1, N_SEG + 1)]].to_numpy()
                     for fk in FOLD_KEYS], axis=1)  # (14, 2, 3)
    d_up = np.stack([df[[f"d_{fk}_up_{i}" for i in range(1, N_SEG + 1)]].to_numpy()
                     for fk in FOLD_KEYS], axis=1)
    sh, fo, gr, sg = (table(k) for k in ("shape", "asymmetry.fold", "asymmetry.gradient",
                                         "asymmetry.segment"))
    source = sh.get("source")
    if source not in SHAPE_SOURCES:
        raise SpecError(f"{where}: [shape] source = {source!r}; supported: "
                        f"{', '.join(repr(v) for v in SHAPE_SOURCES)}")

    def per_fold(v: np.ndarray) -> np.ndarray:  # (14, 2, count)
        if source == "appendix_a":
            return v
        return np.repeat(v.mean(axis=1, keepdims=True), 2, axis=1)  # the folds' mean

    shapes = {"d_lo": per_fold(d_lo)}
    for j, f in enumerate(("m", "k", "kappa_s", "kappa")):
        count = N_SEG + 1 if f == "kappa" else N_SEG
        a = np.log(np.stack([df[[f"{f}_{fk}_{i}" for i in range(1, count + 1)]].to_numpy(
            dtype=np.float64) for fk in FOLD_KEYS], axis=1))  # (14, 2, count)
        shapes[f] = per_fold(a) - x[:, j, None, None]  # less the level
    shape = {k: num(sh, k, "shape", 0.0, 2.0) for k in ("m_log_sd", "k_log_sd",
                                                        "kappa_s_log_sd", "kappa_log_sd")}

    def mix(t: dict[str, Any], sect: str) -> dict[str, float]:
        return {"small_log_sd": num(t, "small_log_sd", sect, 0.0, 2.0),
                "large_log_sd": num(t, "large_log_sd", sect, 0.0, 2.0),
                "p_large": num(t, "p_large", sect, 0.0, 1.0)}

    segment = {"p": num(sg, "p", "asymmetry.segment", 0.0, 1.0),
               "m_log_sd": num(sg, "m_log_sd", "asymmetry.segment", 0.0, 2.0),
               "k_log_sd": num(sg, "k_log_sd", "asymmetry.segment", 0.0, 2.0)}
    rest = table("rest")
    ca = table("camera")
    frames = ca.get("frames")
    if not isinstance(frames, int) or isinstance(frames, bool) or frames < 16:
        raise SpecError(f"{where}: [camera] frames = {frames!r} must be an integer >= 16")
    over = ca.get("oversample")
    if not isinstance(over, int) or isinstance(over, bool) or not 1 <= over <= 100:
        raise SpecError(f"{where}: [camera] oversample = {over!r} must be an integer 1..100")
    camera = Camera(frame_rate_hz=num(ca, "frame_rate_hz", "camera", 100.0, 1e6),
                    frames=frames, glottal_px=pair(ca, "glottal_px", "camera"),
                    glottal_length_cm=num(ca, "glottal_length_cm", "camera", 1e-3, 10.0),
                    noise_px=num(ca, "noise_px", "camera", 0.0, 100.0),
                    start_ms=pair(ca, "start_ms", "camera"), oversample=over)
    name = doc.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise SpecError(f"{where}: name = {name!r} must be a non-empty string")
    return Prior(name=name, source=where, level_mean=mean, level_cov=cov, shape=shape,
                 fold=mix(fo, "asymmetry.fold"), gradient=mix(gr, "asymmetry.gradient"),
                 segment=segment, shapes=shapes,
                 d_offset_cm=np.median(d_up - d_lo, axis=(0, 1)),
                 d_lo_sd_cm=num(rest, "d_lo_sd_cm", "rest", 0.0, 0.2), camera=camera,
                 widen=widen)
