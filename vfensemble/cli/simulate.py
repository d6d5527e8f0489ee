"""`vfensemble simulate`: one parameter set, its signals, summary and recording."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path

import typer

from ..run.simulate import DEFAULT_DT_MS
from ._app import (
    DT_RANGE_MS,
    PRECISION_HELP,
    app,
    bounded,
    default_out,
    echo,
    fail,
    guarded,
    out_help,
)

OUT_HELP = out_help("simulate", "subject, params stem or preset")


class PresetName(StrEnum):
    two_mass = "two-mass"
    two_mass_c_g = "two-mass-c-g"
    three_mass = "three-mass"
    multi_mass = "multi-mass"
    seven_mass = "seven-mass"


class AeroMode(StrEnum):
    global_ = "global"
    segment = "segment"


class BodyMode(StrEnum):
    moving = "moving"
    fixed = "fixed"


class Collision(StrEnum):
    k = "k"
    k3 = "3k"


class BodyDamping(StrEnum):
    nominal = "nominal"
    printed = "printed"


class Arch(StrEnum):
    cpu = "cpu"
    cuda = "cuda"


class Precision(StrEnum):
    f64 = "f64"
    f32 = "f32"


def resolve_params(subject: str | None, params: Path | None, preset: str | None,
                   q: float | None, aero: str | None, body: str | None = None,
                   errata: bool = True, collision: str = "k", body_damping: str = "nominal"):
    """The parameter set named by the mutually exclusive --subject/--params/--preset."""
    from ..model.params import apply_q, load_toml, nominal
    from ..model.params import preset as make_preset
    from ..model.params import subject as make_subject

    given = [x for x in (subject, params, preset) if x is not None]
    if len(given) > 1:
        raise fail("give only one of --subject, --params, --preset")
    if subject is not None:
        ps = make_subject(subject, errata=errata, collision=collision,
                          body_damping=body_damping)
    elif params is not None:
        ps = load_toml(params)
    elif preset is not None:
        ps = make_preset(preset, q=1.0 if q is None else q)
        q = None  # the preset applied it (thesis eq. 2.18)
    else:
        ps = nominal()
    if q is not None and q != 1.0:
        ps = apply_q(ps, q_right=q)
    changes = {}
    if aero is not None:
        changes["aero"] = aero
    if body is not None:
        changes["body"] = body
    return ps.replace(**changes) if changes else ps


@app.command()
def simulate(
    subject: str = typer.Option(None, "--subject",
                                help="Wei (2012) subject H1..U4 (case-insensitive)."),
    params: Path = typer.Option(None, "--params", help="TOML parameter file."),
    preset: PresetName = typer.Option(None, "--preset", help="A classic model."),
    q: float = typer.Option(None, "--q", callback=bounded(0.01, 100.0),
                            help="Right-fold asymmetry Q (thesis eq. 2.18), dimensionless."),
    duration: float = typer.Option(280.0, "--duration", callback=bounded(0, lo_open=True),
                                   help="Simulated time (ms)."),
    dt: float = typer.Option(None, "--dt", callback=bounded(*DT_RANGE_MS),
                             help=f"RK4 step (ms) \\[default: {DEFAULT_DT_MS:g}, from the "
                             "convergence study]."),
    fs: float = typer.Option(2000.0, "--fs", callback=bounded(0, lo_open=True),
                             help="Output sample rate (Hz)."),
    aero: AeroMode = typer.Option(None, "--aero", help="Pressure model (default: the set's)."),
    body: BodyMode = typer.Option(None, "--body", help="Body masses moving or fixed."),
    states: bool = typer.Option(False, "--states", help="Also write every mass displacement "
                                "and the areas, pressure and flow (states.parquet)."),
    as_printed: bool = typer.Option(False, "--as-printed", help="Wei subjects without the "
                                    "errata layer."),
    collision: Collision = typer.Option(Collision.k, "--collision", help="Subject c column: "
                                        "'k' (× nominal k) or '3k' (× nominal c)."),
    body_damping: BodyDamping = typer.Option(BodyDamping.nominal, "--body-damping",
                                             help="Body ζ2 of subjects: 'nominal' (0.2) or "
                                             "'printed' (0.4)."),
    arch: Arch = typer.Option(Arch.cpu, "--arch", help="Taichi backend."),
    threads: int = typer.Option(None, "--threads", callback=bounded(1, 1024),
                                help="CPU threads (default: all)."),
    precision: Precision = typer.Option(Precision.f64, "--precision", help=PRECISION_HELP),
    out: Path = typer.Option(None, "--out",
                             help=OUT_HELP),
) -> None:
    """Simulate one parameter set; write signals.csv/.parquet, summary.json, simulation.rrd."""
    with guarded():
        from ..io import staged_outputs

        ps = resolve_params(subject, params, preset.value if preset else None, q,
                            aero.value if aero else None, body.value if body else None,
                            errata=not as_printed, collision=collision.value,
                            body_damping=body_damping.value)
        from ..kernels import init
        from ..run.simulate import step_plan

        step_plan(duration, DEFAULT_DT_MS if dt is None else dt, fs)  # validate before work
        stem = (subject.upper() if subject is not None else params.stem if params is not None
                else preset.value if preset is not None else "nominal")
        out = default_out(out, "simulate", stem)
        with staged_outputs(out, OUTPUTS) as stage:
            init(arch.value, threads, precision=precision.value)
            run(ps, stage, duration, dt, fs, states, shown=out)


OUTPUTS = ("signals.csv", "signals.parquet", "signals.json", "states.parquet", "summary.json",
           "simulation.rrd")


def run(ps, out: Path, duration: float, dt: float | None, fs: float, states: bool,
        shown: Path | None = None) -> None:
    """Simulate `ps` and write its files into `out`; the summary names `shown` (the final
    folder when `out` is a staging folder)."""
    from ..io import write_atomic, write_json_atomic
    from ..recording.simulation import write_simulation
    from ..run.simulate import simulate as simulate_fn
    from ..run.summary import summarize
    from ..waveform import write_waveform

    res = simulate_fn([ps], duration_ms=duration, dt_ms=dt, fs_hz=fs, states=True, aero=True)
    summary = summarize(res, 0)
    wf = res.waveform(0, source=f"vfensemble simulate {ps.name}")
    write_waveform(wf, out, "signals")
    if states:
        import pandas as pd

        df = pd.DataFrame(res.states[0], columns=res.state_names)
        for i, name in enumerate(res.aero_names):
            df[name] = res.aero[0][:, i]
        df.insert(0, "time_ms", res.time_ms)
        write_atomic(out / "states.parquet", lambda p: df.to_parquet(p, index=False))
    write_json_atomic(out / "summary.json", summary)
    write_simulation(out / "simulation.rrd", res, 0, title=ps.name)
    echo(format_summary(ps, summary, shown or out))


def _yes_no(flag: bool | None) -> str:
    return "-" if flag is None else ("yes" if flag else "no")


def format_summary(ps, summary: dict, out: Path) -> str:
    lines = [f"{ps.name or 'parameter set'}: n={ps.n}, body={ps.body}, aero={ps.aero}, "
             f"Ps={ps.Ps:g} g/(cm·ms²), dt={summary['dt_ms']:g} ms, "
             f"{summary['duration_ms']:g} ms at {summary['fs_hz']:g} Hz"]
    if summary["regime"]:
        lines.append(f"regime: {summary['regime']}, left:right {summary['lr_ratio'] or '-'}")
    if summary["diverged"]:
        lines.append(f"DIVERGED at {summary['diverged_at_ms']:.3f} ms")
    lines.append(f"{'channel':<15} {'f0 (Hz)':>9} {'A0 (cm)':>9} {'p-p (cm)':>9}  sustained")
    for name, ch in summary["channels"].items():
        def f(x, fmt):
            return format(x, fmt) if x is not None else "-".rjust(int(fmt.split(".")[0]))
        lines.append(f"{name:<15} {f(ch['f0_hz'], '9.2f')} {f(ch['amplitude_cm'], '9.4f')} "
                     f"{f(ch['peak_to_peak_cm'], '9.4f')}  {_yes_no(ch['sustained'])}")
    for what, why in (summary.get("unavailable") or {}).items():
        lines.append(f"unavailable: {what}: {why}")
    lines.append(f"wrote {out}/signals.csv, signals.parquet, summary.json, simulation.rrd")
    return "\n".join(lines)
