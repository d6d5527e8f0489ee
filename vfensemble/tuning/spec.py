"""What a tune is asked to do, as frozen config objects validated once, where they are
made: `Noise` (the camera noise and where it came from), `FitSpec` (how members are
simulated and compared), `SearchSpec` (the global search's settings), `RegionSpec` (the
region's level, grids and iterations) and `TuneSpec` (the whole tune, holding the others).

The CLI builds them from its options; `tune(...)` and `profile_region(...)` take them as
they are. Messages name the CLI option of a bad value, the same from Python. A further
step of the tune gets its own spec and a field of `TuneSpec` (None: the step is not run).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import SpecError
from ..waveform import Waveform
from .scoring import FINE, SETTLED, Lengths, Tolerances
from .space import DIMENSIONS, WIDE_DIMENSIONS

METHODS = ("thesis", "global", "both")
LEVEL = 0.95
# Global step (in the [0, 1] coordinates) around a data-driven start: the start's basin is
# narrow; at the default 0.15 no member of 6000 improved on it (P1 twin, docs/tuning.md).
DATA_START_SIGMA = 0.04


def check_level(level: float) -> float:
    """`level` as a float in (0, 1), else SpecError naming --level."""
    if not (np.isfinite(level) and 0.0 < level < 1.0):
        raise SpecError(f"--level: must be a number in (0, 1), got {level!r}")
    return float(level)


def check_noise(noise: float | None, what: str = "--noise-cm") -> float | None:
    """`noise` (None kept) as a finite float > 0, else SpecError naming `what`."""
    if noise is None:
        return None
    if not (np.isfinite(noise) and noise > 0):
        raise SpecError(f"{what}: must be a finite number > 0, got {noise!r}")
    return float(noise)


@dataclass(frozen=True)
class Noise:
    """Camera noise of the edges, rms in cm (`cm`; None: not given, the region estimates it
    from the best fit's residual and the report's noise floor is one pixel of the
    waveform's stated scale), and where it came from (`source`, for the report)."""

    cm: float | None = None
    source: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "cm", check_noise(self.cm))
        if self.cm is not None and not self.source:
            object.__setattr__(self, "source", "given")

    @classmethod
    def of_options(cls, target: Waveform, noise_px: float | None = None,
                   noise_cm: float | None = None) -> Noise:
        """The noise of `tune --noise-px / --noise-cm` (at most one): pixels through the
        cm per pixel the waveform states."""
        from .objective import pixel_cm_of

        check_noise(noise_px, "--noise-px")
        check_noise(noise_cm, "--noise-cm")
        if noise_px is not None and noise_cm is not None:
            raise SpecError("give only one of --noise-px and --noise-cm")
        if noise_cm is not None:
            return cls(noise_cm, "--noise-cm")
        if noise_px is None:
            return cls()
        px = pixel_cm_of(target)
        if not np.isfinite(px):
            raise SpecError(f"--noise-px: {target.source} states no cm per pixel; give "
                            "--cm-per-px or --noise-cm")
        return cls(noise_px * px, f"--noise-px {noise_px:g} x {px:.6g} cm per pixel")


@dataclass(frozen=True)
class FitSpec:
    """How members are simulated and compared with the waveform: the stage lengths, the
    tolerances, the coordinates searched (`space.py`), the RK4 step (ms; None: the
    default) and the weight w of J's time-domain term."""

    lengths: Lengths = FINE
    tol: Tolerances = field(default_factory=Tolerances)
    dims: tuple = DIMENSIONS
    dt_ms: float | None = None
    time_weight: float = 1.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.time_weight) and self.time_weight > 0):
            raise SpecError(f"--time-weight: must be a finite number > 0, got "
                            f"{self.time_weight!r}")


