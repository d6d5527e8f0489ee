"""The README is an entry point that works: its five-command quickstart and its Python example
run as shown on the shipped data, its test command is the one CI runs, and it stays short.

A README block is found by the HTML comment on the line before its fence
(`<!-- quickstart-cli -->`, `<!-- quickstart-python -->`). Both run in one temporary folder
that sees the repository's `datasets/` and `vfensemble/` as a clone does; their outputs go
under `recordings/` there.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
MAX_LINES = 250


def block(marker: str, text: str | None = None) -> list[str]:
    """The lines of the fenced block right after `<!-- marker -->`."""
    lines = (README.read_text() if text is None else text).splitlines()
    for i, line in enumerate(lines):
        if line.strip() == f"<!-- {marker} -->":
            assert lines[i + 1].startswith("```"), f"README: no code fence after {marker}"
            end = next(j for j in range(i + 2, len(lines)) if lines[j].startswith("```"))
            return lines[i + 2:end]
    raise AssertionError(f"README has no block marked <!-- {marker} -->")


def _folder(tmp_path: Path) -> Path:
    for name in ("datasets", "vfensemble"):
        (tmp_path / name).symlink_to(ROOT / name)
    return tmp_path


def test_block_finds_the_fenced_lines_after_its_marker():
    text = "x\n<!-- demo -->\n```sh\na b\nc\n```\n<!-- other -->\n```\nd\n```\n"
    assert block("demo", text) == ["a b", "c"]
    assert block("other", text) == ["d"]
    with pytest.raises(AssertionError, match="no block marked"):
        block("missing", text)


def test_readme_is_short():
    n = len(README.read_text().splitlines())
    assert n <= MAX_LINES, f"README.md has {n} lines (at most {MAX_LINES}): move detail to docs/"


def test_readme_test_command_is_what_ci_runs():
    """The README's "test suite" command is, verbatim, the command line of .ci/run."""
    readme = README.read_text().splitlines()
    i = readme.index("# the test suite (what CI runs, .ci/run)")
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert readme[i + 1] in ci


def test_readme_links_point_at_files_that_exist():
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README.read_text()):
        if "://" not in target:
            assert (ROOT / target).exists(), f"README links to a missing file: {target}"


def test_cli_quickstart_runs(tmp_path):
    cwd = _folder(tmp_path)
    commands = block("quickstart-cli")
    assert len(commands) == 5, commands
    env = {**os.environ, "COLUMNS": "200"}
    for command in commands:
        argv = shlex.split(command)
        assert argv[0] == "vfensemble", command
        proc = subprocess.run([sys.executable, "-m", "vfensemble", *argv[1:]], cwd=cwd,
                              capture_output=True, text=True, env=env, timeout=600)
        assert proc.returncode == 0, f"{command}\n{proc.stdout}\n{proc.stderr}"
        assert "error" not in proc.stderr, f"{command}\n{proc.stderr}"
    # What the steps say they write is there, and the last step read what the tune wrote.
    for path in ("recordings/h1/signals.csv", "recordings/h1/features.json",
                 "recordings/clip0/waveforms.csv", "recordings/h1-tuned/params.toml",
                 "recordings/h1-tuned/tuning.rrd"):
        assert (cwd / path).is_file(), path
    assert "healthy" in proc.stdout, proc.stdout


def test_python_example_runs(tmp_path):
    cwd = _folder(tmp_path)
    code = "\n".join(block("quickstart-python"))
    proc = subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, f"{proc.stdout}\n{proc.stderr}"
    out = proc.stdout.splitlines()
    # The lines the README says it prints.
    assert out[0] == "(2, 560, 6)"
    # f0 to 0.5 Hz: another CPU's last bits move a rounded decimal, not the frequency.
    for line, name, f0_hz in zip(out[1:3], ("H1", "H1, Q_R 0.8"), (163.9, 135.9), strict=True):
        m = re.fullmatch(rf"{re.escape(name)} periodic (\S+) Hz", line)
        assert m and abs(float(m.group(1)) - f0_hz) < 0.5, line
    assert "'healthy' 'paralysis'" in out[3]
