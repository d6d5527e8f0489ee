"""The temperature rule of tools/train_posterior.py (docs/posterior.md, sections 3 and 5):
the T that minimizes the largest |coverage - level| at 50/80/95 % on validation members,
on a grid that reaches below 1, where a pool of networks is wider than the truth."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from vfensemble.posterior.estimator import Mixture

TOOL = Path(__file__).resolve().parent.parent / "tools" / "train_posterior.py"


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("train_posterior", TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # torch is imported by main() only
    return mod


def mixtures(spread: float, rows: int = 400, sd: float = 0.15, seed: int = 3):
    """One Gaussian per row in t whose spread is `spread` x the truth's, and the truths."""
    rng = np.random.default_rng(seed)
    eps = 0.005
    mean = rng.normal(-1.0, 0.3, (rows, 1, 2))
    t = mean[:, 0] + sd * rng.standard_normal((rows, 2))
    chol = np.broadcast_to(spread * sd * np.eye(2), (rows, 1, 2, 2)).copy()
    return Mixture(np.ones((rows, 1)), mean, chol, eps), np.exp(t) + 1.0 - eps


def test_grid_reaches_below_one(tool):
    assert min(tool.TEMPERATURES) < 1.0 < max(tool.TEMPERATURES)
    assert list(tool.TEMPERATURES) == sorted(set(tool.TEMPERATURES))


@pytest.mark.parametrize("spread", [0.9, 1.0, 1.15])
def test_temperature_undoes_a_wrong_spread(tool, spread):
    """A mixture `spread` x as wide as the truth is brought back by T close to 1/spread:
    below 1 for an over-dispersed one (a pool), above 1 for an over-confident one."""
    mix, q = mixtures(spread)
    best, table = tool.choose_temperature(mix, q)
    assert abs(best * spread - 1.0) <= 0.06
    cov = table[f"{best:g}"]
    assert all(abs(c - lv) < 0.05 for c, lv in zip(cov, tool.LEVELS, strict=True))
