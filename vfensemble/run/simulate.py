"""`simulate(...)`: integrate an ensemble in chunks under a memory budget.

Parameters -> kernels -> trajectories. The kernel integrates with fixed-step RK4; the
outputs are decimated to the camera rate `fs_hz` (default 2000 Hz, the thesis' system).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..model.ensemble import Ensemble
from ..model.params import ParameterSet
from ..progress import Progress, warn_long_run
from ..waveform import Waveform, channel_names

# Default step from the convergence study (docs/readings.md, "Choosing dt"): limit-cycle frequencies
# within 0.05% of a tight DOP853 reference on every clean limit cycle tested, at half the
# cost of dt = 0.005 ms (which is no better on the first 20 ms of grazing contacts).
DEFAULT_DT_MS = 0.01
DEFAULT_FS_HZ = 2000.0
DEFAULT_BUDGET_MB = 2000.0
X0_COVER_CM = 0.1  # thesis initial condition: every cover mass displaced 0.1 cm
MAX_STEPS = 2**31 - 2  # the kernel counts steps in 32-bit integers


@dataclass
class SimulationResult:
    """Trajectories of N members: observed edges and, on request, states and aerodynamics.

    Attributes:
        time_ms: Sample times (ms), (samples,), t = s / fs_hz.
        edges: The camera's signals (docs/model.md §2) in cm, (N, samples, 2n): left fold
            ventral..dorsal, then right; right fold positive, left negative.
        channels: The 2n channel names (`left_ventral`, ..., `right_dorsal` for n = 3).
        diverged: (N,) True where a member turned non-finite or left |x| <= bound_cm.
        diverged_at_ms: (N,) the time it did so, NaN where it did not.
        ensemble: The members simulated.
        dt_ms: The RK4 step (ms).
        fs_hz: The output rate (Hz).
        states: With `states=True`: (N, samples, S) positions then velocities (cm, cm/ms),
            named by `state_names`; else None.
        state_names: Names of the state columns.
        aero: With `aero=True`: (N, samples, 3n + 3) glottal areas (cm²), pressures
            (g/(cm·ms²)) and flow (cm³/ms), named by `aero_names`; else None.
        aero_names: Names of the aerodynamic columns.
        final_state: (N, S) the state at the last step (to continue a run as `y0`).
    """

    time_ms: np.ndarray  # (samples,)
    edges: np.ndarray  # (N, samples, 2n), cm, left fold then right, right positive
    channels: list[str]
    diverged: np.ndarray  # (N,) bool
    diverged_at_ms: np.ndarray  # (N,) float, NaN where healthy
    ensemble: Ensemble
    dt_ms: float
    fs_hz: float
    states: np.ndarray | None = None  # (N, samples, S)
    state_names: list[str] = field(default_factory=list)
    aero: np.ndarray | None = None  # (N, samples, 3n + 3)
    aero_names: list[str] = field(default_factory=list)
    final_state: np.ndarray | None = None  # (N, S)

    def __len__(self) -> int:
        return self.edges.shape[0]

    def waveform(self, i: int = 0, source: str = "") -> Waveform:
        """Member i as a `Waveform` (cm), ready for `analyze` or `write_waveform`."""
        source = source or f"vfensemble simulate: {self.ensemble.names[i]}"
        return Waveform(self.time_ms.copy(), self.edges[i].copy(), list(self.channels),
                        self.fs_hz, "cm", source, {"dt_ms": self.dt_ms})


def initial_state(ens: Ensemble, x0_cover_cm: float = X0_COVER_CM,
                  x0_body_cm: float = 0.0) -> np.ndarray:
    """The thesis' start: every cover mass at x0_cover_cm, body at x0_body_cm, at rest."""
    from ..kernels import StateLayout

    sl = StateLayout(ens.n)
    y = np.zeros((len(ens), sl.size))
    for f in range(2):
        for layer in range(2):
            for i in range(ens.n):
                y[:, sl.pos(f, layer, i)] = x0_cover_cm
        if ens.body == "moving":
            y[:, sl.body(f)] = x0_body_cm
    return y


def as_ensemble(params: ParameterSet | Sequence[ParameterSet] | Ensemble) -> Ensemble:
    if isinstance(params, Ensemble):
        return params
    return Ensemble.from_sets(params)


