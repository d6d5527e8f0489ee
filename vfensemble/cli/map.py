"""`vfensemble map`: maps of a sweep folder (or of a spec, swept first)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ._app import app, bounded, default_out, echo, fail, guarded, out_help

OUTPUTS = ("map.png", "map.svg", "cells.parquet", "axis_cells.parquet", "map.rrd")
OUT_HELP = out_help("map", "sweep folder name or spec stem")


@app.command("map")
def map_command(
    sweep_dir: Annotated[Path | None, typer.Argument(
        help="A sweep folder written by `vfensemble sweep`.")] = None,
    spec: Annotated[Path | None, typer.Option(
        "--spec", help="Sweep this spec first (into OUT/sweep, resuming a sweep of the same "
        "spec there).")] = None,
    out: Annotated[Path | None, typer.Option("--out", help=OUT_HELP)] = None,
    workers: Annotated[int | None, typer.Option(
        "--workers", callback=bounded(1, 1024),
        help="With --spec: a Dask LocalCluster of N workers.")] = None,
    scheduler: Annotated[str | None, typer.Option(
        "--scheduler", help="With --spec: an existing Dask cluster.")] = None,
    q_lr: Annotated[tuple[float, float] | None, typer.Option(
        "--q-lr", metavar="LO HI", help="The plane's Q_lr range (dimensionless, >= 1); "
        "default: 1 to the members' largest Q_lr (the spec's range).")] = None,
    q_ap: Annotated[tuple[float, float] | None, typer.Option(
        "--q-ap", metavar="LO HI", help="The plane's Q_ap range (dimensionless, >= 1); "
        "default: 1 to the members' largest Q_ap (the spec's range).")] = None,
    overlay: Annotated[list[Path] | None, typer.Option(
        "--overlay", metavar="TUNE_DIR", help="Draw the region a `vfensemble tune` folder "
        "reports on the classifier panel (repeatable).")] = None,
) -> None:
    """Write map.png, map.svg, cells.parquet, axis_cells.parquet and map.rrd."""
    with guarded():
        from ..io import check_output_folder
        from ..sweep import load_spec, read_members, read_spec, run_sweep
        from .sweep import format_run, parallel_options

        if (sweep_dir is None) == (spec is None):
            raise fail("give a SWEEP_DIR or --spec SPEC.toml (one of them)")
        for flag, rng in (("--q-lr", q_lr), ("--q-ap", q_ap)):
            if rng is not None and not 1.0 <= rng[0] < rng[1]:
                raise fail(f"{flag} {rng[0]:g} {rng[1]:g}: expected 1 <= LO < HI")
        from ..tuning.region import read_tuned

        tuned = [read_tuned(d, "--overlay") for d in (overlay or [])]  # refused before work
        out = default_out(out, "map", spec.stem if spec is not None else sweep_dir.name)
        check_output_folder(out, OUTPUTS)  # before the sweep; write_all stages the files
        lines = []
        if spec is not None:
            parallel_options(workers, scheduler)
            sp = load_spec(spec)
            sweep_dir = out / "sweep"
            if workers is None and scheduler is None:
                from ..kernels import init

                init("cpu")
            summary = run_sweep(sp, sweep_dir, resume=True, workers=workers,
                                scheduler=scheduler)
            lines.append(format_run(sp, sweep_dir, summary))
            sp_map = sp
        else:
            sp_map = None
        sp = read_spec(sweep_dir)
        members = read_members(sweep_dir)  # verifies every shard; names a damaged one
        # With --spec, its [map] settings apply (they are not part of the fingerprint).
        lines.append(write_all(sp_map or sp, members, out, q_lr, q_ap, tuned))
        echo("\n".join(lines))


def write_all(sp, members, out: Path, q_lr: tuple[float, float] | None = None,
              q_ap: tuple[float, float] | None = None, tuned: list[dict] | None = None) -> str:
    """Write the maps of `members` into `out`, all files or none (staged); `tuned` regions
    (`--overlay`) drawn on the classifier panel."""
    from ..analysis.regimes import REGIMES
    from ..io import staged_outputs
    from ..recording.maps import write_maps_recording
    from ..sweep.maps import CONTINUOUS, REGIME_COLORS, build_maps, write_maps

    maps = build_maps(members, sp, q_lr_range=q_lr, q_ap_range=q_ap)
    with staged_outputs(out, OUTPUTS) as stage:
        write_maps(maps, stage, tuned)
        write_maps_recording(stage / "map.rrd", maps, members, regime_names=REGIMES,
                             regime_colors=REGIME_COLORS, continuous=CONTINUOUS,
                             summary_md="\n\n".join(t for t in maps.axis_labels if t),
                             tuned=tuned)
    cells = maps.plane.cells
    filled = cells[cells["n_members"] > 0]
    counts = members["regime"].value_counts()
    regimes = ", ".join(f"{r} {int(counts[r])}" for r in (*REGIMES, "unavailable")
                        if r in counts)
    by_label = filled.groupby("label")["sustained_fraction"].mean()
    labels = ", ".join(f"{k} {v:.2f}" for k, v in by_label.items())
    over = "".join(f"\noverlay {t['folder']}: Q_lr {_iv(t['region']['Q_lr'])}, Q_ap "
                   f"{_iv(t['region']['Q_ap'])}" + (
                       " (the population prior's: the plane cannot be read from this clip)"
                       if t.get("unreadable") else "") for t in (tuned or []))
    return (f"map {sp.name}: {len(members)} members, {len(filled)} of {len(cells)} plane cells "
            f"filled; sustained fraction {members['sustained'].mean():.3f}\n"
            f"regimes: {regimes}\nmean sustained fraction by classifier region: {labels}\n"
            f"wrote {out}/map.png, map.svg, cells.parquet, axis_cells.parquet, map.rrd{over}")


def _iv(v: list) -> str:
    return f"[{v[0]:.3f}, {v[1]:.3f}]" if v else "(empty)"
