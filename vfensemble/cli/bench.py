"""`vfensemble bench`: kernel throughput, scipy baseline ratio, analysis cost; with
`--yardstick DIR`, the kernel against the plain C integrator in DIR (same members, same run)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ..run.simulate import DEFAULT_DT_MS
from ._app import DT_RANGE_MS, PRECISION_HELP, app, bounded, echo, guarded
from .simulate import Precision

MAX_MEMBERS = 10_000_000  # the kernel runs in memory-budgeted chunks; beyond this, hours


@app.command()
def bench(
    sizes: str = typer.Option(None, "--sizes", help="Ensemble sizes (members), "
                              "comma-separated \\[default: 1,1000,10000; with --yardstick "
                              "1000,10000]."),
    large: bool = typer.Option(False, "--large", help="Add N = 100000."),
    duration: float = typer.Option(280.0, "--duration", callback=bounded(0, lo_open=True),
                                   help="Simulated time (ms)."),
    dt: float = typer.Option(None, "--dt", callback=bounded(*DT_RANGE_MS),
                             help=f"RK4 step (ms) \\[default: {DEFAULT_DT_MS:g}, as simulate]."),
    threads: int = typer.Option(None, "--threads", callback=bounded(1, 1024),
                                help="CPU threads (default: all)."),
    budget_mb: float = typer.Option(2000.0, "--budget-mb", callback=bounded(1, 1e6),
                                    help="Memory budget per chunk (MB)."),
    scipy_members: int = typer.Option(3, "--scipy-members", callback=bounded(1, 1000),
                                      help="Members for scipy."),
    yardstick: Path = typer.Option(None, "--yardstick", help="Folder of the C yardstick "
                                   "(vf_ens.c, nominal.json): time the kernel against it."),
    repeats: int = typer.Option(3, "--repeats", callback=bounded(1, 100),
                                help="Interleaved repeats (--yardstick)."),
    precision: Precision = typer.Option(Precision.f64, "--precision", help=PRECISION_HELP),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Integrate seven-mass ensembles and report members/s against scipy solve_ivp."""
    with guarded():
        from ..errors import SpecError

        if sizes is None:
            sizes = "1000,10000" if yardstick is not None else "1,1000,10000"
        try:
            ns = tuple(int(s) for s in sizes.split(",") if s.strip())
        except ValueError:
            raise SpecError(f"--sizes: expected comma-separated integers, got {sizes!r}") from None
        if not ns or min(ns) < 1 or max(ns) > MAX_MEMBERS:
            raise SpecError(f"--sizes: every size must lie in the allowed range "
                            f"1..{MAX_MEMBERS}, got {sizes!r}")
        if scipy_members < 1:
            raise SpecError(f"--scipy-members: must be >= 1, got {scipy_members}")
        if large:
            ns = ns + (100000,)
        if threads is not None and threads < 1:
            raise SpecError(f"--threads: must be >= 1, got {threads}")
        from ..kernels import init

        if yardstick is not None:
            if repeats < 1:
                raise SpecError(f"--repeats: must be >= 1, got {repeats}")
            if not yardstick.is_dir():
                raise SpecError(f"--yardstick: {yardstick}: no such folder")
            from ..run.yardstick import DT_MS, check_folder, compare, format_compare

            check_folder(yardstick)  # a bad folder fails before Taichi starts
            if dt is not None and dt != DT_MS:
                raise SpecError(f"--dt: the yardstick's C code steps at {DT_MS:g} ms; "
                                f"got {dt:g}")
            steps = int(round(duration / DT_MS))
            init("cpu", threads, precision=precision.value)
            res = compare(yardstick, ns, repeats, threads, steps)
            echo(json.dumps(res, indent=2) if as_json else format_compare(res))
            return
        from ..run.bench import format_bench, run_bench

        init("cpu", threads, precision=precision.value)
        res = run_bench(ns, duration, dt, budget_mb, scipy_members)
        echo(json.dumps(res, indent=2) if as_json else format_bench(res))
