"""Synthetic twins: "experimental" waveforms made by the model and a
camera model, one per Wei (2012) subject that sustains vibration.

Camera model (the thesis' clinical system, docs/model.md §2): the six visible edges
y^α_i of a simulation, sampled at 2000 frames/s from a random start phase after the onset
transient, Gaussian segmentation noise of 1 pixel rms, quantized to the pixel of a
256-pixel glottal length of 1.2 cm (0.0046875 cm per pixel), written back in cm.

Regenerate the shipped set with `python -m vfensemble.tuning.twins [OUT_DIR]`.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..data import SYNTHETIC
from ..io import write_text_atomic
from ..model.params import ParameterSet, subject, subject_ids
from ..waveform import Waveform, write_waveform

SYNTHETIC_DIR = SYNTHETIC
FRAME_RATE_HZ = 2000.0
PIXELS = 256
GLOTTAL_LENGTH_CM = 1.2
NOISE_PX = 1.0
DURATION_MS = 256.0
TRANSIENT_MS = 60.0  # onset from the thesis' initial condition, dropped before sampling
OVERSAMPLE = 20  # simulate at 40 kHz so that the start phase is resolved to 0.025 ms
SEED = 2012
# The RK4 step the shipped twins were generated with (before the default became 0.01 ms):
# pinned so that they regenerate bitwise; the tuning model runs at simulate.DEFAULT_DT_MS,
# a small, realistic model mismatch (limit-cycle f0 within 0.05 %, benchmarks/results).
TWIN_DT_MS = 0.005


def pixel_cm(pixels: int = PIXELS, length_cm: float = GLOTTAL_LENGTH_CM) -> float:
    """Size of one pixel (cm) when the glottal length spans `pixels` pixels."""
    return length_cm / pixels


def sustains(sets: list[ParameterSet], duration_ms: float = 280.0) -> tuple[np.ndarray, list]:
    """(sustained (N,) bool, regime names): regimes of the last 200 ms of a default run."""
    from ..analysis import classify_regimes
    from ..run.simulate import simulate

    res = simulate(sets, duration_ms=duration_ms, dt_ms=TWIN_DT_MS)
    tail = res.edges[:, -400:]
    reg = classify_regimes(tail, res.fs_hz, res.diverged)
    names = [str(r) for r in reg.regime]
    return np.array([r not in ("damped", "diverged") for r in names]), names


def camera(fine: np.ndarray, fine_fs_hz: float, rng: np.random.Generator, *,
           duration_ms: float = DURATION_MS, frame_rate_hz: float = FRAME_RATE_HZ,
           period_ms: float, noise_px: float = NOISE_PX, px_cm: float | None = None
           ) -> tuple[np.ndarray, float]:
    """Frames (frames, channels) in cm from a finely sampled trajectory `fine`
    (samples, channels) whose first sample is past the transient: a start offset uniform
    over one period, decimation to the frame rate, noise, pixel quantization.
    Returns (frames, start offset in ms)."""
    px_cm = pixel_cm() if px_cm is None else px_cm
    step = int(round(fine_fs_hz / frame_rate_hz))
    frames = int(round(duration_ms * frame_rate_hz / 1000.0))
    max_off = int(round(period_ms * fine_fs_hz / 1000.0))
    off = int(rng.integers(0, max(max_off, 1)))
    idx = off + step * np.arange(frames)
    if idx[-1] >= fine.shape[0]:
        raise ValueError("camera: fine trajectory too short for the requested frames")
    y = fine[idx]
    noisy = y / px_cm + noise_px * rng.standard_normal(y.shape)
    return np.rint(noisy) * px_cm, off * 1000.0 / fine_fs_hz


def make_twin(ps: ParameterSet, seed: int = SEED, *, duration_ms: float = DURATION_MS,
              noise_px: float = NOISE_PX, dt_ms: float = TWIN_DT_MS,
              oversample: int = OVERSAMPLE) -> Waveform:
    """The synthetic twin of `ps`: 256 ms at 2000 frames/s in cm (module docstring),
    simulated at `oversample` × the frame rate (one output sample per whole number of RK4
    steps of `dt_ms`)."""
    from ..analysis import interpolated_fft
    from ..run.simulate import simulate

    fine_fs = FRAME_RATE_HZ * oversample
    total = TRANSIENT_MS + duration_ms + 25.0  # room for a start offset of one period
    res = simulate([ps], duration_ms=total, dt_ms=dt_ms, fs_hz=fine_fs)
    skip = int(round(TRANSIENT_MS * fine_fs / 1000.0))
    fine = res.edges[0, skip:]
    f0 = float(np.nanmedian(interpolated_fft(fine, fine_fs, axis=0).f0_hz))
    rng = np.random.default_rng(seed)
    frames, off_ms = camera(fine, fine_fs, rng, duration_ms=duration_ms,
                            period_ms=1000.0 / f0, noise_px=noise_px)
    t = np.arange(frames.shape[0]) * 1000.0 / FRAME_RATE_HZ
    meta = {
        "synthetic": True,
        "subject": ps.name,
        "group": ps.meta.get("group", ""),
        "generator": "vfensemble.tuning.twins.make_twin",
        "seed": seed,
        "start_ms_after_onset": TRANSIENT_MS + off_ms,
        "frame_rate_hz": FRAME_RATE_HZ,
        "pixels_per_glottal_length": PIXELS,
        "glottal_length_cm": GLOTTAL_LENGTH_CM,
        "pixel_cm": pixel_cm(),
        "noise_px_rms": noise_px,
        "simulation": {"dt_ms": res.dt_ms, "fs_hz": fine_fs, "x0_cover_cm": 0.1,
                       "reading": {k: ps.meta.get(k) for k in ("errata", "collision",
                                                               "body_damping")},
                       "body": ps.body, "aero": ps.aero},
        "params_absolute": ps.flat(),
    }
    return Waveform(t, frames, list(res.channels), FRAME_RATE_HZ, "cm",
                    f"SYNTHETIC twin of Wei (2012) subject {ps.name} (model + camera model)",
                    meta)


CALIBRATION_DIR = SYNTHETIC / "calibration"
CALIBRATION_SEED = 2026


def calibration_sets() -> dict[str, tuple[ParameterSet, str]]:
    """The calibration twins' generating sets: sets that are not in the
    thesis, two per class, each an Appendix A healthy set changed in one way:
    left/right detuning of a whole fold (paralysis), an anterior/posterior gradient along
    both folds (nodule), one heavy segment on one fold (polyp), or a symmetric change of
    scale (healthy). name -> (set, class)."""
    def fold(ps: ParameterSet, fo: int, m: float = 1.0, k: float = 1.0) -> ParameterSet:
        mm, kk = np.array(ps.m), np.array(ps.k)
        mm[fo] *= m
        kk[fo] *= k
        return ps.replace(m=mm, k=kk)

    def gradient(ps: ParameterSet, m: tuple, k: tuple = (1.0, 1.0, 1.0)) -> ParameterSet:
        return ps.replace(m=np.array(ps.m) * np.array(m), k=np.array(ps.k) * np.array(k))

    def heavy(ps: ParameterSet, fo: int, seg: int, m: float) -> ParameterSet:
        mm = np.array(ps.m)
        mm[fo, :, seg] *= m
        return ps.replace(m=mm)

    h1, h2, h3 = subject("H1"), subject("H2"), subject("H3")
    # Every one sustains periodic vibration (`sustains`; H3 or H2 with a gradient or a heavy
    # segment went irregular or quasiperiodic, so H1 carries those).
    sets = {
        "C_healthy_1": (h1.replace(k=np.array(h1.k) * 1.06), "healthy"),
        "C_healthy_2": (h3.replace(m=np.array(h3.m) * 0.95), "healthy"),
        "C_paralysis_1": (fold(h1, 0, m=1.3), "paralysis"),
        "C_paralysis_2": (fold(h2, 1, k=0.7), "paralysis"),
        "C_nodule_1": (gradient(h1, (0.8, 1.0, 1.3)), "nodule"),
        "C_nodule_2": (gradient(h1, (1.0, 1.0, 1.0), (1.3, 1.0, 0.8)), "nodule"),
        "C_polyp_1": (heavy(h1, 1, 1, 1.7), "polyp"),
        "C_polyp_2": (heavy(h1, 0, 0, 1.5), "polyp"),
    }
    return {k: (ps.replace(name=k, meta={**ps.meta, "group": g, "subject": k}), g)
            for k, (ps, g) in sets.items()}


def generate_calibration(out_dir: str | Path = CALIBRATION_DIR,
                         seed: int = CALIBRATION_SEED) -> dict[str, str]:
    """Write the calibration twins `<name>.csv` + `.json` (generating set, class and true
    (Q_lr, Q_ap) in the sidecar), simulated at the tuning model's own step
    (`simulate.DEFAULT_DT_MS`, so that only the camera separates them from the model), and
    return name -> regime of a 280 ms run; sets that do not sustain are not written."""
    from ..plane.asymmetry import asymmetry_factors
    from ..run.simulate import DEFAULT_DT_MS

    out_dir = Path(out_dir)
    cal = calibration_sets()
    names = list(cal)
    ok, regimes = sustains([cal[k][0] for k in names])
    step = int(round(1000.0 / FRAME_RATE_HZ / DEFAULT_DT_MS))
    for i, name in enumerate(names):
        if not ok[i]:
            continue
        ps, group = cal[name]
        wf = make_twin(ps, seed + i, dt_ms=DEFAULT_DT_MS, oversample=step)
        q = asymmetry_factors(ps)
        wf.source = f"SYNTHETIC calibration twin {name} ({group}; model + camera model)"
        wf.meta.update({"regime_280ms": regimes[i], "class": group,
                        "Q_lr": float(q["Q_lr"]), "Q_ap": float(q["Q_ap"])})
        write_waveform(wf, out_dir, name, parquet=False)
    write_text_atomic(out_dir / "README.md", calibration_readme(regimes, seed))
    return dict(zip(names, regimes, strict=True))


def calibration_readme(regimes: list[str], seed: int = CALIBRATION_SEED) -> str:
    """The calibration folder's README: what the twins are and their true (Q_lr, Q_ap)."""
    from ..plane.asymmetry import asymmetry_factors

    rows = []
    for (name, (ps, group)), reg in zip(calibration_sets().items(), regimes, strict=True):
        q = asymmetry_factors(ps)
        rows.append(f"| `{name}` | {group} | {float(q['Q_lr']):.3f} | {float(q['Q_ap']):.3f} "
                    f"| {reg} |")
    table = "\n".join(rows)
    return f"""# Calibration twins — SYNTHETIC DATA, NOT MEASUREMENTS

Waveforms made by the model and the camera model of `../README.md` (256 ms, 2000 frames/s,
1 pixel rms noise, quantized to the pixel of 1.2 cm / 256 px), from parameter sets that are
not in the thesis: each is an Appendix A healthy set (H1, H2, H3) changed in one way
(`vfensemble.tuning.twins.calibration_sets`: a whole fold detuned, an anterior/posterior
gradient, one heavy segment, or a symmetric change of scale), two per class. Unlike the
thesis twins they are simulated at the tuning model's own RK4 step (0.01 ms), so only the
camera separates a twin from the model: they calibrate the region of `tune`
(`benchmarks/region_calibration.py`), not the model.

Each `<name>.json` sidecar holds the generating set (`params_absolute`), its class and true
`Q_lr`, `Q_ap` (docs/model.md §5), the seed (base {seed} + index) and the camera settings.
Regenerate with `python -c "from vfensemble.tuning.twins import generate_calibration;
generate_calibration()"`.

| twin | class | Q_lr | Q_ap | regime of a 280 ms run |
|---|---|---|---|---|
{table}
"""


