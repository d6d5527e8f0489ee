"""The tour (docs/tour.md, `TOUR`) is true on any machine: every `$ vfensemble ...` command
it shows runs on the shipped data, exits as shown, and prints the kinds of line the tour
shows, with numbers within a stated tolerance; not one machine's last digits.

A tour block is a fenced code block whose first line starts with `$ `. Each command's shown
output must appear in what it prints, in order: consecutive lines stay consecutive, a line
`...` stands for any number of lines. What holds on any machine:

- the exit code: 2 for a refusal (a shown `error:` line), else 0;
- the kind of every line: its words, every number masked (`_numbers`);
- its numbers, where rounding alone separates machines (the kernels are deterministic;
  another CPU moves their last bits, Taichi facts in STYLE.md): within one unit of the last
  shown digit or 0.5 % (`_close`; 0.5 % also covers counts of chaotic members that such a
  bit moves from one regime to another); wall times (`2.2 s`, `229 members/s`) not at all;
- a region (`Region at level ...`), where floating point decides more than the last digit:
  its profile search runs so few tour iterations that the last bits in which CPUs differ
  change its pieces (an AVX-512 machine prints other pieces, their ends hundredths to
  tenths apart). Its lines are compared by kind (`REGION_LINES`), each factor's pieces as
  one group whatever their number, and by what must hold wherever it runs
  (`region_holds`): the region covers the twin's true (Q_lr, Q_ap) (its sidecar's), and
  the class the probabilities put first is the shown one.

Commands run in order in one temporary folder that sees the repository's `datasets/` and
`vfensemble/`; their outputs go under `recordings/` there, never into the repository.

`python tests/test_readme_tour.py --write` runs the tour and rewrites the tour's shown
lines from the real output (each shown line is replaced by the printed line it matches).
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# The page that holds the tour (the README links to it); read only through this name.
TOUR = ROOT / "docs" / "tour.md"
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
# Wall times and rates vary from run to run and machine to machine.
TIMING = re.compile(r"[-+]?\d+(?:\.\d+)?(?=\s?(?:s\b|members/s|frames/s))")


@dataclass
class Step:
    command: str
    shown: list[str]  # expected lines, "..." for a gap
    line_numbers: list[int]  # tour line of each shown line (0-based)


def tour_steps(text: str) -> list[Step]:
    """The `$ vfensemble ...` commands of the tour blocks with their shown lines."""
    steps: list[Step] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        if lines[i].strip() == "```" and i + 1 < len(lines) and lines[i + 1].startswith("$ "):
            i += 1
            while i < len(lines) and lines[i].strip() != "```":
                if lines[i].startswith("$ "):
                    steps.append(Step(lines[i][2:].strip(), [], []))
                else:
                    steps[-1].shown.append(lines[i])
                    steps[-1].line_numbers.append(i)
                i += 1
        i += 1
    return steps


# Shell steps a tour may show to set up a case (damage a file), run as they are.
SETUP = ("truncate", "cp", "rm")


def run_step(command: str, cwd: Path) -> tuple[int, list[str], str]:
    """Run one shown command (`vfensemble ...`, optionally `| head -N`, or a SETUP step) in
    `cwd`; the lines it prints are stdout then stderr (errors are shown in the tour too)."""
    head = None
    if "|" in command:
        command, pipe = (s.strip() for s in command.split("|", 1))
        m = re.fullmatch(r"head -(?:n\s*)?(\d+)", pipe)
        assert m, f"tour pipe not understood: {pipe!r}"
        head = int(m.group(1))
    argv = shlex.split(command, comments=True)
    if argv[0] in SETUP:
        proc = subprocess.run(argv, cwd=cwd, capture_output=True, text=True)
        return proc.returncode, proc.stdout.splitlines(), proc.stderr
    assert argv[0] == "vfensemble", f"tour command is not vfensemble: {command!r}"
    env = {**os.environ, "COLUMNS": "200"}
    proc = subprocess.run([sys.executable, "-m", "vfensemble", *argv[1:]], cwd=cwd,
                          capture_output=True, text=True, env=env, timeout=900)
    out = proc.stdout.splitlines()
    out = out[:head] if head is not None else out
    return proc.returncode, out + proc.stderr.splitlines(), proc.stderr


def expected_exit(step: Step) -> int:
    """A step whose shown output is an `error:` line is a refusal: exit 2; else 0."""
    return 2 if any(line.startswith("error:") for line in step.shown) else 0


def _numbers(line: str) -> tuple[str, list[str]]:
    line = TIMING.sub("<t>", line)
    return " ".join(NUMBER.sub("#", line).split()), NUMBER.findall(line)


def _close(shown: str, printed: str) -> bool:
    if shown == printed:
        return True
    try:
        a, b = float(shown), float(printed)
    except ValueError:
        return False
    digits = shown.split("e")[0].split("E")[0]
    decimals = len(digits.split(".", 1)[1]) if "." in digits else 0
    exp = int(re.split("[eE]", shown)[1]) if re.search("[eE]", shown) else 0
    unit = 10.0 ** (exp - decimals)
    return abs(a - b) <= 1.0 * unit + 1e-12 or abs(a - b) <= 5e-3 * abs(a)


def lines_match(shown: str, printed: str) -> bool:
    s_words, s_nums = _numbers(shown)
    p_words, p_nums = _numbers(printed)
    if s_words != p_words or len(s_nums) != len(p_nums):
        return False
    return all(_close(a, b) for a, b in zip(s_nums, p_nums, strict=True))


# A command that prints a region says so in a line matching REGION; the region's report lines,
# by kind (PIECE: one line per piece, of the factor in group 1).
REGION = re.compile(r"\b[Rr]egion at level ")
PIECE = re.compile(r"^\s*piece \((Q_lr|Q_ap)\): ")
REGION_LINES = tuple(re.compile(p) for p in (
    r"^\s*Q_lr \[[^]]*\], Q_ap \[[^]]*\]$",
    r"^\s*widened for the search: ",
    r"^\s*class probabilities over the region: ",
    r"^\s*WARNING: the best fit is worse than the stated noise allows ",
    r"^\s*point: Q_lr ",
    r"^\S+: region at level [\d.]+: ",
    r"^\s*(?:(?:healthy|nodule|paralysis|polyp) [\d.]+(?:, |$)){4}",
))


def region_kind(line: str) -> str | None:
    """Which line of a region's report `line` is (a piece: with its factor), else None."""
    if m := PIECE.match(line):
        return f"piece {m.group(1)}"
    return next((str(i) for i, pattern in enumerate(REGION_LINES) if pattern.match(line)), None)


