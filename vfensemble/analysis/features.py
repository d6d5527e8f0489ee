"""`analyze`: the feature table of one waveform set.

Per channel: first-harmonic frequency, its uncertainty, amplitude and phase (interpolated
FFT, thesis eqs. 5.1-5.4) and h (thesis eq. 4.6); per segment: cycle metrics (cycles.py);
the regime and the left/right ratio of the window (regimes.py). Amplitudes are in the
waveform's units: the keys are `amplitude_<units>` and `h_<units>` (`amplitude_cm`,
`h_cm` for the usual cm files).

f0 uncertainty [choice]: in quadrature, the difference between the rectangular and Hann
estimates (dominated by the negative-frequency image bias of the one in use) and the
relative standard error of the mean period (regression of the closure instants on the
cycle index) times f0.

Short clips: a window holding fewer than `MIN_FFT_CYCLES` (3) cycles
(a real 30-frame clip at 4000 fps holds 1.5-3) cannot resolve its first harmonic by an FFT.
There f0 and its 1-σ uncertainty come from the short-clip fit (f0.py) per channel and of
the total glottal gap, the cycle metrics are computed over the complete cycles the clip
holds, and what cannot be computed is null in features.json with its reason under
`unavailable`: amplitude and phase (FFT features), the left/right phase and amplitude
ratio, the regime (it needs `regimes.MIN_CYCLES` cycles), the noise floor (it needs
`NOISE_MIN_SAMPLES` samples), and the cycle metrics when the clip holds no complete cycle.
A constant channel (an edge that does not move, or one the segmentation held on the glottal
axis) has no f0: its values are null with that reason.

How many cycles a short clip holds decides what its f0 can be (a 30-frame clip of a low
voice may hold less than one): counted on the total glottal gap, a clip of fewer than
`ONE_CYCLE` (1) cycle has no f0 (its period is longer than the clip; `unavailable` gives the
bound), one of 1 to `MIN_FIT_CYCLES` (1.25) cycles gets f0 with a flag (below 1.25 the
short-clip fit can be biased by more than 5 %); a channel whose own fit holds fewer than
1.25 cycles has its f0 null with that reason, and the other channels keep theirs.

Channel agreement (short clips, and clips of 3 to `regimes.MIN_CYCLES` (4) cycles that the
FFT resolves: where no regime tells whether the channels vibrate together; the regime of
such a clip is unavailable): a channel's f0 (its short-clip fit, or its FFT line) is
compared with the glottal gap's (the same estimate of the total gap); one that differs by more than
`AGREEMENT_TOLERANCE` (5 %) is flagged as half, double or disagreeing, its f0 is null in the
table (the fitted value stays under `agreement`), and so is a medial left/right pair whose
f0 differ by more than 5 % of the gap's (flagged; a real left/right frequency difference
and a segmentation fault look alike on 1-3 cycles). Flags are one line each under `flags`.
When no edge's own fit (not even one too short to be a measurement) lands within 5 % of the
gap's f0, the gap's fit follows noise, not the folds (a glottis that barely moves): f0 is
null with that reason.
Every error names the file that was passed (`Waveform.path`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..waveform import Waveform
from .cycles import cycle_metrics
from .f0 import short_clip_f0
from .regimes import MIN_CYCLES, MIN_SAMPLES, UNAVAILABLE, classify_regimes
from .spectra import amplitude_spectrum, interpolated_fft

MIN_FFT_CYCLES = 3.0  # the interpolated FFT's own limit (spectra.interpolated_fft)
MIN_FIT_CYCLES = 1.25  # below, the short-clip fit is biased by more than 5 % (f0.py)
ONE_CYCLE = 1.0  # below, the clip is shorter than the period it would measure
AGREEMENT_TOLERANCE = 0.05  # relative f0 difference from the gap's that is flagged
DIVERGED_BEYOND = {"cm": 10.0, "mm": 100.0}  # |edge| of a blown-up simulation, per unit
NOISE_MIN_SAMPLES = 128  # below, the periodogram's bins are mostly the vibration's lines


def analysis_window(wf: Waveform, window_ms: float | None = None,
                    n_fft: int | None = None) -> slice:
    """The analysed samples: the last `window_ms` (steady state), else the last `n_fft`
    samples, else the whole file."""
    n = wf.data.shape[0]
    if window_ms is not None:
        if not np.isfinite(window_ms) or window_ms <= 0:
            raise ValueError(f"--window-ms {window_ms}: need a positive number of ms")
        length = int(round(window_ms * wf.fs_hz / 1000.0))
        if length < 4 or length > n:
            raise ValueError(f"--window-ms {window_ms:g} gives {length} samples; the file has "
                             f"{n} ({1e3 * n / wf.fs_hz:.6g} ms)")
    elif n_fft is not None:
        length = min(n, int(n_fft))
    else:
        length = n
    if n_fft is not None and length > n_fft:
        raise ValueError(f"the window ({length} samples) is longer than --fft-points {n_fft}")
    return slice(n - length, n)


def _num(v: float) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None


def _regression_se(b: np.ndarray) -> float:
    """Relative standard error of the mean period from the closure instants `b`."""
    if len(b) < 3:
        return float("nan")
    # Regression of the closure instants on the cycle index (integer-sample closures: the
    # residual carries the quantisation).
    j = np.arange(len(b), dtype=float)
    slope, icpt = np.polyfit(j, b.astype(float), 1)
    resid = b - (slope * j + icpt)
    se = np.sqrt(np.sum(resid**2) / max(len(b) - 2, 1) / np.sum((j - j.mean()) ** 2))
    return float(se / slope)


def analyze(wf: Waveform, *, window_ms: float | None = None, n_fft: int | None = None,
            window: str = "rect", fmin_hz: float = 50.0, closed_fraction: float = 0.02
            ) -> dict[str, Any]:
    """The feature table of one waveform: what `vfensemble analyze` writes as features.json.

    Per channel the first harmonic by the interpolated FFT (docs/model.md, eqs. 5.1-5.4) or,
    on a short clip, by the short-clip fit; per segment the cycle metrics; for the window
    the regime and the left/right ratio (module docstring).

    Args:
        wf: The waveform (cm, mm or px; amplitudes come out in its units).
        window_ms: Analyse only the last `window_ms` (the steady state); None: see `n_fft`.
        n_fft: FFT length; without `window_ms` the last `n_fft` samples are analysed, a
            shorter window is zero-padded. None: the whole file, unpadded.
        window: "rect" (the thesis' scheme) or "hann".
        fmin_hz: Lowest fundamental searched (Hz).
        closed_fraction: A segment counts as closed where its gap is below this fraction
            of its largest gap (cycle metrics).

    Returns:
        A JSON-ready mapping: `source`, `file`, `fs_hz`, `units`, `window`, `short_clip`,
        `f0_hz` and `f0_uncertainty_hz` (of the whole glottis), `f0_method`, `channels`
        (per channel: f0, its uncertainty, amplitude, phase, h), `noise_<units>`,
        `segments` (per segment: cycle metrics), `cycles`, `regime`, `period`,
        `lr_ratio`, `unavailable` (feature -> why it could not be computed; those
        features are None; a channel's f0 is `<channel>.f0_hz`), `agreement` (short clips:
        each channel's fitted f0 and its status against the gap's, the medial left/right
        pair; None otherwise) and `flags` (one line each). Keys starting with "_" hold
        arrays for the recording (window slice, spectra, cycle boundaries) and are not part
        of features.json.

    Raises:
        WaveformError: A window that does not fit the file, or a waveform whose every
            channel is constant, naming the file.
    """
    from ..errors import WaveformError

    name = wf.path or wf.source
    try:
        sl = analysis_window(wf, window_ms, n_fft)
    except ValueError as exc:
        raise WaveformError(f"{name}: {exc}") from None
    x = wf.data[sl]
    fs = wf.fs_hz
    n_s = x.shape[0]
    u = wf.units
    constant = np.ptp(x, axis=0) <= 1e-12 * np.maximum(np.abs(x).max(axis=0), 1e-300)
    if np.all(constant):
        raise WaveformError(f"{name}: every column is constant over the window "
                            f"({n_s} samples): nothing vibrates")
    h_rect = interpolated_fft(x, fs, n_fft=n_fft, window=window, fmin_hz=fmin_hz, axis=0)
    other = "hann" if window == "rect" else "rect"
    h_alt = interpolated_fft(x, fs, n_fft=n_fft, window=other, fmin_hz=fmin_hz, axis=0)
    n_seg = len(wf.channels) // 2
    total_gap = x[:, n_seg:].sum(axis=1) - x[:, :n_seg].sum(axis=1)
    # A window that cannot hold 3 cycles of fmin_hz may be a short clip: the short-clip fit
    # (cheap on such windows) decides; longer windows keep the FFT's own verdict.
    short = bool(np.any(h_rect.too_short[~constant]))
    fmax = 0.45 * fs
    if short or n_s < MIN_FFT_CYCLES * fs / fmin_hz:
        f_gap, u_gap = short_clip_f0(total_gap, fs, fmin_hz=min(fmin_hz, 0.25 * fs),
                                     fmax_hz=fmax)
        short = short or not (f_gap * n_s / fs >= MIN_FFT_CYCLES)
    # The regime is a steady-state property: judge it on the last 256 ms of the window at
    # most, as `simulate`'s summary does, so that a start transient does not make a limit
    # cycle look irregular. Divergence is a simulation's blow-up (beyond 10 cm, or 100 mm); an
    # edge measured in pixels has no such bound.
    tail = x[-max(MIN_SAMPLES, min(n_s, int(round(0.256 * fs)))):]
    reg = classify_regimes(tail[None], fs, max_abs=DIVERGED_BEYOND.get(u, np.inf))
    unavailable: dict[str, str] = {}
    channels: dict[str, dict[str, float | None]] = {}
    flags: list[str] = []
    agreement: dict[str, Any] | None = None
    few_cycles = short
    if short:
        duration_ms = 1e3 * n_s / fs
        gap_cycles = f_gap * n_s / fs if np.isfinite(f_gap) else 0.0
        clip = (f"{n_s} samples ({duration_ms:.4g} ms) hold {gap_cycles:.2f} cycles "
                f"of f0 ≈ {f_gap:.4g} Hz, fewer than {MIN_FFT_CYCLES:g}")
        f_ch, u_ch = short_clip_f0(x.T, fs, fmin_hz=min(fmin_hz, 0.25 * fs), fmax_hz=fmax)
        cm = cycle_metrics(x, fs, wf.channels, f0_hz=f_gap, closed_fraction=closed_fraction,
                           n_fft=n_fft, window=window, fmin_hz=fmin_hz)
        for k in (f"amplitude_{u}", "phase_rad", "phase_lr_deg", "amplitude_ratio_lr"):
            unavailable[k] = f"FFT feature: {clip} (interpolated FFT needs {MIN_FFT_CYCLES:g})"
        for i, ch in enumerate(wf.channels):
            channels[ch] = {"f0_hz": _num(f_ch[i]), "f0_uncertainty_hz": _num(u_ch[i]),
                            f"amplitude_{u}": None, "phase_rad": None, f"h_{u}": _num(cm.h[ch])}
        f0, f0_unc = float(f_gap), float(u_gap)
        f0_method = "short-clip harmonic fit of the total glottal gap (f0.py)"
        if gap_cycles < ONE_CYCLE:
            unavailable["f0_hz"] = (
                f"the {duration_ms:.4g} ms clip holds less than one cycle of the total "
                f"glottal gap (best fit {f_gap:.4g} Hz, {gap_cycles:.2f} cycles): its period "
                f"is longer than the clip, so f0 is below about {1e3 / duration_ms:.4g} Hz "
                "and cannot be measured")
            f0 = f0_unc = float("nan")
        elif gap_cycles < MIN_FIT_CYCLES:
            flags.append(f"f0: the clip holds {gap_cycles:.2f} cycles of the glottal gap, "
                         f"fewer than {MIN_FIT_CYCLES:g}: the short-clip fit may be biased by "
                         "more than 5 %")
        agreement = _channel_agreement(wf.channels, channels, f0, f_ch, n_s, fs, constant,
                                       unavailable, flags)
        fits = [e["f0_fit_hz"] for e in agreement["channels"].values()]
        if np.isfinite(f0) and len(fits) >= 2 and not agreement["confirmed"]:
            # No edge vibrates at the gap's frequency: the gap's fit follows noise (a glottis
            # that barely moves, or a segmentation that jitters), not the folds.
            unavailable["f0_hz"] = (
                f"no edge's own fit agrees with the glottal gap's {f0:.4g} Hz within "
                f"{100 * AGREEMENT_TOLERANCE:g} % (they give {min(fits):.4g}-{max(fits):.4g} "
                "Hz): the gap's fit is not a measurement of the folds' vibration")
            f0 = f0_unc = float("nan")
    else:
        cm = cycle_metrics(x, fs, wf.channels, closed_fraction=closed_fraction, n_fft=n_fft,
                           window=window, fmin_hz=fmin_hz)
        rel_se = _regression_se(cm.boundaries)
        for i, ch in enumerate(wf.channels):
            f_i = float(h_rect.f0_hz[i])
            unc = float(np.hypot(f_i - float(h_alt.f0_hz[i]), f_i * rel_se))
            channels[ch] = {"f0_hz": _num(f_i), "f0_uncertainty_hz": _num(unc),
                            f"amplitude_{u}": _num(h_rect.a0[i]),
                            "phase_rad": _num(h_rect.phi0[i]), f"h_{u}": _num(cm.h[ch])}
        f0 = float(np.median(h_rect.f0_hz[~constant]))
        f0_unc = float(np.median([channels[c]["f0_uncertainty_hz"] or np.nan
                                  for c, k in zip(wf.channels, constant, strict=True) if not k]))
        f0_method = f"interpolated FFT ({window}), median over the channels"
        # 3 to 4 cycles (a 30-frame clip of a high voice): the FFT resolves each line, but
        # no regime can be judged (not even damping: a third of the window is about one
        # cycle, whose peak-to-peak depends on its phase), so the regime is unavailable and
        # each channel's f0 is held against the gap's as on a short clip.
        few_cycles = bool(reg.code[0] == UNAVAILABLE or f0 * n_s / fs < MIN_CYCLES)
        if few_cycles:
            f_gap = float(interpolated_fft(total_gap, fs, n_fft=n_fft, window=window,
                                           fmin_hz=fmin_hz).f0_hz)
            agreement = _channel_agreement(wf.channels, channels, f_gap, h_rect.f0_hz, n_s,
                                           fs, constant, unavailable, flags,
                                           reference=f"interpolated FFT ({window}) of the "
                                                     "total glottal gap")
    for i in np.flatnonzero(constant):
        ch = wf.channels[i]
        channels[ch] = {k: None for k in channels[ch]}
        unavailable[ch] = (f"column {ch} is constant over the window "
                           f"({float(x[0, i]):g} {u}): no vibration to measure")
    b = cm.boundaries
    segments = {}
    for seg, vals in cm.segments.items():
        segments[seg] = {k: (v if isinstance(v, int) else _num(v)) for k, v in vals.items()}
        if short:
            segments[seg]["phase_lr_deg"] = segments[seg]["amplitude_ratio_lr"] = None
    if short and "f0_hz" in unavailable:
        # Cycles are delimited with the gap's f0: without it there is no cycle to measure.
        b = b[:0]
        segments = {seg: {k: (0 if k == "cycles" else None) for k in vals}
                    for seg, vals in segments.items()}
    for i in np.flatnonzero(constant):  # a segment with an immobile edge has no cycle metrics
        seg = wf.channels[i].split("_", 1)[1]
        segments[seg] = {k: (0 if k == "cycles" else None) for k in segments[seg]}
    n_cycles = int(max(len(b) - 1, 0))
    if n_cycles == 0:
        unavailable["cycle_metrics"] = (f"fewer than two glottal closures (minima of the total "
                                        f"gap) inside the {1e3 * n_s / fs:.4g} ms window: no "
                                        "complete cycle")
    regime, period, lr = str(reg.regime[0]), int(reg.period[0]), str(reg.lr_ratio[0])
    noise = [_num(v) for v in reg.noise[0]]
    if n_s < NOISE_MIN_SAMPLES:
        noise = [None] * len(noise)
        unavailable[f"noise_{u}"] = (f"a noise floor needs a periodogram of at least "
                                     f"{NOISE_MIN_SAMPLES} samples; the window has {n_s}")
    if short or few_cycles:
        regime = period = lr = None
        unavailable["regime"] = (f"needs at least {MIN_CYCLES} complete cycles; the window "
                                 f"holds {n_cycles}")
    freq, amp, _ = amplitude_spectrum(x, fs, n_fft=n_fft, window=window, axis=0)
    return {
        "source": wf.source, "file": wf.path, "fs_hz": fs, "units": u,
        "window": {"start_ms": float(wf.time_ms[sl.start]), "samples": int(n_s),
                   "duration_ms": 1e3 * n_s / fs, "fft_points": int(h_rect.n_fft),
                   "window": window, "fmin_hz": fmin_hz},
        "short_clip": short,
        "f0_hz": _num(f0), "f0_uncertainty_hz": _num(f0_unc), "f0_method": f0_method,
        "channels": channels,
        f"noise_{u}": dict(zip(wf.channels, noise, strict=True)),
        "segments": segments,
        "cycles": n_cycles,
        "regime": regime, "period": period, "lr_ratio": lr,
        "unavailable": unavailable,
        "agreement": agreement,
        "flags": flags,
        "_slice": sl, "_freq_hz": freq, "_amplitude": amp, "_boundaries": b,
    }


def _relation(ratio: float, tol: float) -> str:
    """`agrees`, `half`, `double` or `disagrees`: a channel's f0 over the reference's."""
    if abs(ratio - 1.0) <= tol:
        return "agrees"
    if abs(2.0 * ratio - 1.0) <= tol:
        return "half"
    if abs(0.5 * ratio - 1.0) <= tol:
        return "double"
    return "disagrees"


def _channel_agreement(names: list[str], channels: dict[str, dict[str, float | None]],
                       f_ref: float, f_fit: np.ndarray, n_s: int, fs: float,
                       constant: np.ndarray, unavailable: dict[str, str], flags: list[str],
                       tol: float = AGREEMENT_TOLERANCE,
                       reference: str = "short-clip fit of the total glottal gap"
                       ) -> dict[str, Any]:
    """Each channel's f0 `f_fit` (its short-clip fit, or its FFT line on a clip of 3 to
    `MIN_CYCLES` cycles) against the gap's `f_ref` (by `reference`; module docstring). Nulls
    the f0 of a channel that holds fewer than MIN_FIT_CYCLES or disagrees, with its reason in
    `unavailable`, appends the flags, and returns the `agreement` record."""
    duration_ms = 1e3 * n_s / fs
    per: dict[str, dict[str, Any]] = {}
    for i, ch in enumerate(names):
        f = float(f_fit[i])
        if constant[i] or not np.isfinite(f):
            continue  # a constant channel has its own reason
        cycles = f * n_s / fs
        entry: dict[str, Any] = {"f0_fit_hz": f, "cycles": cycles}
        per[ch] = entry
        # Half or double the gap's f0 says more than "too short": the relation comes first.
        status = _relation(f / f_ref, tol) if np.isfinite(f_ref) else "no reference"
        if np.isfinite(f_ref):
            entry["ratio_to_gap"] = f / f_ref
        if status in ("half", "double", "disagrees"):
            what = (f"{status} the glottal gap's" if status in ("half", "double")
                    else f"{100 * abs(f / f_ref - 1):.0f} % from the glottal gap's")
            flags.append(f"{ch}: f0 {f:.4g} Hz is {what} {f_ref:.4g} Hz (tolerance "
                         f"{100 * tol:g} %): not a measurement of the clip's f0")
            unavailable[f"{ch}.f0_hz"] = (f"disagrees with the glottal gap: {f:.4g} Hz "
                                          f"against {f_ref:.4g} Hz ({status})")
            channels[ch]["f0_hz"] = channels[ch]["f0_uncertainty_hz"] = None
        elif cycles < MIN_FIT_CYCLES:
            status = "too short"
            unavailable[f"{ch}.f0_hz"] = (
                f"column {ch}, rows 1-{n_s}: fewer than {MIN_FIT_CYCLES:g} cycles (f0 ≈ "
                f"{f:.4g} Hz over {duration_ms:.4g} ms): the short-clip fit is biased by more "
                "than 5 % there")
            channels[ch]["f0_hz"] = channels[ch]["f0_uncertainty_hz"] = None
        entry["status"] = status
    medial: dict[str, Any] | None = None
    left, right = per.get("left_medial"), per.get("right_medial")
    # Only a pair that each agree with the gap: a flagged channel has its own flag already.
    if left and right and left["status"] == right["status"] == "agrees":
        diff = abs(left["f0_fit_hz"] - right["f0_fit_hz"]) / f_ref
        medial = {"left_hz": left["f0_fit_hz"], "right_hz": right["f0_fit_hz"],
                  "difference_of_gap": diff, "agrees": bool(diff <= tol)}
        if diff > tol:
            flags.append(f"medial: left {left['f0_fit_hz']:.4g} Hz and right "
                         f"{right['f0_fit_hz']:.4g} Hz differ by {100 * diff:.0f} % of the "
                         f"gap's f0 (tolerance {100 * tol:g} %): a left/right frequency "
                         "difference or a segmentation fault, which 1-3 cycles cannot tell "
                         "apart")
    # The gap's f0 is confirmed when some edge's own fit (even one too short to be a
    # measurement by itself) lands within the tolerance of it.
    confirmed = any(abs(e["f0_fit_hz"] / f_ref - 1.0) <= tol for e in per.values()
                    ) if np.isfinite(f_ref) else False
    return {"reference": reference, "reference_hz": _num(f_ref),
            "tolerance": tol, "confirmed": confirmed, "channels": per,
            "medial_left_right": medial}


def summary_line(features: dict[str, Any], path: str) -> str:
    """The one-line summary `analyze` prints; on a short clip a second line says what the
    clip can and cannot support."""
    f = features
    f0 = f"{f['f0_hz']:.4f}" if f["f0_hz"] is not None else "unavailable"
    unc = f" ± {f['f0_uncertainty_hz']:.2g}" if f["f0_uncertainty_hz"] is not None else ""
    regime = (f"regime {f['regime']} (period {f['period']}), left:right {f['lr_ratio']}"
              if f["regime"] is not None else "regime unavailable")
    hz = " Hz" if f["f0_hz"] is not None else ""
    line = (f"{path}: {regime}, f0 {f0}{unc}{hz}, {f['cycles']} cycles, units {f['units']}")
    if f["short_clip"]:
        gone = [k for k in f["unavailable"] if k != "regime"]
        line += (f"\nshort clip ({f['window']['samples']} samples, "
                 f"{f['window']['duration_ms']:.4g} ms): f0 by the short-clip fit with its "
                 f"uncertainty, cycle metrics over the {f['cycles']} complete cycle(s); "
                 f"unavailable: {', '.join(gone)}, regime (reasons in features.json)")
        if "f0_hz" in f["unavailable"]:
            line += f"\nf0 unavailable: {f['unavailable']['f0_hz']}"
    for flag in f.get("flags", []):
        line += f"\nflag: {flag}"
    return line


def public(features: dict[str, Any]) -> dict[str, Any]:
    """The features without the private arrays (what features.json holds)."""
    return {k: v for k, v in features.items() if not k.startswith("_")}


def feature_rows(features: dict[str, Any]) -> tuple[list[str], list[list[Any]]]:
    """One row per channel (with its segment's metrics): the printed and CSV table."""
    u = features["units"]
    header = ["channel", "f0_hz", "f0_uncertainty_hz", f"amplitude_{u}", "phase_rad", f"h_{u}",
              "phase_lr_deg", "open_quotient", "closed_quotient", "asi", "pai"]
    rows = []
    for name, ch in features["channels"].items():
        seg = features["segments"].get(name.split("_", 1)[1], {})
        rows.append([name] + [_nan(ch[k]) for k in header[1:6]]
                    + [_nan(seg.get(k)) for k in header[6:]])
    return header, rows


def _nan(v: Any) -> Any:
    return float("nan") if v is None else v
