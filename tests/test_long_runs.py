"""A run whose cost is absurd but valid says how long it will take when it starts."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

import vfensemble.kernels as kernels
from vfensemble import progress
from vfensemble.cli import app
from vfensemble.model.ensemble import Ensemble
from vfensemble.model.params import nominal
from vfensemble.run.simulate import initial_state


def test_the_estimate_comes_once_from_a_launch_after_the_compiling_one(monkeypatch):
    monkeypatch.setattr(kernels, "ESTIMATE_AFTER_S", 0.0)
    monkeypatch.setattr(kernels, "FIRST_SLICE_STEPS", 4)
    ens = Ensemble.from_sets([nominal()] * 3)
    got = []
    kernels.run_chunk(ens.values, 3, "moving", "global", initial_state(ens), 400, 10, 0.01,
                      41, on_estimate=got.append)
    assert len(got) == 1 and np.isfinite(got[0]) and got[0] > 0


@pytest.mark.parametrize("seconds,text", [(30, None), (90, "90 s"), (4000, "67 min"),
                                          (2e5, "2.3 days")])
def test_long_run_warning_names_the_expected_time(capsys, seconds, text):
    progress.warn_long_run(seconds, "integrating 1 member(s)")
    err = capsys.readouterr().err
    if text is None:
        assert err == ""
    else:
        assert err == (f"warning: integrating 1 member(s) will take about {text} at the speed "
                       f"just measured (Ctrl-C stops it)\n")


def test_simulate_warns_before_a_long_run(tmp_path, monkeypatch):
    monkeypatch.setattr(progress, "LONG_RUN_S", 0.0)  # every run counts as long here
    monkeypatch.setattr(kernels, "ESTIMATE_AFTER_S", 0.0)
    result = CliRunner().invoke(app, ["simulate", "--duration", "5", "--out",
                                      str(tmp_path / "out")], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    lines = [ln for ln in result.stderr.splitlines() if ln.startswith("warning:")]
    assert len(lines) == 1
    assert ("integrating 1 member(s) over 450 RK4 steps each (5 ms at dt 0.01 ms) will take "
            "about") in lines[0]
