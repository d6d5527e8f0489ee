"""The CLI speaks one language: flags render as flags, choices list
their values, defaults are values, every --out states the one default rule."""

from __future__ import annotations

import re

import pytest
from typer.testing import CliRunner

from vfensemble.cli import app
from vfensemble.run.simulate import DEFAULT_DT_MS

COMMANDS = ("simulate", "analyze", "tune", "extract", "classify", "asymmetry", "map", "sweep",
            "bench", "review", "inspect")
OUT_COMMANDS = ("simulate", "analyze", "tune", "extract", "map", "sweep")


def help_text(command: str) -> str:
    res = CliRunner().invoke(app, [command, "--help"], env={"COLUMNS": "250"})
    assert res.exit_code == 0, res.output
    return res.stdout


def option_row(text: str, option: str) -> str:
    rows = [ln for ln in text.splitlines() if re.search(rf"│ {re.escape(option)}\s", ln)]
    assert len(rows) == 1, (option, text)
    return rows[0]


def test_simulate_help_renders_flags_choices_and_defaults():
    text = help_text("simulate")
    # A flag is a flag: no type column (`--states <bool>` was Typer 0.29's rendering).
    for flag in ("--states", "--as-printed", "--help"):
        row = option_row(text, flag)
        assert not re.search(r"<bool>|BOOLEAN|\bbool\b", row), row
        assert re.search(rf"{flag}\s{{2,}}\S", row)
    assert "[k|3k]" in option_row(text, "--collision")
    assert "[nominal|printed]" in option_row(text, "--body-damping")
    assert f"[default: {DEFAULT_DT_MS:g}" in option_row(text, "--dt")
    assert "(ms)" in option_row(text, "--duration") and "(Hz)" in option_row(text, "--fs")
    assert "[default: recordings/simulate-<" in option_row(text, "--out")


@pytest.mark.parametrize("command", COMMANDS)
def test_no_help_shows_a_code_name_or_a_bool_type(command):
    text = help_text(command)
    assert "DEFAULT_" not in text and "<bool>" not in text and "BOOLEAN" not in text
    assert "--px-cm" not in text  # tune's old name is a hidden alias


@pytest.mark.parametrize("command", OUT_COMMANDS)
def test_every_out_states_the_default_rule(command):
    assert f"[default: recordings/{command}-<" in option_row(help_text(command), "--out")
