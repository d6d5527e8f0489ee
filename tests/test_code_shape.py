"""The shape of the code (house rules): the tuning room in small pieces, each function at
most about 100 lines and 8 parameters, read from the source with `ast`."""

from __future__ import annotations

import ast
from pathlib import Path

import vfensemble

PACKAGE = Path(vfensemble.__file__).parent
MAX_LINES = 100
MAX_PARAMETERS = 8


def functions(folder: Path):
    """(where, lines, parameters) of every function and method under `folder` (self and
    cls not counted; *args and **kwargs count one each)."""
    for path in sorted(folder.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                a = node.args
                names = [p.arg for p in a.posonlyargs + a.args + a.kwonlyargs]
                names += [p.arg for p in (a.vararg, a.kwarg) if p is not None]
                names = [n for n in names if n not in ("self", "cls")]
                where = f"{path.relative_to(folder)}:{node.lineno} {node.name}"
                yield where, node.end_lineno - node.lineno + 1, len(names)


def test_no_tuning_function_is_long_or_takes_many_parameters():
    found = list(functions(PACKAGE / "tuning"))
    assert len(found) > 100  # the walk sees the room
    long = [(w, n) for w, n, _ in found if n > MAX_LINES]
    wide = [(w, p) for w, _, p in found if p > MAX_PARAMETERS]
    assert not long, f"functions over {MAX_LINES} lines: {long}"
    assert not wide, f"functions over {MAX_PARAMETERS} parameters: {wide}"


def test_the_shape_check_sees_a_long_wide_function(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_LINES + 1))
    (tmp_path / "m.py").write_text(f"def f(a, b, c, d, e, f, g, h, *i, **j):\n{body}\n")
    (w, lines, params), = functions(tmp_path)
    assert lines == MAX_LINES + 2 and params == 10
