"""The layering of the package, read from its source with `ast`: every module imports, the
import graph of vfensemble has no cycle (imports inside functions included, so none hides
one), formats do not analyse, and each outside library stays in its room."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import vfensemble

PACKAGE = Path(vfensemble.__file__).parent


def module_names(root: Path = PACKAGE, name: str = "vfensemble") -> dict[str, Path]:
    """Dotted name -> file of every module under `root` (a package is its __init__)."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = [name, *path.relative_to(root).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _type_checking(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def imports(module: str, path: Path, known: set[str]) -> tuple[set[str], set[str]]:
    """(the package's modules that `module` imports, anywhere in it but under `if
    TYPE_CHECKING`, the outside top-level packages it imports)."""
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    inside, outside = set(), set()
    tree = ast.parse(path.read_text())
    skip = {id(n) for t in ast.walk(tree) if _type_checking(t) for n in ast.walk(t)}
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = [target] + [f"{target}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for n in names:
            if n in known:
                inside.add(n)
            elif not n.startswith("vfensemble") and n == names[0]:
                outside.add(n.split(".")[0])
    inside.discard(module)
    return inside, outside


def graph(root: Path = PACKAGE, name: str = "vfensemble"
          ) -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    mods = module_names(root, name)
    both = {m: imports(m, p, set(mods)) for m, p in mods.items()}
    return {m: v[0] for m, v in both.items()}, {m: v[1] for m, v in both.items()}


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def reachable(edges: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for w in edges[todo.pop()] - seen:
            seen.add(w)
            todo.append(w)
    return seen


EDGES, OUTSIDE = graph()


@pytest.mark.parametrize("module", sorted(m for m in EDGES if not m.endswith("__main__")))
def test_every_module_imports(module):
    importlib.import_module(module)


def test_the_import_graph_has_no_cycle():
    assert len(EDGES) > 80 and EDGES["vfensemble.model.ensemble"] >= {"vfensemble.model.params"}
    assert cycles(EDGES) == []


def test_the_cycle_check_sees_a_cycle_hidden_in_a_function(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .b import g\n")
    (pkg / "b.py").write_text("def g():\n    from . import a\n")
    (pkg / "c.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                              "    from .a import g\n")
    edges, _ = graph(pkg, "pkg")
    assert cycles(edges) == [["pkg.a", "pkg.b"]]
    assert edges["pkg.c"] == set()


def test_formats_do_not_analyse():
    """Reading a waveform validates the file; counting its cycles is the caller's
    (`analysis.f0.require_cycles`)."""
    assert not {m for m in reachable(EDGES, "vfensemble.waveform")
                if m.startswith("vfensemble.analysis")}


@pytest.mark.parametrize("library, room", [("taichi", "vfensemble.kernels"),
                                           ("rerun", "vfensemble.recording"),
                                           ("typer", "vfensemble.cli")])
def test_each_outside_library_stays_in_its_room(library, room):
    users = {m for m, libs in OUTSIDE.items() if library in libs}
    assert users and all(m.startswith(room) for m in users), sorted(users)


def test_only_the_cli_and_the_recording_room_import_recordings():
    users = {m for m, deps in EDGES.items()
             if any(d.startswith("vfensemble.recording") for d in deps)}
    assert users and all(m.startswith(("vfensemble.cli", "vfensemble.recording"))
                         for m in users), sorted(users)