FIXED_BODY_DIR = SYNTHETIC / "fixed_body"
FIXED_BODY_SEED = 2006  # Wurzbacher et al. 2006, the multi-mass model


def fixed_body_set(sid: str) -> ParameterSet:
    """Wei subject `sid` (Appendix A, default reading) with the body fixed (x_B = 0, the
    multi-mass model: k ties each cover mass to the ground; the body's values never enter)."""
    return subject(sid).replace(body="fixed")


def generate_fixed_body(out_dir: str | Path = FIXED_BODY_DIR,
                        seed: int = FIXED_BODY_SEED) -> dict[str, str]:
    """Write the fixed-body twins: `make_twin` of `fixed_body_set(ID)`
    for every subject whose fixed-body set sustains vibration (`sustains`), same camera as
    the thesis twins, seed base `seed` + subject index; and the folder's README.
    Returns subject -> regime of a 280 ms run (the non-sustaining ones are not written)."""
    out_dir = Path(out_dir)
    ids = subject_ids()
    sets = [fixed_body_set(s) for s in ids]
    ok, regimes = _write_sustaining(ids, sets, out_dir, seed, "SYNTHETIC fixed-body twin of "
                                    "Wei (2012) subject {} (multi-mass model, body fixed; "
                                    "model + camera model)")
    write_text_atomic(out_dir / "README.md", fixed_body_readme(ids, ok, regimes, seed))
    return dict(zip(ids, regimes, strict=True))


