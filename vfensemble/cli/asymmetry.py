"""`vfensemble asymmetry`: Q factors of the asymmetry plane (docs/model.md §5)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from ._app import app, echo, fail, guarded

COLUMNS = ("Qm_lr", "Qk_lr", "Q_lr", "Qm_ap", "Qk_ap", "Q_ap")


@app.command()
def asymmetry(
    files: Annotated[list[Path] | None, typer.Argument(
        metavar="[FILE.toml]...",
        help="Parameter files (any n; a tune result's params.toml).")] = None,
    subjects: Annotated[bool, typer.Option(
        "--subjects", help="The 14 Wei (2012) subjects (the default without files).")]
        = False,
    as_printed: Annotated[bool, typer.Option(
        "--as-printed", help="Subjects without the errata layer (P2 m_R_3 = 1.888, "
        "N2 d_R_up_1 = 0.419).")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="A JSON list on stdout.")] = False,
) -> None:
    """Asymmetry factors Qm/Qk left/right and anterior/posterior (thesis eqs. 5.11-5.14)."""
    with guarded():
        if files and subjects:
            raise fail("give either --subjects or FILE.toml arguments, not both")
        rows = file_rows(files) if files else subject_rows(errata=not as_printed)
        echo(json.dumps(rows, indent=2) if as_json else format_rows(rows))


def subject_rows(errata: bool = True) -> list[dict]:
    """One row per Wei subject (vectorized over the subjects.csv ensemble)."""
    from ..model.ensemble import Ensemble
    from ..model.params import read_subjects
    from ..plane.asymmetry import asymmetry_factors

    df = read_subjects(errata=errata)
    q = asymmetry_factors(Ensemble.from_factors(df))
    return [{"subject": str(s), "group": str(g), **{c: float(q[c][i]) for c in COLUMNS}}
            for i, (s, g) in enumerate(zip(df.index, df["group"], strict=True))]


def file_rows(files: list[Path]) -> list[dict]:
    """One row per TOML file; every file is read (and validated) before any output."""
    from ..model.params import load_toml
    from ..plane.asymmetry import asymmetry_factors

    rows = []
    for path in files:
        q = asymmetry_factors(load_toml(path))
        rows.append({"file": path.name, **{c: float(q[c]) for c in COLUMNS}})
    return rows


def format_rows(rows: list[dict]) -> str:
    key = "subject" if "subject" in rows[0] else "file"
    width = max(len(key), *(len(r[key]) for r in rows))
    extra = "group" in rows[0]
    head = f"{key:<{width}}" + (f"  {'group':<9}" if extra else "")
    lines = [head + "".join(f" {c:>7}" for c in COLUMNS)]
    for r in rows:
        line = f"{r[key]:<{width}}" + (f"  {r['group']:<9}" if extra else "")
        lines.append(line + "".join(f" {r[c]:7.4f}" for c in COLUMNS))
    return "\n".join(lines)
