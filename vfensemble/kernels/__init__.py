"""Every line of Taichi in vfensemble lives in this package.

`run_chunk` is the one entry point the rest of the package uses: numpy arrays in, numpy
arrays out. It launches the kernel in slices of bounded wall time (`SLICE_S`): Python only
sees Ctrl-C between two launches, so it then acts within about that time on any run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .backend import init, initialized, np_real
from .body_cover import (
    LANES,
    LANES_MAX_N,
    LOOPED_LANES,
    UNROLL_MAX_N,
    StateLayout,
    aero_names,
    build,
    build_looped,
    columns,
    constants,
    lanes_for,
    spread_for,
)

__all__ = ["LANES", "LANES_MAX_N", "UNROLL_MAX_N", "ChunkOutput", "StateLayout", "aero_names",
           "build", "build_looped", "columns", "constants", "init", "initialized", "run_chunk"]

SLICE_S = 0.5  # target wall time of one launch (s): no measurable loss (docs/performance.md)
FIRST_SLICE_STEPS = 16  # the first launch is short: it measures the speed
ESTIMATE_AFTER_S = 0.05  # a launch this long times the speed well enough for an estimate


@dataclass
class ChunkOutput:
    edges: np.ndarray  # (N, samples, 2n) observed edges, cm
    states: np.ndarray | None  # (N, samples, S) or None
    aero: np.ndarray | None  # (N, samples, 3n + 3) or None
    final_state: np.ndarray  # (N, S)
    diverged_step: np.ndarray  # (N,) int32, -1 if healthy


def _blocks(a: np.ndarray, W: int) -> np.ndarray:
    """(N, R) rows of members as (blocks, R, W) lanes, the last block padded with member
    N - 1 (the looped kernel's layout)."""
    pad = -a.shape[0] % W
    a = np.concatenate([a, np.repeat(a[-1:], pad, axis=0)]) if pad else a
    return np.ascontiguousarray(a.reshape(-1, W, a.shape[1]).transpose(0, 2, 1))


def _members(a: np.ndarray, N: int) -> np.ndarray:
    """The inverse of `_blocks`: (blocks, R, W) back to the first N member rows (N, R)."""
    return a.transpose(0, 2, 1).reshape(-1, a.shape[1])[:N]


def run_chunk(values: np.ndarray, n: int, body: str, aero: str, y0: np.ndarray,
              n_steps: int, decim: int, dt_ms: float, n_samples: int, bound_cm: float = 1.0,
              want_states: bool = False, want_aero: bool = False, shared: bool = False,
              lanes: int | None = None,
              on_estimate: Callable[[float], None] | None = None) -> ChunkOutput:
    """Integrate members `values` (N, P) from states `y0` (N, S) for n_steps RK4 steps.

    The result does not depend on how the run is sliced into launches. A member that
    diverges (diverged_step >= 0) has NaN outputs from the first sample at or after that
    step. `lanes` and `shared` select the kernel's form (see `build`; the bench measures
    the forms against each other). For
    n > UNROLL_MAX_N the looped kernel runs (`build_looped`: compile time independent of n).
    `on_estimate(seconds)` is called once, early, with the wall time the whole chunk is
    expected to take at the speed measured on a launch after the first (which compiles).
    """
    N = values.shape[0]
    S = StateLayout(n).size
    real = np_real()  # the kernels' float type (f64 unless the process chose f32)
    C = constants(values, n).astype(real)
    Y = np.array(y0, dtype=real, order="C", copy=True)
    looped = n > UNROLL_MAX_N
    rows = N  # output rows: the looped kernel's last block is padded to whole lanes
    if looped:  # its arrays are [block, row, lane]; lanes past N copy member N - 1
        W = LOOPED_LANES if lanes is None else max(1, int(lanes))
        kernel = build_looped(n, body, aero, shared, W)
        rows = -(-N // W) * W
        C, Y = (_blocks(a, W) for a in (C, Y))
        F = np.empty_like(Y)  # the state at which a member stopped
        status = np.full((rows // W, W), -1, dtype=np.int32)
        state: tuple[np.ndarray, ...] = (C, Y, F)
    else:
        W = lanes_for(n, lanes)
        kernel = build(n, body, aero, shared, W)
        status = np.full(N, -1, dtype=np.int32)
        state = (C, Y)
    # the parallel loop's items: blocks of W lanes (W = 0: one member per iteration)
    spread = spread_for(-(-N // W) if W else N)
    E = np.empty((rows, n_samples, 2 * n), dtype=real)
    X = np.empty((rows, n_samples, S), dtype=real) if want_states else np.empty((1, 1, 1), real)
    A = (np.empty((rows, n_samples, len(aero_names(n))), dtype=real) if want_aero
         else np.empty((1, 1, 1), real))
    step, todo = 0, FIRST_SLICE_STEPS
    while True:
        stop = min(n_steps, step + todo)
        t0 = time.perf_counter()
        kernel(*state, E, X, A, status, int(step), int(stop), int(stop == n_steps),
               int(decim), float(dt_ms), float(bound_cm), int(want_states), int(want_aero),
               spread)
        elapsed = time.perf_counter() - t0
        if stop >= n_steps:
            break
        # the first launch also compiles: estimate from the first later one long enough to time
        if on_estimate is not None and step > 0 and elapsed >= ESTIMATE_AFTER_S:
            on_estimate(elapsed * n_steps / (stop - step))
            on_estimate = None
        # next slice: SLICE_S at the speed just measured, growing at most 4x at a time
        todo = max(1, min(4 * (stop - step), int((stop - step) * SLICE_S / max(elapsed, 1e-6))))
        step = stop
    status = status.reshape(rows)[:N]
    if looped:
        Y = np.where((status >= 0)[:, None], _members(F, N), _members(Y, N))
    # the rest of the package works in float64 whatever the kernels ran in
    outs = [o[:N].astype(np.float64, copy=False) if o is not None else None
            for o in (E, X if want_states else None, A if want_aero else None)]
    Y = Y.astype(np.float64, copy=False)
    for i in np.flatnonzero(status >= 0):
        first = -(-int(status[i]) // decim)
        for o in outs:
            if o is not None:
                o[i, first:] = np.nan
    return ChunkOutput(outs[0], outs[1], outs[2], Y, status)
