"""Sweep members: spec -> axis values -> Ensemble, shard by shard (never all at once).

Member j of a grid is the multi-index `np.unravel_index(j, counts)` (first axis slowest);
member j of a Sobol sweep is point j of the seeded scrambled sequence (`fast_forward`);
member j of a Latin hypercube is row j of the seeded design; the members of shard s of a
prior sweep are the draws of `numpy.random.default_rng([seed, s])` from the prior. Every
shard is therefore reproducible on its own, on any machine, in any order.
"""

from __future__ import annotations

import warnings
from functools import lru_cache

import numpy as np

from ..errors import ParameterError, SpecError
from ..model.ensemble import Ensemble
from ..model.params import FIELD_NAMES
from .axis import apply_axes
from .spec import SweepSpec


def axis_points(spec: SweepSpec, start: int, stop: int) -> np.ndarray:
    """Axis values (stop - start, n_axes) of members [start, stop)."""
    if not 0 <= start <= stop <= spec.members:
        raise SpecError(f"{spec.source}: members [{start}, {stop}) outside 0..{spec.members}")
    d = len(spec.axes)
    if spec.sampling == "grid":
        multi = np.unravel_index(np.arange(start, stop), [a.size for a in spec.axes])
        return np.stack([a.grid_value_at(i) for a, i in zip(spec.axes, multi, strict=True)],
                        axis=1)
    if spec.sampling == "sobol":
        from scipy.stats import qmc

        sampler = qmc.Sobol(d, scramble=True, rng=spec.seed)
        if start:
            sampler.fast_forward(start)
        with warnings.catch_warnings():
            # Balance properties need powers of two; a shard is a slice of the sequence.
            warnings.simplefilter("ignore", UserWarning)
            u = sampler.random(stop - start)
    else:
        u = _lhs(d, spec.members, spec.seed)[start:stop]
    return np.stack([a.from_unit(u[:, i]) for i, a in enumerate(spec.axes)], axis=1)


@lru_cache(maxsize=2)
def _lhs(d: int, members: int, seed: int) -> np.ndarray:
    from scipy.stats import qmc

    u = qmc.LatinHypercube(d, rng=seed).random(members)
    u.setflags(write=False)
    return u


def shard_members(spec: SweepSpec, index: int) -> tuple[Ensemble, np.ndarray, np.ndarray]:
    """Shard `index`: (ensemble, axis values (M, n_axes), global member ids (M,))."""
    if not 0 <= index < spec.n_shards:
        raise SpecError(f"{spec.source}: shard {index} outside 0..{spec.n_shards - 1}")
    start, stop = spec.shard_range(index)
    if spec.sampling == "prior":
        return prior_members(spec, index)
    points = axis_points(spec, start, stop)
    base = spec.base_set()
    size = stop - start
    values = {k: np.broadcast_to(np.asarray(getattr(base, k), dtype=np.float64),
                                 (size,) + np.shape(getattr(base, k))).copy()
              for k in FIELD_NAMES}
    apply_axes(values, spec.axes, points, base.n)
    ids = np.arange(start, stop)
    try:
        ens = Ensemble.from_arrays(base.n, base.body, base.aero, base=base, size=size,
                                   **values)
    except ParameterError as exc:
        # The combination of axes broke a bound that each axis alone keeps.
        raise SpecError(f"{spec.source}: shard {index}: {exc}") from None
    ens.names = [f"m{j}" for j in ids]
    return ens, points, ids


#: The drawn values a prior sweep's shard keeps per member (`posterior.prior.Prior.sample`).
PRIOR_COLUMNS = ("shape_subject", "fold_side", "fold_log_m", "fold_log_k", "grad_log_m",
                 "grad_log_k", "seg_log_m", "seg_log_k", "Ps", "glottal_px", "noise_px",
                 "start_ms")


def joined(ensembles: list[Ensemble]) -> Ensemble:
    """The members of `ensembles` (one model) as one ensemble, in order: several shards in
    one kernel launch."""
    if len(ensembles) == 1:
        return ensembles[0]
    first = ensembles[0]
    return Ensemble(np.concatenate([e.values for e in ensembles]), first.n, first.body,
                    first.aero, [name for e in ensembles for name in e.names], validate=False)


def prior_members(spec: SweepSpec, index: int) -> tuple[Ensemble, np.ndarray, np.ndarray]:
    """Shard `index` of a prior sweep: (ensemble, drawn values (M, len(PRIOR_COLUMNS)),
    member ids): the draws of `default_rng([seed, index])`, the same on any machine."""
    start, stop = spec.shard_range(index)
    ens, lat = spec.load_prior().ensemble(stop - start, np.random.default_rng(
        [spec.seed, index]))
    ids = np.arange(start, stop)
    ens.names = [f"m{j}" for j in ids]
    return ens, np.stack([lat[k] for k in PRIOR_COLUMNS], axis=1), ids