@dataclass(frozen=True)
class SearchSpec:
    """The global search (`global_search.py`): CMA-ES step `sigma0` in [0, 1] coordinates,
    generations without improvement before a restart, the share of the budget kept for
    the local phase (polish and basin hops)."""

    sigma0: float = 0.15
    stall_generations: int = 40
    polish_fraction: float = 0.5

    def __post_init__(self) -> None:
        if not (np.isfinite(self.sigma0) and self.sigma0 > 0):
            raise SpecError(f"search sigma0: must be a finite number > 0, got {self.sigma0!r}")
        if self.stall_generations < 1:
            raise SpecError(f"search stall_generations: must be at least 1, got "
                            f"{self.stall_generations!r}")
        if not 0.0 <= self.polish_fraction < 1.0:
            raise SpecError(f"search polish_fraction: must lie in [0, 1), got "
                            f"{self.polish_fraction!r}")


@dataclass(frozen=True)
class RegionSpec:
    """How the region is computed: level, grid points of the Q_lr and Q_ap profiles and per
    axis of the joint grid (0: that profile is not asked), LM iterations of the profiles,
    member budget, and a progress hook (the CLI writes region.parquet from it)."""

    level: float = LEVEL
    n_lr: int = 7
    n_ap: int = 7
    n_joint: int = 4
    max_iterations: int = 8
    budget: float = np.inf
    on_progress: Callable[[Any], None] | None = None  # gets a region.Region

    def __post_init__(self) -> None:
        check_level(self.level)
        for name in ("n_lr", "n_ap", "n_joint"):
            if getattr(self, name) < 0:
                raise SpecError(f"region {name}: must be >= 0, got {getattr(self, name)!r}")
        if self.max_iterations < 1:
            raise SpecError(f"--region-iterations: must be at least 1, got "
                            f"{self.max_iterations}")

    @classmethod
    def of_grid(cls, grid: int = 7, iterations: int = 8, level: float = LEVEL) -> RegionSpec:
        """`tune --region-grid N`: N points per profile, (N + 1) // 2 per joint axis."""
        if grid < 2:
            raise SpecError(f"--region-grid: must be at least 2, got {grid}")
        return cls(level=level, n_lr=grid, n_ap=grid, n_joint=(grid + 1) // 2,
                   max_iterations=iterations)


@dataclass(frozen=True)
class TuneSpec:
    """A tune (`tune.tune`): method (thesis, global or both), tolerances, member budget
    (None: unlimited for the thesis stages, 6000 per global search), seed of the global
    search, RK4 step, the data-driven start, independent global searches (`starts`), w,
    the noise, and the steps after the fit: `region` (None: not computed)."""

    method: str = "both"
    tol: Tolerances = field(default_factory=Tolerances)
    budget: int | None = None
    seed: int = 0
    dt_ms: float | None = None
    data_start: bool = False
    starts: int = 1
    time_weight: float = 1.0
    noise: Noise = field(default_factory=Noise)
    region: RegionSpec | None = None

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise SpecError(f"--method: expected one of {', '.join(METHODS)}, got "
                            f"{self.method!r}")
        if self.budget is not None and self.budget < 1:
            raise SpecError(f"--budget: must be a positive number of members, got "
                            f"{self.budget}")
        if self.starts < 1:
            raise SpecError(f"--starts: must be a positive number of global searches, got "
                            f"{self.starts}")
        if self.data_start and self.method == "thesis":
            raise SpecError("--data-start: runs the data-driven start and the global search; "
                            "use --method global or both")
        self.fit  # noqa: B018  (validates the time weight)

    @property
    def fit(self) -> FitSpec:
        """How members are compared: with the data-driven start, the settled lengths (60 ms
        onset dropped) and the wide space (d per layer, ζ)."""
        return FitSpec(SETTLED if self.data_start else FINE, self.tol,
                       WIDE_DIMENSIONS if self.data_start else DIMENSIONS, self.dt_ms,
                       self.time_weight)

    @property
    def search(self) -> SearchSpec:
        """The global search's settings: a narrow step around a data-driven start."""
        return SearchSpec(sigma0=DATA_START_SIGMA) if self.data_start else SearchSpec()

    @classmethod
    def of(cls, spec: TuneSpec | None = None, **options: Any) -> TuneSpec:
        """`spec`, or a TuneSpec of keyword `options` (not both)."""
        if spec is not None and options:
            raise TypeError(f"tune: give a TuneSpec or options, not both ({sorted(options)})")
        return spec if spec is not None else cls(**options)
