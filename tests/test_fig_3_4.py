"""Thesis Fig. 3.4 under the reading docs/readings.md adopts (the reading study
is benchmarks/fig_3_4.py, its table there): aero per segment, ζ2 = 0.2, the damping
switch of eqs. 4.2-4.4 (ζ_open 0.4, ζ_closed 0.8), positions plotted from the glottal axis
(covers at x + d, the body at x_B + 0.3 cm)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
import fig_3_4 as fig  # noqa: E402

ADOPTED = fig.Reading("segment", 0.2, 0.8, "absolute")


@pytest.fixture(scope="module")
def adopted():
    return fig.trace_ranges(ADOPTED.params(), ADOPTED.positions)


def test_adopted_reading_reproduces_the_figures_ranges_within_20_percent(adopted):
    ranges, _ = adopted
    for panel, target in fig.FIGURE_CM.items():
        assert fig.range_error(ranges[panel], target) <= 0.20, (panel, ranges[panel], target)
    # The body's swing, the part of its trace the plotting offset does not set: 0.035 cm.
    swing = ranges["body"][1] - ranges["body"][0]
    assert swing == pytest.approx(0.035, rel=0.2)


def test_adopted_reading_sustains_and_its_lower_masses_lead(adopted):
    _, lags = adopted
    assert all(lag > 0 for lag in lags)  # each upper mass repeats its lower mass later
    assert fig.regime_of(ADOPTED.params()) == "periodic"


def test_displacements_alone_miss_the_figure():
    # Plotted as displacements from rest, the same run misses the figure's ranges by more
    # than a quarter of a panel: the figure shows positions from the glottal axis.
    ranges, _ = fig.trace_ranges(ADOPTED.params(), "displacement")
    worst = max(fig.range_error(ranges[s], fig.FIGURE_CM[s]) for s in fig.SEGMENTS)
    assert worst > 0.25
    assert fig.range_error(ranges["body"], fig.FIGURE_CM["body"]) > 5