def collapse_pieces(lines: list[str]) -> list[str]:
    """`lines` with each run of one factor's `piece` lines kept as its first line."""
    out: list[str] = []
    for line in lines:
        if not (PIECE.match(line) and out and region_kind(out[-1]) == region_kind(line)):
            out.append(line)
    return out


def _interval(line: str, axis: str) -> list[float] | None:
    m = re.search(rf"\b{axis} \[([-+\d.eE]+), ([-+\d.eE]+)\]", line)
    return [float(m.group(1)), float(m.group(2))] if m else None


def _first_class(line: str) -> str | None:
    m = re.search(r"(?:^|: )\s*(healthy|nodule|paralysis|polyp) [\d.]+", line)
    return m.group(1) if m else None


def region_holds(shown: list[str], printed: list[str], truth: dict | None) -> str | None:
    """What a printed region must show on any machine (module docstring), or the first
    thing it fails: its hull line (`Q_lr [a, b], Q_ap [c, d]`) covers `truth`'s Q_lr and
    Q_ap (a twin's sidecar; None: no truth known), and each probabilities line puts the
    shown line's first class first."""
    if truth is not None:
        hull = next((ln for ln in printed if _interval(ln, "Q_lr") and _interval(ln, "Q_ap")
                     and region_kind(ln) in ("0", "5")), None)
        if hull is None:
            return "no line with the region's Q_lr and Q_ap hull"
        for axis in ("Q_lr", "Q_ap"):
            lo, hi = _interval(hull, axis)
            if not lo <= truth[axis] <= hi:
                return f"{hull.strip()}: {axis} does not cover the truth {truth[axis]:g}"
    for kind in ("2", "6"):  # the class probabilities, in the tune's and classify's words
        want = [_first_class(ln) for ln in shown if region_kind(ln) == kind]
        got = [_first_class(ln) for ln in printed if region_kind(ln) == kind]
        if want and want[:1] != got[:1]:
            return f"class probabilities put {got[:1]} first, the tour shows {want[:1]}"
    return None


