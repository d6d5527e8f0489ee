"""Chunking under the memory budget, step planning, initial conditions."""

from __future__ import annotations

import numpy as np
import pytest

from vfensemble.errors import ParameterError
from vfensemble.model.params import nominal
from vfensemble.run.simulate import chunk_size, iter_chunks, simulate, step_plan


def test_chunks_respect_the_budget():
    sets = [nominal()] * 25
    per = chunk_size(3, 20, False, False, budget_mb=0.01)
    assert 1 <= per < 25
    sizes = [s.stop - s.start for s, _ in iter_chunks(sets, duration_ms=10.0, dt_ms=0.01,
                                                       budget_mb=0.01)]
    assert sum(sizes) == 25 and max(sizes) <= per and len(sizes) > 1


def test_simulate_refuses_an_output_over_budget():
    with pytest.raises(ParameterError, match="over the .* budget; reduce per chunk"):
        simulate([nominal()] * 10, duration_ms=100.0, budget_mb=0.01)


def test_step_plan_decimates_to_the_camera_rate():
    assert step_plan(280.0, 0.005, 2000.0) == (560, 100, 55900)
    assert step_plan(10.0, 0.01, 4000.0) == (40, 25, 975)
    with pytest.raises(ParameterError, match="fs_hz"):
        step_plan(10.0, 0.01, 0.0)
    with pytest.raises(ParameterError, match=r"dt_ms = 1e-07 is 2795000000 RK4 steps, over"):
        step_plan(280.0, 1e-7, 2000.0)


def test_configurable_initial_conditions():
    a = simulate([nominal()], duration_ms=5.0, dt_ms=0.01, x0_cover_cm=0.05, states=True)
    assert np.allclose(a.states[0, 0, :6], 0.05) and a.states[0, 0, 6] == 0.0
    with pytest.raises(ParameterError, match="y0: expected shape"):
        simulate([nominal()], duration_ms=5.0, y0=np.zeros((1, 3)))