def _write_sustaining(ids: list[str], sets: list[ParameterSet], out_dir: Path, seed: int,
                      source: str | None = None) -> tuple[np.ndarray, list[str]]:
    """`make_twin` (seed + index) of every set that sustains vibration, written as
    `<ID>.csv` + `<ID>.json` with its 280 ms regime (`source`: the sidecar's source, `{}`
    the ID; None: make_twin's). Returns (sustains (S,), regimes)."""
    ok, regimes = sustains(sets)
    for i, (sid, ps) in enumerate(zip(ids, sets, strict=True)):
        if ok[i]:
            wf = make_twin(ps, seed + i)
            if source is not None:
                wf.source = source.format(sid)
            wf.meta["regime_280ms"] = regimes[i]
            write_waveform(wf, out_dir, sid, parquet=False)
    return ok, regimes


def _table_rows(ids: list[str], ok: np.ndarray, regimes: list[str]) -> str:
    return "\n".join(f"| {s} | {r} | {'`' + s + '.csv`' if o else 'not generated'} |"
                     for s, o, r in zip(ids, ok, regimes, strict=True))


def fixed_body_readme(ids: list[str], ok: np.ndarray, regimes: list[str], seed: int) -> str:
    """The fixed-body folder's README: what the twins are, which subjects have none."""
    rows = _table_rows(ids, ok, regimes)
    missing = [s for s, o in zip(ids, ok, strict=True) if not o]
    return f"""# Fixed-body twins of the Wei (2012) subjects — SYNTHETIC DATA, NOT MEASUREMENTS

Waveforms made by the model with the body fixed (x_B = 0: the multi-mass model of
Wurzbacher et al. 2006 that the thesis compares against, the same cover, `body = "fixed"`),
not by a camera: each `<ID>.csv` is Wei subject `<ID>`'s Appendix A set (default reading)
with the body fixed, through the same simulation and camera model as the thesis twins of
`../README.md` (RK4 dt {TWIN_DT_MS:g} ms at 40 kHz, {TRANSIENT_MS:g} ms onset dropped, random
start phase, {FRAME_RATE_HZ:g} frames/s, {NOISE_PX:g} pixel rms noise, quantized to
{pixel_cm():.7f} cm). They are the other model's twins for `benchmarks/body_vs_fixed.py`:
on them the model with the body fixed contains the generating set, the moving-body model
does not.

The JSON sidecar holds the generating set (`params_absolute`, `simulation.body = "fixed"`),
the seed (base {seed} + subject index) and the camera settings. Regenerate with
`python -c "from vfensemble.tuning.twins import generate_fixed_body; generate_fixed_body()"`.

| subject | regime of the 280 ms run, body fixed | file |
|---|---|---|
{rows}

Not generated: {', '.join(missing) if missing else 'none'}. With the body fixed these sets do
not sustain vibration (damped in the last 200 ms of a 280 ms run,
`vfensemble.analysis.classify_regimes`), so they have no fixed-body twin.
"""


