"""The Steinecke & Herzel (1995) two-mass preset as their equations are written (the
regime map is benchmarks/steinecke_herzel.py, its table in docs/readings.md).

What those equations give here: 1:1 locking near Q = 1 at every pressure of the map, lost only
in narrow islands below Q = 0.45 (period 2 at Q 0.38-0.44 for Ps 0.008-0.012), and not
between Q 0.5 and 0.6, where a secondary source places the loss; in the locked state the
common frequency follows the detuned fold."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
import steinecke_herzel as sh  # noqa: E402

QS = (0.40, 0.42, 0.56, 0.9, 1.0)
PSS = (0.010,)


@pytest.fixture(scope="module")
def paper_map():
    return sh.regime_map("two-mass", qs=np.array(QS), pss=PSS)


def test_locked_one_to_one_near_q1(paper_map):
    ok = sh.locked_1to1(paper_map)[0]
    assert ok[QS.index(0.9)] and ok[QS.index(1.0)] and ok[QS.index(0.56)]


def test_one_to_one_is_lost_below_q_045_as_a_period_two_orbit(paper_map):
    regimes = paper_map["regime"][0]
    assert regimes[QS.index(0.40)] == "subharmonic"
    assert regimes[QS.index(0.42)] == "subharmonic"


def test_the_common_frequency_follows_the_detuned_fold(paper_map):
    f = np.array(paper_map["f_left_hz"][0])
    # Q 0.56 against Q 1: the locked pair runs near 0.56 of the symmetric pair's frequency.
    assert 0.5 < f[QS.index(0.56)] / f[QS.index(1.0)] < 0.65