def truth_of(command: str) -> dict | None:
    """The true (Q_lr, Q_ap) of a tuned twin: its sidecar's, for a `vfensemble tune` of a
    waveform whose sidecar states them (the calibration twins); else None."""
    argv = shlex.split(command, comments=True)
    if argv[:2] != ["vfensemble", "tune"]:
        return None
    side = ROOT / Path(argv[2]).with_suffix(".json")
    meta = json.loads(side.read_text()) if side.exists() else {}
    return {k: float(meta[k]) for k in ("Q_lr", "Q_ap")} if {"Q_lr", "Q_ap"} <= set(meta) \
        else None


def region_lines_match(shown: str, printed: str) -> bool:
    """`lines_match`, except that a region's lines match by kind."""
    kind = region_kind(shown)
    return kind == region_kind(printed) if kind else lines_match(shown, printed)


def same_words(shown: str, printed: str) -> bool:
    return _numbers(shown)[0] == _numbers(printed)[0]


def match(shown: list[str], printed: list[str], same=lines_match) -> list[int] | str:
    """Index into `printed` of each shown line (-1 for `...`), or the first line that fails."""
    found: list[int] = []
    pos, gap = 0, True  # the first shown line may stand anywhere
    for line in shown:
        if line.strip() == "...":
            found.append(-1)
            gap = True
            continue
        candidates = range(pos, len(printed)) if gap else range(pos, min(pos + 1, len(printed)))
        hit = next((j for j in candidates if same(line, printed[j])), None)
        if hit is None:
            return line
        found.append(hit)
        pos, gap = hit + 1, False
    return found


def _link_repository(cwd: Path) -> None:
    """The tour's relative paths (`datasets/bagls/...`, `vfensemble/data/...`) as in a clone."""
    for name in ("datasets", "vfensemble"):
        (cwd / name).symlink_to(ROOT / name)


