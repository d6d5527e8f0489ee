"""`vfensemble tune`: tune a parameter set to one waveform (thesis stages, global search)."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path

import typer

from ..run.simulate import DEFAULT_DT_MS
from ._app import DT_RANGE_MS, app, bounded, default_out, echo, guarded, out_help

OUTPUTS = ("params.toml", "report.json", "report.md", "tuning.rrd", "parsimonious.toml",
           "region.parquet", "posterior.parquet")
OUT_HELP = out_help("tune", "waveform stem")
#: The fewest samples a fit reads: a short clip's model is aligned within half its length
#: (`tuning.scoring`), and the f0 of the aligned window needs 8 (`analysis.short_clip_f0`).
MIN_FIT_SAMPLES = 16


class Method(StrEnum):
    thesis = "thesis"
    global_ = "global"
    both = "both"


class RegionMethod(StrEnum):
    posterior = "posterior"
    profile = "profile"
    both = "both"


class PriorName(StrEnum):
    """The shipped priors a posterior estimator answers under (`posterior.api.PRIORS`)."""

    population_perfold = "population_perfold"
    population = "population"


class Model(StrEnum):
    two_mass = "two-mass"
    two_mass_c_g = "two-mass-c-g"
    three_mass = "three-mass"
    multi_mass = "multi-mass"
    seven_mass = "seven-mass"


def load_target(path: Path, cm_per_px: float | None, min_cycles: float = 1.0):
    """The waveform in cm: px through `cm_per_px` (else the scale its sidecar states, as
    `extract --cm-per-px/--glottal-length-cm` writes it), mm divided by 10; refused
    (WaveformError) when `min_cycles` > 0 (a fit is to be made) and it holds fewer than
    `MIN_FIT_SAMPLES` samples or its total glottal gap fewer than `min_cycles` cycles."""
    from ..analysis.f0 import require_cycles
    from ..errors import SpecError, WaveformError
    from ..waveform import read_waveform

    # A real clip's edge may be constant (held on the glottal axis by the segmentation): the
    # fit weighs it as measured, the posterior refuses it (its features need every edge).
    wf = read_waveform(path, constant_ok=True)
    if min_cycles > 0:  # BAGLS clips hold 1.5-3 cycles: the fit needs a clip of at least one
        n = wf.data.shape[0]
        if n < MIN_FIT_SAMPLES:
            raise WaveformError(f"{path}: {n} samples ({n / wf.fs_hz * 1e3:.4g} ms); a fit "
                                f"needs at least {MIN_FIT_SAMPLES} (the model is aligned "
                                f"within half the waveform's length, and the aligned "
                                f"window must hold {MIN_FIT_SAMPLES // 2})")
        require_cycles(wf, min_cycles)
    if wf.units == "px":
        calibration = wf.meta.get("calibration")
        stated = calibration.get("cm_per_px") if isinstance(calibration, dict) else None
        given = cm_per_px is not None
        if not given and isinstance(stated, int | float) and stated > 0:
            cm_per_px = float(stated)
        if cm_per_px is None:
            axis = wf.meta.get("axis")
            length = axis.get("length_px") if isinstance(axis, dict) else None
            hint = (f"the glottal length in cm divided by {length:.1f} px, the length extract "
                    "measured" if isinstance(length, int | float) else "cm per pixel")
            raise SpecError(f"{path}: units px and no scale in its sidecar; give --cm-per-px "
                            f"({hint}), or run extract again with --cm-per-px or "
                            "--glottal-length-cm")
        wf.data = wf.data * cm_per_px
        # The objective's pixel-noise floor reads the scale from here.
        wf.meta = {**wf.meta, "calibration": {
            "cm_per_px": cm_per_px,
            "source": "tune --cm-per-px" if given else f"sidecar of {path}"}}
        wf.units = "cm"
    elif wf.units == "mm":
        wf.data = wf.data * 0.1
        wf.units = "cm"
    wf.source = str(path)
    return wf


def dividing_dt(fs_hz: float) -> float | None:
    """The RK4 step (ms) for a waveform at `fs_hz`: None (the default, `DEFAULT_DT_MS`) where
    it divides the frame period, else the largest step below it that does (3000 frames/s:
    0.3333 ms / 34 = 0.0098 ms; 8000: 0.125 / 13), so that any camera's rate can be tuned."""
    import math

    period = 1000.0 / fs_hz
    ratio = period / DEFAULT_DT_MS
    if abs(ratio - round(ratio)) <= 1e-6 * ratio:
        return None
    return period / math.ceil(ratio)


