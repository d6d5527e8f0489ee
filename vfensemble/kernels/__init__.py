"""Every line of Taichi in vfensemble lives in this package.

`run_chunk` is the one entry point the rest of the package uses: numpy arrays in, numpy
arrays out, one kernel launch per call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .backend import init, initialized
from .body_cover import StateLayout, aero_names, build, constants

__all__ = ["ChunkOutput", "StateLayout", "aero_names", "build", "init", "initialized",
           "run_chunk"]


@dataclass
class ChunkOutput:
    edges: np.ndarray  # (N, samples, 2n) observed edges, cm
    states: np.ndarray | None  # (N, samples, S) or None
    aero: np.ndarray | None  # (N, samples, 3n + 3) or None
    final_state: np.ndarray  # (N, S)
    diverged_step: np.ndarray  # (N,) int32, -1 if healthy


def run_chunk(values: np.ndarray, n: int, body: str, aero: str, y0: np.ndarray,
              n_steps: int, decim: int, dt_ms: float, n_samples: int, bound_cm: float = 1.0,
              want_states: bool = False, want_aero: bool = False) -> ChunkOutput:
    """Integrate members `values` (N, P) from states `y0` (N, S) in one kernel launch."""
    kernel = build(n, body, aero)
    N = values.shape[0]
    S = StateLayout(n).size
    C = np.ascontiguousarray(constants(values, n))
    Y = np.array(y0, dtype=np.float64, order="C", copy=True)
    E = np.empty((N, n_samples, 2 * n))
    X = np.empty((N, n_samples, S)) if want_states else np.empty((1, 1, 1))
    A = np.empty((N, n_samples, len(aero_names(n)))) if want_aero else np.empty((1, 1, 1))
    status = np.empty(N, dtype=np.int32)
    kernel(C, Y, E, X, A, status, int(n_steps), int(decim), float(dt_ms), float(bound_cm),
           int(want_states), int(want_aero))
    return ChunkOutput(E, X if want_states else None, A if want_aero else None, Y, status)
