"""The one-mass model of Flanagan & Landgraf (1968) against its onset condition
(vfensemble/model/one_mass.py)."""

from __future__ import annotations

import numpy as np
import pytest

from vfensemble.errors import ParameterError
from vfensemble.model.one_mass import OneMass, onset_damping, simulate_one_mass


def _growth(p: OneMass, duration_ms: float = 400.0) -> float:
    """Peak-to-peak of the last third over the middle third of the run."""
    x = simulate_one_mass(p, duration_ms=duration_ms, fs_hz=4000.0).x_cm
    n = len(x)
    return np.ptp(x[2 * n // 3:]) / np.ptp(x[n // 3:2 * n // 3])


def _at(p: OneMass, r: float) -> OneMass:
    return p.replace(zeta=r / (2.0 * np.sqrt(p.m * p.k)))


def test_onset_condition_separates_growth_from_decay():
    p = OneMass()
    r_on = onset_damping(p)
    assert 0.015 < r_on < 0.03  # g/ms, the order of the fold's own damping
    assert _growth(_at(p, 0.9 * r_on)) > 1.0  # below the threshold the rest state is unstable
    assert _growth(_at(p, 1.1 * r_on)) < 1.0  # above it a start decays


def test_without_the_tract_nothing_drives_the_mass():
    p = OneMass(tract_length_cm=0.0)
    assert onset_damping(p) == 0.0
    x = simulate_one_mass(p, duration_ms=200.0, fs_hz=4000.0).x_cm
    assert np.ptp(x[-200:]) < 0.02 * np.ptp(x[:200])  # the damped oscillator alone


def test_default_values_reach_a_limit_cycle_with_closure():
    res = simulate_one_mass(OneMass(), duration_ms=600.0, fs_hz=4000.0)
    tail = res.x_cm[-1200:]
    assert 0.01 < np.ptp(tail) < 0.2  # cm: bounded by the collisions
    assert 0.0 < np.mean(res.area_cm2[-1200:] == 0.0) < 0.5  # the glottis closes each cycle


@pytest.mark.parametrize("field,value", [("m", -1.0), ("Ps", float("nan")), ("k", 0.0)])
def test_bad_values_are_refused(field, value):
    with pytest.raises(ParameterError, match=field):
        OneMass(**{field: value})