@pytest.fixture(scope="module")
def tour(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("tour")
    _link_repository(cwd)
    return [run_step(step.command, cwd) for step in tour_steps(TOUR.read_text())]


STEPS = tour_steps(TOUR.read_text())


def test_the_readme_has_a_tour():
    commands = [st.command.split()[1] for st in STEPS if st.command.startswith("vfensemble")]
    for name in ("simulate", "analyze", "extract", "tune", "asymmetry", "classify", "map",
                 "inspect"):
        assert name in commands, f"the tour shows no `vfensemble {name}`"
    assert all("--out" not in s.command or "--out recordings/" in s.command for s in STEPS), \
        "tour outputs belong under recordings/"
    assert all(s.command.split()[0] in ("vfensemble", *SETUP) for s in STEPS)


def test_region_lines_match_by_kind_and_other_lines_by_number():
    shown = ["x: region at level 0.95: Q_lr [1.149, 1.346], Q_ap [1.064, 1.308] (10 pieces)",
             "  piece (Q_lr): Q_lr [1.149, 1.171]", "  piece (Q_lr): Q_lr [1.273, 1.346]",
             "  piece (Q_ap): Q_ap [1.064, 1.101]",
             "  paralysis 0.777, healthy 0.137, nodule 0.050, polyp 0.036",
             "  best fit Q_lr 1.304, Q_ap 1.078"]
    other_cpu = ["x: region at level 0.95: Q_lr [1.209, 1.355], Q_ap [1.060, 1.525] (7 pieces)",
                 "  piece (Q_lr): Q_lr [1.280, 1.355]", "  piece (Q_ap): Q_ap [1.060, 1.202]",
                 "  piece (Q_ap): Q_ap [1.521, 1.525]",
                 "  paralysis 0.706, healthy 0.136, polyp 0.087, nodule 0.071",
                 "  best fit Q_lr 1.304, Q_ap 1.078"]
    assert match(collapse_pieces(shown), collapse_pieces(other_cpu), region_lines_match) \
        == [0, 1, 2, 3, 4]
    moved = other_cpu[:-1] + ["  best fit Q_lr 1.404, Q_ap 1.078"]
    assert isinstance(match(collapse_pieces(shown), collapse_pieces(moved),
                            region_lines_match), str)
    no_ap_piece = [line for line in other_cpu if "piece (Q_ap)" not in line]
    assert isinstance(match(collapse_pieces(shown), collapse_pieces(no_ap_piece),
                            region_lines_match), str)
    # What must hold on any machine: both machines' regions cover the twin's truth
    # (C_paralysis_1: Q_lr 1.320, Q_ap 1.078) and put paralysis first.
    truth = {"Q_lr": 1.320, "Q_ap": 1.078}
    assert region_holds(shown, shown, truth) is None
    assert region_holds(shown, other_cpu, truth) is None
    missed = [other_cpu[0].replace("Q_ap [1.060,", "Q_ap [1.100,")] + other_cpu[1:]
    assert "does not cover the truth 1.078" in region_holds(shown, missed, truth)
    healthy_first = other_cpu[:4] + ["  healthy 0.706, paralysis 0.136, polyp 0.087, "
                                     "nodule 0.071"] + other_cpu[5:]
    assert "first" in region_holds(shown, healthy_first, truth)


def test_a_tuned_twin_has_its_truth_and_other_commands_none():
    tune = next(s.command for s in STEPS if REGION.search("\n".join(s.shown))
                and s.command.startswith("vfensemble tune"))
    assert truth_of(tune) == {"Q_lr": pytest.approx(1.320, abs=1e-3),
                              "Q_ap": pytest.approx(1.078, abs=1e-3)}
    assert truth_of("vfensemble classify --tuned recordings/c-region") is None


@pytest.mark.parametrize("index", range(len(STEPS)), ids=[s.command for s in STEPS])
def test_tour_command_prints_what_the_readme_shows(tour, index):
    step = STEPS[index]
    code, printed, stderr = tour[index]
    assert code == expected_exit(step), f"{step.command}: exit {code}\n{stderr}"
    region = any(REGION.search(line) for line in printed)
    if region:
        got = match(collapse_pieces(step.shown), collapse_pieces(printed), region_lines_match)
    else:
        got = match(step.shown, printed)
    assert not isinstance(got, str), (
        f"tour line not printed by `{step.command}`:\n  {got}\nprinted:\n"
        + "\n".join(printed))
    if region:
        why = region_holds(step.shown, printed, truth_of(step.command))
        assert why is None, f"`{step.command}`: {why}\nprinted:\n" + "\n".join(printed)


def write_readme() -> None:
    """Rewrite the tour's shown lines from a real run of the tour: each shown line by the
    printed line with the same words; a block whose lines no longer match (lines added or
    removed) and that shows no `...` is replaced by the whole printed output."""
    import tempfile

    text = TOUR.read_text()
    lines = text.splitlines()
    edits: list[tuple[int, int, list[str]]] = []  # (first, last + 1, new lines)
    with tempfile.TemporaryDirectory() as tmp:
        cwd = Path(tmp)
        _link_repository(cwd)
        for step in tour_steps(text):
            code, printed, stderr = run_step(step.command, cwd)
            if code != expected_exit(step):
                sys.exit(f"{step.command}: exit {code}\n{stderr}")
            got = match(step.shown, printed, same=same_words)
            if not isinstance(got, str):
                edits += [(at, at + 1, [printed[j]])
                          for at, j in zip(step.line_numbers, got, strict=True) if j >= 0]
            elif "..." not in step.shown and step.line_numbers:
                edits.append((step.line_numbers[0], step.line_numbers[-1] + 1, printed))
            else:
                print(f"{step.command}: no printed line matches {got!r}; edit the tour by "
                      "hand. Printed:\n" + "\n".join(printed), file=sys.stderr)
    for first, end, new in sorted(edits, reverse=True):
        lines[first:end] = new
    TOUR.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    if sys.argv[1:] == ["--write"]:
        write_readme()
    else:
        sys.exit("usage: python tests/test_readme_tour.py --write")