def start_set(model: str, start: str | None, subject: str | None):
    from ..model.params import load_toml, preset
    from ..model.params import subject as make_subject

    if subject is not None and start is not None:
        from ..errors import SpecError

        raise SpecError("give only one of --start and --subject")
    if subject is not None:
        return make_subject(subject)
    if start is None or start == "nominal":
        return preset(model)
    return load_toml(start)


@app.command()
def tune(
    waveform: Path = typer.Argument(..., help="Waveform file (.csv/.parquet + .json sidecar)."),
    model: Model = typer.Option(Model.seven_mass, "--model", help="Model family of the start "
                                "set when --start is nominal."),
    start: str = typer.Option(None, "--start", help="nominal (default) or a TOML file."),
    subject: str = typer.Option(None, "--subject",
                                help="Start from a Wei subject H1..U4 (case-insensitive)."),
    method: Method = typer.Option(Method.both, "--method", help="thesis, global, or both "
                                  "(thesis, then global where the tolerances are not met, "
                                  "or always when the region is computed)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the global search."),
    data_start: bool = typer.Option(None, "--data-start/--no-data-start", help="Start from "
                                    "rest positions, scalings, zeta_closed, Ps and c "
                                    "estimated from the waveform, then the global search (d "
                                    "per layer, zeta) on the settled window (60 ms onset "
                                    "dropped) \\[default: on when the region is computed "
                                    "and --method is not thesis: the region needs a fit at "
                                    "the noise floor]."),
    starts: int = typer.Option(1, "--starts", help="Independent global searches (seeds "
                               "SEED, SEED+1, ...; the budget split between them); the "
                               "lowest objective wins."),
    time_weight: float = typer.Option(1.0, "--time-weight", help="Weight w of the aligned "
                                      "time-domain error in the objective J (the only term "
                                      "free of noise bias)."),
    budget: int = typer.Option(None, "--budget", help="Most members to evaluate "
                               "(default: unlimited for thesis, 6000 for global)."),
    tol_f: float = typer.Option(1.0, "--tol-f", callback=bounded(0, 1000, lo_open=True),
                                help="eps_f (Hz)."),
    tol_h: float = typer.Option(0.01, "--tol-h", callback=bounded(0, 10, lo_open=True),
                                help="eps_h (cm)."),
    tol_a: float = typer.Option(0.01, "--tol-a", callback=bounded(0, 10, lo_open=True),
                                help="eps_A (cm)."),
    cm_per_px: float = typer.Option(None, "--cm-per-px", callback=bounded(0, 10, lo_open=True),
                                    help="Calibration in cm per pixel for a waveform in px "
                                    "\\[default: the scale in its sidecar]."),
    px_cm: float = typer.Option(None, "--px-cm", hidden=True,
                                callback=bounded(0, 10, lo_open=True),
                                help="Old name of --cm-per-px (kept for one release)."),
    dt: float = typer.Option(None, "--dt", callback=bounded(*DT_RANGE_MS),
                             help=f"RK4 step (ms) \\[default: {DEFAULT_DT_MS:g}]."),
    no_region: bool = typer.Option(False, "--no-region", help="Skip the region of the "
                                   "(Q_lr, Q_ap) plane (faster; report the best fit only)."),
    level: float = typer.Option(0.95, "--level", help="Level of the region, in (0, 1)."),
    noise_px: float = typer.Option(None, "--noise-px", help="Camera noise (pixel rms) of "
                                   "the edges \\[default: estimated from the best fit]."),
    noise_cm: float = typer.Option(None, "--noise-cm", help="Camera noise (cm rms) of the "
                                   "edges \\[default: estimated from the best fit]."),
    region_grid: int = typer.Option(7, "--region-grid", help="Grid points of each profile "
                                    "(Q_lr, Q_ap); the joint grid has (N + 1) // 2 per axis."),
    region_iterations: int = typer.Option(8, "--region-iterations", help="Levenberg-"
                                          "Marquardt iterations of the profiles."),
    region_method: RegionMethod = typer.Option(
        RegionMethod.posterior, "--region-method", help="posterior: the amortized posterior "
        "of the plane under the shipped population prior (--prior; docs/posterior.md; "
        "seconds), with the profile region only where its predictive check fails or the "
        "waveform is not one it supports; profile: the prior-free profile-likelihood region "
        "(minutes); both: the two side by side (report, summary and tuning.rrd)."),
    prior: PriorName = typer.Option(
        PriorName.population_perfold, "--prior", help="The posterior's population prior: "
        "population_perfold (each Appendix A set's shape along the glottis, per fold) or "
        "population (each set's shape with its folds averaged); docs/posterior.md, "
        "sections 1 and 5."),
    out: Path = typer.Option(None, "--out", help=OUT_HELP),
) -> None:
    """Tune a parameter set and the region of the asymmetry plane the waveform allows;
    write params.toml, report.json, report.md, tuning.rrd (and parsimonious.toml,
    region.parquet)."""
    with guarded():
        from ..errors import SpecError
        from ..tuning.objective import Tolerances
        from ..tuning.spec import Noise, RegionSpec, TuneSpec

        if px_cm is not None:
            if cm_per_px is not None:
                raise SpecError("give --cm-per-px only (--px-cm is its old name)")
            import warnings

            from ..errors import VfWarning

            warnings.warn("--px-cm is now called --cm-per-px (the old name goes in the next "
                          "release)", VfWarning, stacklevel=1)
            cm_per_px = px_cm
        # The specs check their options, once, before anything is written.
        region = None if no_region else RegionSpec.of_grid(region_grid, region_iterations,
                                                           level)
        if data_start is None:
            data_start = not no_region and method.value != "thesis"
        from ..errors import WaveformError

        try:
            target = load_target(waveform, cm_per_px)
            dt = dt if dt is not None else dividing_dt(target.fs_hz)
        except WaveformError as exc:
            # Less than a cycle: nothing to fit a model's f0 to, but the posterior reads the
            # clip's shape; where it answers (and its check passes), it alone is the result.
            if region is None or region_method is RegionMethod.profile:
                raise
            posterior_only(load_target(waveform, cm_per_px, min_cycles=0.0), str(exc),
                           default_out(out, "tune", waveform.stem), seed, prior.value)
            return
        spec = TuneSpec(method=method.value, tol=Tolerances(tol_f, tol_h, tol_a),
                        budget=budget, seed=seed, dt_ms=dt, data_start=data_start,
                        starts=starts, time_weight=time_weight,
                        noise=Noise.of_options(target, noise_px, noise_cm), region=region)
        ps = start_set(model.value, start, subject)
        from ..io import staged_outputs
        from ..kernels import init

        final = default_out(out, "tune", waveform.stem)
        # Ctrl-C keeps the staged best set so far (params.toml), as it always did.
        with staged_outputs(final, OUTPUTS, keep_on_interrupt=True) as stage:
            init("cpu", None)
            answer = None
            if region is not None and region_method is not RegionMethod.profile:
                from dataclasses import replace

                from ..posterior.report import posterior_answer

                answer = posterior_answer(target, seed=seed, prior=prior.value)
                if (answer[1]["predictive_check"].get("passed")
                        and region_method is RegionMethod.posterior):
                    spec = replace(spec, region=None)  # the posterior answers
            run(target, ps, spec, stage, shown=final, answer=answer)


