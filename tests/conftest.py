"""Shared fixtures: one Taichi initialisation per test session (STYLE.md), seeded RNG."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")
os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")


@pytest.fixture(scope="session", autouse=True)
def taichi_cpu():
    from vfensemble.kernels import init

    return init("cpu")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20121214)