def step_plan(duration_ms: float, dt_ms: float, fs_hz: float) -> tuple[int, int, int]:
    """(n_samples, decim, n_steps): samples at t = s·decim·dt, s = 0..n_samples-1."""
    for name, v in (("duration_ms", duration_ms), ("dt_ms", dt_ms), ("fs_hz", fs_hz)):
        if not (np.isfinite(v) and v > 0):
            raise ParameterError(f"{name} = {v!r} must be a finite number > 0")
    ratio = 1000.0 / fs_hz / dt_ms
    decim = int(round(ratio))
    if decim < 1 or abs(ratio - decim) > 1e-6 * ratio:
        raise ParameterError(f"dt_ms = {dt_ms:g} must divide the output period "
                             f"{1000.0 / fs_hz:g} ms (fs_hz = {fs_hz:g}) a whole number of times")
    n_samples = int(np.floor(duration_ms * fs_hz / 1000.0 + 1e-9))
    if n_samples < 2:
        raise ParameterError(f"duration_ms = {duration_ms:g} gives fewer than 2 samples "
                             f"at {fs_hz:g} Hz")
    n_steps = (n_samples - 1) * decim
    if n_steps > MAX_STEPS:
        raise ParameterError(f"duration_ms = {duration_ms:g} at dt_ms = {dt_ms:g} is "
                             f"{n_steps} RK4 steps, over the kernel's {MAX_STEPS}")
    return n_samples, decim, n_steps