def posterior_only(target, why: str, final: Path, seed: int, prior: str) -> None:
    """tune's answer for a waveform too short to fit (`why`: the refusal of
    `load_target`): the posterior of the plane alone, in report.json (`posterior`, and
    `fit` saying why none was made), report.md, tuning.rrd (the waveform, the report, the
    draws on the plane) and region.parquet (the draws: what `classify --tuned` reads). No
    params.toml: there is no tuned set. Where the posterior's predictive check fails too,
    the plane cannot be read from the waveform: the population `prior` answers, said so
    (`posterior.unread`). Raises WaveformError (`why`, and why the posterior cannot answer)
    where the estimator refuses the waveform (bad input: a rate, length or scale it was not
    trained for)."""
    from ..errors import WaveformError
    from ..io import staged_outputs, write_json_atomic, write_text_atomic
    from ..kernels import init
    from ..posterior.report import (
        posterior_answer,
        posterior_lines,
        posterior_markdown,
        unread_answer,
        write_samples,
    )

    short = why.removeprefix(f"{target.source}: ")
    with staged_outputs(final, OUTPUTS) as stage:
        init("cpu", None)
        answer = posterior_answer(target, seed=seed, prior=prior)
        if answer[0] is None:
            raise WaveformError(f"{why}; no fit, and the posterior cannot answer: "
                                f"{answer[1]['refused']}")
        if not answer[1]["predictive_check"].get("passed"):
            answer = unread_answer(answer, f"{short}: no fit")
        post, block = answer
        rep = {"waveform": str(target.source), "short_clip": True, "posterior": block,
               "fit": {"skipped": f"{why}: no model f0 to fit; the posterior of the plane "
                                  "answers from the clip's shape alone"}}
        write_json_atomic(stage / "report.json", rep)
        write_samples(stage / "region.parquet", post)
        md = (f"# tune {target.source}\n\nNo fit: {rep['fit']['skipped']}.\n\n"
              f"{posterior_markdown(block)}")
        write_text_atomic(stage / "report.md", md)
        _waveform_recording(stage / "tuning.rrd", target, md, answer)
    unread = block.get("method") == "prior"
    drawn = "population" if unread else "posterior"
    echo("\n".join([f"{target.source}: no fit ({short}); " + (
        "the plane cannot be read from this clip" if unread else "the posterior answers"),
        *posterior_lines(block),
        f"wrote {final}/report.json, report.md, tuning.rrd, region.parquet ({drawn} draws)"]))


