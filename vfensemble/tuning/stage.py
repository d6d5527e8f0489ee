"""The outcome of one tuning stage (start, coarse, fine, global), as every stage returns it."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..model.params import ParameterSet
from .objective import Objective


@dataclass
class StageResult:
    """A stage's best set, that set's error variables on the stage's lengths (`row`),
    members evaluated and wall time, whether the tolerances are met, what the automation
    decided (`actions`, prose for the report) and structured `records` of its parts (for
    programs and tests: e.g. one dict per CMA-ES run)."""

    name: str
    best: ParameterSet
    row: dict
    members: int
    wall_s: float
    reached: bool
    actions: list[str] = field(default_factory=list)
    objective: Objective | None = None
    records: list[dict] = field(default_factory=list)
    # Other local optima the stage ended in (the losing starts of a portfolio): seeds of
    # the region's profiles, each possibly another basin.
    alternatives: list[ParameterSet] = field(default_factory=list)