def generate(out_dir: str | Path = SYNTHETIC_DIR, seed: int = SEED) -> dict[str, str]:
    """Write `<ID>.csv` + `<ID>.json` for every sustaining subject and the README.
    Returns subject -> regime (the non-sustaining ones are listed, not written)."""
    out_dir = Path(out_dir)
    ids = subject_ids()
    sets = [subject(s) for s in ids]
    ok, regimes = _write_sustaining(ids, sets, out_dir, seed)
    write_text_atomic(out_dir / "README.md", readme(ids, ok, regimes, seed))
    return dict(zip(ids, regimes, strict=True))


def readme(ids: list[str], ok: np.ndarray, regimes: list[str], seed: int) -> str:
    rows = _table_rows(ids, ok, regimes)
    missing = [s for s, o in zip(ids, ok, strict=True) if not o]
    why = ("every subject sustains vibration under the default reading, so every twin is "
           "shipped." if not missing else
           f"{', '.join(missing)} do not sustain vibration under the default reading (the "
           "largest peak-to-peak of the last 100 ms of a 280 ms run falls below 0.8 of the "
           "100 ms before, `vfensemble.analysis.classify_regimes`), so they have no twin.")
    return f"""# Synthetic twins of the Wei (2012) subjects — SYNTHETIC DATA, NOT MEASUREMENTS

Every file here was made by the model, not by a camera. Each `<ID>.csv` is a 256 ms
"experimental" waveform of Wei subject `<ID>` (Appendix A, default reading of docs/model.md:
errata on, c = value × nominal k, ζ2 = 0.2, aero global), produced by
`vfensemble.tuning.twins.make_twin` and a camera model:

1. simulate the subject from the thesis' initial condition (RK4, dt {TWIN_DT_MS:g} ms, the
   step they were generated with, `twins.TWIN_DT_MS`; the tuning model runs at
   `simulate.DEFAULT_DT_MS`) at 40 kHz;
2. drop the first {TRANSIENT_MS:g} ms (onset), then start at a random phase (uniform over one
   period, seeded);
3. sample at {FRAME_RATE_HZ:g} frames/s, 512 frames;
4. add Gaussian noise of {NOISE_PX:g} pixel rms and quantize to the pixel of a
   {PIXELS}-pixel glottal length of {GLOTTAL_LENGTH_CM} cm ({pixel_cm():.7f} cm per pixel);
5. write in cm (`units: cm`), channels left_ventral..right_dorsal, right fold positive.

The JSON sidecar of each file says `"synthetic": true` and holds the generating parameter
set (`params_absolute`, g/cm/ms), the seed (base seed {seed} + subject index), the start
offset and the camera settings.

Regenerate with `python -m vfensemble.tuning.twins` (bitwise repeatable on a CPU).

| subject | regime of the 280 ms run | file |
|---|---|---|
{rows}

Which subjects are missing: {why}
"""


if __name__ == "__main__":
    out = generate(sys.argv[1] if len(sys.argv) > 1 else SYNTHETIC_DIR)
    for sid, reg in out.items():
        print(sid, reg)