def _waveform_recording(path: Path, target, md: str, answer: tuple) -> None:
    """tuning.rrd without a fit: the waveform's traces (no model), the report and the
    draws on the plane."""
    import numpy as np

    from ..model.params import layout
    from ..recording.tuning import write_tuning

    exp = np.asarray(target.data, dtype=np.float64)
    write_tuning(path, history=[], exp=exp, model=np.full_like(exp, np.nan),
                 fs_hz=target.fs_hz, channels=list(target.channels), trajectory=[],
                 columns=layout(exp.shape[1] // 2).columns, report_md=md,
                 title=f"tune {target.source}", posterior=_posterior_panel(answer))


def write_params(out: Path, ps, info: dict | None = None, name: str = "params.toml") -> Path:
    from ..io import write_text_atomic
    from ..model.params import factors_on_nominal, to_toml

    meta = dict(info or {})
    if ps.n == 3:
        meta.update({f"factor_{k}": v for k, v in factors_on_nominal(ps).items()})
    return write_text_atomic(out / name, to_toml(ps, info=meta))


def write_region(path: Path, reg) -> Path:
    """region.parquet, atomically: the grid points with a `complete` column (False while
    the computation runs or when it was interrupted)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ..io import write_atomic

    table = pa.Table.from_pandas(reg.frame(), preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                          b"complete": b"true" if reg.complete else b"false"})
    return write_atomic(path, lambda p: pq.write_table(table, p))


def run(target, ps, spec, out: Path, shown: Path | None = None,
        answer: tuple | None = None) -> None:
    """Tune as `spec` (a TuneSpec) says and write the result files into `out`; the summary
    names `shown` (the final folder when `out` is a staging folder). `answer`: the
    posterior and its report block (`posterior.report.posterior_answer`), which lead
    report.json, report.md and the summary; its draws are region.parquet when no profile
    region was computed."""
    from ..io import write_json_atomic, write_text_atomic
    from ..recording.tuning import write_tuning
    from ..tuning.report import report_markdown

    def improved(best, row, stage):
        # Ctrl-C at any moment leaves the best set so far (atomic write).
        write_params(out, best.replace(name="tuned"), {"stage": stage,
                                                        "objective": row["objective"]})

    if spec.region is not None:
        from dataclasses import replace

        # Ctrl-C during the region leaves the grid points so far, marked incomplete.
        spec = replace(spec, region=replace(spec.region, on_progress=lambda reg: write_region(
            out / "region.parquet", reg)))
    res, answer, unavailable = _tune_or_unread(target, ps, spec, improved, answer)
    best = res.best.replace(name="tuned")
    write_params(out, best, {"stage": "final", "objective": res.report["final"]["objective"]})
    if res.region is not None:
        write_region(out / "region.parquet", res.region)
        if res.region.parsimonious is not None:
            write_params(out, res.region.parsimonious, {"point": "parsimonious"},
                         name="parsimonious.toml")
    rep = res.report
    if unavailable is not None:
        rep["profile_region"] = {"unavailable": unavailable}
    if answer is not None:
        from ..posterior.report import posterior_markdown, write_samples

        post, block = answer
        rep = {"posterior": block, **rep}  # the posterior leads the report
        if post is not None:
            # The draws are the region's file, or beside the profile region's grid.
            write_samples(out / ("region.parquet" if res.region is None else
                                 "posterior.parquet"), post)
    write_json_atomic(out / "report.json", rep)
    md = report_markdown(rep)
    if answer is not None:
        head, _, rest = md.partition("\n\n")
        md = f"{head}\n\n{posterior_markdown(rep['posterior'])}{rest}"
    write_text_atomic(out / "report.md", md)
    ev = res.final_eval
    if ev.aligned_exp is not None and ev.sustained[0]:
        n_w = int(ev.window[0])  # the member's own aligned window
        exp_al, mod_al = ev.aligned_exp[0, :n_w], ev.aligned_model[0, :n_w]
    else:
        exp_al = res.final_objective.exp
        mod_al = exp_al * float("nan")
    from ..model.params import layout

    write_tuning(out / "tuning.rrd", history=res.tracker.history, exp=exp_al, model=mod_al,
                 fs_hz=target.fs_hz, channels=list(target.channels),
                 trajectory=res.trajectory, columns=layout(best.n).columns, report_md=md,
                 title=f"tune {target.source}", region=res.region,
                 posterior=_posterior_panel(answer))
    echo(summary_text(rep, shown or out))


def _tune_or_unread(target, ps, spec, improved, answer: tuple | None):
    """(tune result, answer, why the profile region is unavailable or None). Where the
    profile region cannot be computed (its best fit does not vibrate) the fit is kept; a
    posterior that passed its check answers alone, one that failed gives way to the
    population answer (`posterior.unread`: the plane cannot be read from this waveform).
    Without a posterior (--region-method profile, or the estimator refused the waveform)
    the refusal stands."""
    from ..tuning.region import RegionUnavailable
    from ..tuning.tune import tune as tune_fn

    try:
        return tune_fn(target, ps, spec, on_improve=improved), answer, None
    except RegionUnavailable as exc:
        if answer is None or answer[0] is None or exc.result is None:
            raise
        why = "the profile region cannot be computed: " + str(exc).removeprefix(
            "region: ").split(";")[0]
        if not answer[1]["predictive_check"].get("passed"):
            from ..posterior.report import unread_answer

            answer = unread_answer(answer, why)
        return exc.result, answer, why


def _posterior_panel(answer: tuple | None) -> dict | None:
    """What tuning.rrd draws of the posterior (`recording.tuning.write_tuning`)."""
    if answer is None or answer[0] is None:
        return None
    post = answer[0]
    panel = {"samples": post.samples, "log_density": post.log_density,
             "thresholds": {lv: r.log_threshold for lv, r in post.regions.items()}}
    if answer[1].get("method") == "prior":
        panel["view"] = ("population prior (Q_lr, Q_ap): the plane cannot be read from this "
                         "clip; dark green 50 %, light green 95 % of the population")
    return panel


def summary_text(rep: dict, out: Path) -> str:
    from ..tuning.report import region_lines

    f = rep["final"]
    lines = [f"{rep['waveform']}: method {rep['method']}, {rep['members_evaluated']} members, "
             f"{rep['wall_s']:.1f} s" + (" (short clip)" if rep["short_clip"] else "")]
    if "posterior" in rep:
        from ..posterior.report import posterior_lines

        lines += posterior_lines(rep["posterior"])
    lines += region_lines(rep)
    for s in rep["stages"]:
        lines.append(f"  {s['name']:<7} {s['members']:>6} members {s['wall_s']:7.1f} s  "
                     f"f~ {_fmt(s['f_err_hz'], '+.3f')} Hz  max|h~| "
                     f"{_fmt(s['h_err_max_cm'], '.4f')} cm  max|A~| "
                     f"{_fmt(s['A_err_max_cm'], '.4f')} cm")
    u = rep["uncertainty"]
    b = rep.get("best_fit", rep)
    q = (f"Q_lr {b['Q_lr']:.3f}, Q_ap {b['Q_ap']:.3f}")
    if u.get("members"):
        q += (f" (near-optimal {u['members']}: Q_lr {u['Q_lr']['min']:.3f}..{u['Q_lr']['max']:.3f}"
              f", Q_ap {u['Q_ap']['min']:.3f}..{u['Q_ap']['max']:.3f})")
    lines.append(f"  final   f~ {_fmt(f.get('f_err_hz'), '+.3f')} Hz  max|h~| "
                 f"{_fmt(f.get('h_err_max_cm'), '.4f')} cm  max|A~| "
                 f"{_fmt(f.get('A_err_max_cm'), '.4f')} cm  tolerances "
                 f"{'met' if f['reached_tolerances'] else 'NOT met'}")
    if "unavailable" in rep.get("profile_region", {}):
        q = "(no region: it does not vibrate) " + q
    lines.append("  best fit " + q if "asymmetry_region" in rep or "profile_region" in rep
                 else "  " + q)
    drawn = "regions" in rep.get("posterior", {})
    whose = "population" if rep.get("posterior", {}).get("method") == "prior" else "posterior"
    extra = (", parsimonious.toml, region.parquet" if "asymmetry_region" in rep else
             f", region.parquet ({whose} draws)" if drawn else "")
    if drawn and "asymmetry_region" in rep:
        extra += ", posterior.parquet"
    lines.append(f"wrote {out}/params.toml, report.json, report.md, tuning.rrd{extra}")
    return "\n".join(lines)


def _fmt(v, fmt: str) -> str:
    return "-" if v is None or v != v else format(v, fmt)
