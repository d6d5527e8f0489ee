"""Camera settings an estimator is trained for: what a recording holds (frame rate, frames,
noise, probes along the glottis) and which features are read from it.

`population` is the 256 ms estimators' (the shipped priors' camera: 2000 frames/s, 512
frames, 1 px); `clip30` the real-clip setting of `clip30_perfold` and `clip30` (30
consecutive frames at a frame rate drawn log-uniformly over 3000-8000 frames/s, as BAGLS
clips hold, read by the clip features of `observe.clip_features`); the `rec_*` settings
vary one thing at a time around the population's camera for "what a recording must hold"
(docs/posterior.md).

Every setting sees the same simulated patients (`tools/simulate_settings.py`: one
trajectory per member at `FINE_HZ`, every setting's camera on it); the camera's own draws
(frame rate, first frame, pixel scale) come from `default_rng([seed, shard, 1, code])`,
`code` the setting's `code`, so a member's observation is reproducible from its id.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from .observe import HARMONICS, camera_at, clip_features, feature_names, features

#: The fine output rate of the generator's trajectories (Hz): 2000 and 4000 frames/s are
#: whole steps of it; other rates are interpolated (`observe.camera_at`).
FINE_HZ = 20000.0
GLOTTAL_LENGTH_CM = 1.2


@dataclass(frozen=True)
class Setting:
    """A camera setting: frame rate range (Hz; one value when lo = hi, else log-uniform),
    frames, noise (px rms), probes along the glottis, feature kind ("harmonic" |
    "clip"), first frame range (ms after the start from rest), glottal length range (px,
    log-uniform)."""

    name: str
    frame_rate_hz: tuple[float, float]
    frames: int
    noise_px: float = 1.0
    probes: int = 3
    kind: str = "harmonic"
    start_ms: tuple[float, float] = (20.0, 60.0)
    glottal_px: tuple[float, float] = (192.0, 320.0)
    harmonics: int = HARMONICS  # per channel, of the harmonic features

    @property
    def code(self) -> int:
        return zlib.crc32(self.name.encode()) & 0x7FFFFFFF

    @property
    def feature_names(self) -> tuple[str, ...]:
        return feature_names(self.kind, self.probes, self.harmonics)

    @property
    def simulate_ms(self) -> float:
        """Simulated time that holds the latest frame (and one fine sample after it)."""
        return self.start_ms[1] + 1000.0 * (self.frames + 1) / self.frame_rate_hz[0] + 1.0

    def describe(self) -> dict:
        return {"name": self.name, "frame_rate_hz": list(self.frame_rate_hz),
                "frames": self.frames, "noise_px": self.noise_px, "probes": self.probes,
                "features": self.kind, "start_ms": list(self.start_ms),
                "glottal_px": list(self.glottal_px), "harmonics": self.harmonics}

    def draw(self, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """The camera's draws for n members: frame rate (Hz), first frame (ms), pixels."""
        lo, hi = self.frame_rate_hz
        fs = np.exp(rng.uniform(np.log(lo), np.log(hi), n)) if hi > lo else np.full(n, lo)
        return {"frame_rate_hz": fs, "start_ms": rng.uniform(*self.start_ms, n),
                "glottal_px": np.exp(rng.uniform(*np.log(self.glottal_px), n))}

    def observe(self, fine: np.ndarray, cam: dict[str, np.ndarray],
                rng: np.random.Generator) -> np.ndarray:
        """Frames (N, frames, 2P) cm of trajectories `fine` (N, samples, 6) at `FINE_HZ`."""
        return camera_at(fine, FINE_HZ, cam["frame_rate_hz"], self.frames, cam["start_ms"],
                         cam["glottal_px"], np.full(len(fine), self.noise_px),
                         GLOTTAL_LENGTH_CM, rng, self.probes)

    def features(self, frames: np.ndarray, fs_hz: np.ndarray | float) -> np.ndarray:
        """The setting's features (N, F) of frames (N, L, 2P) at frame rates fs_hz."""
        if self.kind == "clip":
            return clip_features(frames, fs_hz)
        fs = np.unique(np.asarray(fs_hz, dtype=np.float64))
        if fs.size != 1:
            raise ValueError(f"setting {self.name}: harmonic features need one frame rate")
        return features(frames, float(fs[0]), self.harmonics)


#: Real clips: the first frame anywhere in sustained phonation (180-305 ms, inside the
#: 189-317 ms that decide `sustained`), a glottal length of 40-320 px (BAGLS clips' axes
#: measure about 45-220 px).
CLIP30 = Setting("clip30", (3000.0, 8000.0), 30, kind="clip", start_ms=(180.0, 305.0),
                 glottal_px=(40.0, 320.0))
BASE = Setting("rec_base", (2000.0, 2000.0), 512)
#: Section 6 of the posterior issue: one thing varied at a time around BASE (1 px, 256 ms,
#: 2000 frames/s, 3 probes). The 30-frame point reads the clip features (the harmonic
#: features' FFT f0 is not defined on 30 frames).
RECORDING = {
    s.name: s for s in (
        BASE,
        Setting("rec_30f_4k", (4000.0, 4000.0), 30, kind="clip"),
        Setting("rec_64ms", (2000.0, 2000.0), 128),
        Setting("rec_128ms", (2000.0, 2000.0), 256),
        Setting("rec_1s", (2000.0, 2000.0), 2000),
        Setting("rec_noise_0.5", (2000.0, 2000.0), 512, noise_px=0.5),
        Setting("rec_noise_2", (2000.0, 2000.0), 512, noise_px=2.0),
        Setting("rec_4k", (4000.0, 4000.0), 1024),
        Setting("rec_8k", (8000.0, 8000.0), 2048),
        Setting("rec_probes_5", (2000.0, 2000.0), 512, probes=5),
        Setting("rec_probes_7", (2000.0, 2000.0), 512, probes=7),
    )}
#: What the summary must hold: the baseline's recording read with more harmonics per channel
#: (docs/posterior.md, section 3: the tempered-SMC check says the six edges hold more).
SUMMARIES = {s.name: s for s in (Setting("sum_harm8", (2000.0, 2000.0), 512, harmonics=8),)}
SETTINGS = {CLIP30.name: CLIP30, **RECORDING, **SUMMARIES}


def read_generated(folder, setting: str):
    """(generation meta with the setting's description and feature names, every member's
    row, the setting's rows (sustained members)) of a `tools/simulate_settings.py` folder,
    over the shards the setting has."""
    import json
    from pathlib import Path

    import pandas as pd

    from ..errors import SpecError

    folder = Path(folder)
    s = get_setting(setting)
    files = sorted((folder / setting).glob("shard-*.parquet"))
    if not files:
        raise SpecError(f"{folder / setting}: no shards (run tools/simulate_settings.py "
                        f"--settings {setting})")
    meta = json.loads((folder / "settings.json").read_text())
    members = pd.concat([pd.read_parquet(folder / "members" / f.name) for f in files],
                        ignore_index=True)
    rows = pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)
    meta = {**meta, "setting": {**s.describe(), "feature_names": list(s.feature_names)},
            "folder": str(folder), "shards": len(files)}
    return meta, members, rows


def get_setting(name: str) -> Setting:
    """The setting `name` (ValueError naming the known ones)."""
    if name not in SETTINGS:
        raise ValueError(f"setting {name!r}: known {', '.join(SETTINGS)}")
    return SETTINGS[name]