def chunk_size(n: int, n_samples: int, states: bool, aero: bool, budget_mb: float) -> int:
    """Members per kernel launch so that one chunk's arrays stay within the budget."""
    from ..kernels import StateLayout, aero_names

    per_sample = 2 * n + (StateLayout(n).size if states else 0) + (
        len(aero_names(n)) if aero else 0)
    per_member = 8 * (n_samples * per_sample + 4 * StateLayout(n).size + 2 * 120)
    return max(1, int(budget_mb * 1e6 // per_member))


def iter_chunks(params: ParameterSet | Sequence[ParameterSet] | Ensemble, *,
                duration_ms: float = 280.0, dt_ms: float | None = None,
                fs_hz: float = DEFAULT_FS_HZ, states: bool = False, aero: bool = False,
                y0: np.ndarray | None = None, x0_cover_cm: float = X0_COVER_CM,
                x0_body_cm: float = 0.0, bound_cm: float = 1.0,
                budget_mb: float = DEFAULT_BUDGET_MB, chunk_members: int | None = None,
                progress: bool = True) -> Iterator[tuple[slice, SimulationResult]]:
    """Yield (member slice, result of that chunk): one kernel launch per chunk.

    Memory stays bounded by the budget for any N when the caller reduces each chunk (keep
    what you need of each `SimulationResult` and drop the rest). The arguments are those of
    `simulate`; `chunk_members` fixes the chunk size instead of the budget.

    Raises:
        ParameterError: As `simulate`.
    """
    from ..kernels import StateLayout, aero_names, run_chunk

    ens = as_ensemble(params)
    dt_ms = DEFAULT_DT_MS if dt_ms is None else float(dt_ms)
    n_samples, decim, n_steps = step_plan(duration_ms, dt_ms, fs_hz)
    sl = StateLayout(ens.n)
    if y0 is None:
        y0 = initial_state(ens, x0_cover_cm, x0_body_cm)
    y0 = np.asarray(y0, dtype=np.float64)
    if y0.shape != (len(ens), sl.size):
        raise ParameterError(f"y0: expected shape {(len(ens), sl.size)}, got {y0.shape}")
    if not np.all(np.isfinite(y0)):
        raise ParameterError("y0: initial state must be finite")
    size = chunk_members or chunk_size(ens.n, n_samples, states, aero, budget_mb)
    time_ms = np.arange(n_samples) * decim * dt_ms
    bar = Progress(len(ens), "members", enabled=progress)
    n_chunks = -(-len(ens) // size)

    def estimate(chunk_s: float) -> None:  # once, from the first chunk (all chunks alike)
        warn_long_run(chunk_s * n_chunks, f"integrating {len(ens)} member(s) over "
                      f"{n_steps:,} RK4 steps each ({duration_ms:g} ms at dt {dt_ms:g} ms)")

    try:
        for start in range(0, len(ens), size):
            sel = slice(start, min(start + size, len(ens)))
            sub = ens.subset(sel)
            out = run_chunk(sub.values, ens.n, ens.body, ens.aero, y0[sel], n_steps, decim,
                            dt_ms, n_samples, bound_cm, states, aero,
                            on_estimate=estimate if start == 0 else None)
            div = out.diverged_step >= 0
            at = np.where(div, out.diverged_step * dt_ms, np.nan)
            yield sel, SimulationResult(
                time_ms=time_ms, edges=out.edges, channels=channel_names(ens.n),
                diverged=div, diverged_at_ms=at, ensemble=sub, dt_ms=dt_ms, fs_hz=fs_hz,
                states=out.states, state_names=sl.names() if states else [],
                aero=out.aero, aero_names=aero_names(ens.n) if aero else [],
                final_state=out.final_state)
            bar.update(sel.stop - sel.start)
    finally:
        bar.close()


def simulate(params: ParameterSet | Sequence[ParameterSet] | Ensemble, *,
             duration_ms: float = 280.0, dt_ms: float | None = None,
             fs_hz: float = DEFAULT_FS_HZ, states: bool = False, aero: bool = False,
             y0: np.ndarray | None = None, x0_cover_cm: float = X0_COVER_CM,
             x0_body_cm: float = 0.0, bound_cm: float = 1.0,
             budget_mb: float = DEFAULT_BUDGET_MB, chunk_members: int | None = None,
             progress: bool = True) -> SimulationResult:
    """Integrate every member with fixed-step RK4 (docs/model.md, eqs. 3.1-3.8), in memory.

    Members that turn non-finite or leave |x| <= bound_cm are flagged `diverged` with the
    time and stop; the others are untouched. For ensembles whose full output would not fit
    the budget, reduce chunk by chunk with `iter_chunks` instead. The first call for a
    (n, body, aero) compiles its kernel (seconds; cached on disk across runs).

    Args:
        params: One set, a sequence of sets of the same model, or an `Ensemble`.
        duration_ms: Simulated time (ms); outputs at t = 0, 1/fs_hz, ... < duration_ms.
        dt_ms: RK4 step (ms); None: 0.01 ms (docs/readings.md, "Choosing dt"). Must divide
            the output period 1000 / fs_hz a whole number of times.
        fs_hz: Output rate (Hz), the camera's (default 2000, the thesis' system).
        states: Also keep every state variable (memory: S = 4(2n + 1) values per sample).
        aero: Also keep the glottal areas, pressures and flow.
        y0: (N, S) initial states; None: the thesis' start (`x0_cover_cm`, `x0_body_cm`).
        x0_cover_cm: Initial displacement of every cover mass (cm), at rest.
        x0_body_cm: Initial displacement of the body masses (cm).
        bound_cm: A member whose |x| exceeds this (cm) stops as diverged.
        budget_mb: Memory for one launch's outputs (MB); larger runs are chunked.
        chunk_members: Members per launch (None: from `budget_mb`).
        progress: A members/s bar on stderr (only on a terminal and for runs over 1 s).

    Returns:
        The trajectories of every member, in input order.

    Raises:
        ParameterError: A non-positive duration, step or rate, a step that does not divide
            the output period, a `y0` of the wrong shape or not finite, sets of different
            models, or a full output larger than `budget_mb` (use `iter_chunks`).
    """
    ens = as_ensemble(params)
    dt = DEFAULT_DT_MS if dt_ms is None else float(dt_ms)
    n_samples, _, _ = step_plan(duration_ms, dt, fs_hz)
    from ..kernels import StateLayout, aero_names

    per_sample = 2 * ens.n + (StateLayout(ens.n).size if states else 0) + (
        len(aero_names(ens.n)) if aero else 0)
    total_mb = len(ens) * n_samples * per_sample * 8 / 1e6
    if total_mb > budget_mb:
        raise ParameterError(
            f"simulate: the full output of {len(ens)} members is {total_mb:.0f} MB, over the "
            f"{budget_mb:.0f} MB budget; reduce per chunk with iter_chunks()")
    parts = list(iter_chunks(ens, duration_ms=duration_ms, dt_ms=dt, fs_hz=fs_hz,
                             states=states, aero=aero, y0=y0, x0_cover_cm=x0_cover_cm,
                             x0_body_cm=x0_body_cm, bound_cm=bound_cm, budget_mb=budget_mb,
                             chunk_members=chunk_members, progress=progress))
    if len(parts) == 1:
        res = parts[0][1]
        res.ensemble = ens
        return res
    first = parts[0][1]

    def cat(attr: str) -> Any:
        vals = [getattr(p, attr) for _, p in parts]
        return None if vals[0] is None else np.concatenate(vals)

    return SimulationResult(
        time_ms=first.time_ms, edges=cat("edges"), channels=first.channels,
        diverged=cat("diverged"), diverged_at_ms=cat("diverged_at_ms"), ensemble=ens,
        dt_ms=first.dt_ms, fs_hz=first.fs_hz, states=cat("states"),
        state_names=first.state_names, aero=cat("aero"), aero_names=first.aero_names,
        final_state=cat("final_state"))
