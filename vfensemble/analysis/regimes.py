"""Vibration regimes of every member of an ensemble.

Input: the tail window of a simulation, edges (members, samples, channels) with the
project's channel order (left fold first). Everything is numpy, vectorized over members and
channels, and processed in chunks of members to bound memory. Per member the result is one
of `REGIMES` (diverged, damped, periodic, subharmonic, quasiperiodic, irregular) or
`unavailable`; the rules in order (divergence, the one `sustained` rule, a Poincaré section
that allows for camera noise, spectral confirmation of subharmonics, left/right locking),
their thresholds and their measured limits: docs/analysis.md, "Vibration regimes".
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from math import gcd

import numpy as np

from .noise import noise_floor_spectrum, periodic_residual, whiteness
from .spectra import amplitude_spectrum

REGIMES = ("diverged", "damped", "periodic", "subharmonic", "quasiperiodic", "irregular")
DIVERGED, DAMPED, PERIODIC, SUBHARMONIC, QUASIPERIODIC, IRREGULAR = range(6)
UNAVAILABLE = -1  # too short to judge; `Regimes.regime` names it "unavailable"
MIN_SAMPLES = 16
MIN_CYCLES = 4  # a period 1 needs 2k + 2 cycles in the Poincaré test
F_MIN_HZ = 50.0  # the lowest f0 of interest (the interpolated FFT's default fmin_hz)
SUSTAIN_RATIO = 0.8
SUSTAIN_FLOOR = 1e-4
NOISE_Z = 4.5  # noise standard deviations a tolerance allows (max over ~300 differences)
WHITE_MIN = 0.5  # `noise.whiteness` of camera noise ≈ 1, of an orbit's continuum 0.2-0.3
NOISE_PTP = 4.0  # a vibration needs this many noise σ of (noise-removed) peak-to-peak
_NAMES = np.asarray(REGIMES + ("unavailable",))

# Candidate ratios p:q, simplest first (ordered by p + q, then p).
_RATIOS = sorted({(p // gcd(p, q), q // gcd(p, q)) for p in range(1, 9) for q in range(1, 9)},
                 key=lambda r: (r[0] + r[1], r[0]))


@dataclass(frozen=True)
class Regimes:
    """Per-member regime arrays (members,); `regime` holds the names of `code`."""

    code: np.ndarray
    period: np.ndarray
    lr_p: np.ndarray
    lr_q: np.ndarray
    f_left_hz: np.ndarray
    f_right_hz: np.ndarray
    ptp_last: np.ndarray
    ptp_ratio: np.ndarray
    line_fraction: np.ndarray
    subharmonic_ratio: np.ndarray
    noise: np.ndarray  # (members, channels) σ of the measurement noise, edge units
    periodic_excess: np.ndarray  # the periodic fit's excess ratio; NaN where not needed

    @property
    def regime(self) -> np.ndarray:
        return _NAMES[self.code]

    @property
    def lr_ratio(self) -> np.ndarray:
        """"p:q", "unlocked", or "" where the member does not vibrate."""
        out = np.empty(self.code.shape, dtype=object)
        for i, (p, q, c) in enumerate(zip(self.lr_p, self.lr_q, self.code, strict=True)):
            out[i] = ("" if c in (DIVERGED, DAMPED, UNAVAILABLE)
                      else (f"{p}:{q}" if p > 0 else "unlocked"))
        return out

    def counts(self) -> dict[str, int]:
        return {name: int(np.sum(self.code == i)) for i, name in enumerate(REGIMES)}


def _cycles(z: np.ndarray, ptp: np.ndarray, hysteresis: float
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Poincaré section of rows `z` (R, S) (mean removed).

    Returns the cycle maxima (R, J) and durations (R, J) in samples (NaN-padded), the number
    of complete cycles (R,) and the first and last crossing times (R, 2) in samples.
    """
    r, s = z.shape
    low = -hysteresis * ptp[:, None]
    # Up: z[n-1] < 0 <= z[n]; down: z[n-1] >= low > z[n] (never at the same n: low < 0).
    # From one comparison per sample each (z is finite).
    neg, below = z < 0, z < low
    up = neg[:, :-1] & ~neg[:, 1:]       # event at n = index + 1
    # The events are sparse (two per cycle): judge them as a list, not sample by sample.
    # A crossing is valid when the last event before it in its row was a "down"
    # (hysteresis).
    er, ec = np.nonzero(up | (below[:, 1:] & ~below[:, :-1]))
    is_up = up[er, ec]
    after_down = np.zeros(er.shape, dtype=bool)
    after_down[1:] = (er[1:] == er[:-1]) & ~is_up[:-1]
    valid = is_up & after_down
    rows, cols = er[valid], ec[valid] + 1
    z0, z1 = z[rows, cols - 1], z[rows, cols]
    t_cross = cols - 1 + (-z0) / np.where(z1 > z0, z1 - z0, 1.0)
    # Refined maxima: parabola through local maxima; elsewhere the sample itself. Local
    # maxima are sparse too: refine only those.
    zc, zl, zr = z[:, 1:-1], z[:, :-2], z[:, 2:]
    rising = np.diff(z, axis=1) > 0  # z[n+1] > z[n] exactly when their difference is > 0
    mr, mc = np.nonzero(rising[:, :-1] & ~rising[:, 1:])  # zc > zl and zc >= zr
    c_, l_, r_ = zc[mr, mc], zl[mr, mc], zr[mr, mc]
    den = l_ - 2.0 * c_ + r_
    concave = den < 0
    vals = z.copy()
    vals[mr[concave], mc[concave] + 1] = (c_[concave] - 0.125 * (r_[concave] - l_[concave]) ** 2
                                          / den[concave])
    flat = vals.ravel()
    starts = rows * s + cols
    if starts.size == 0:
        nan = np.full((r, 1), np.nan)
        return nan, nan, np.zeros(r, np.int64), np.full((r, 2), np.nan)
    seg_max = np.maximum.reduceat(flat, starts)
    same_row = np.append(rows[1:] == rows[:-1], False)
    dur = np.append(np.diff(t_cross), np.nan)
    # Pack complete cycles (a crossing followed by one in the same row) per row.
    rows_c = rows[same_row]
    rank = np.arange(rows_c.size) - np.searchsorted(rows_c, rows_c, side="left")
    n_cyc = np.bincount(rows_c, minlength=r)
    j = int(n_cyc.max()) if n_cyc.size else 0
    vmax = np.full((r, max(j, 1)), np.nan)
    tdur = np.full((r, max(j, 1)), np.nan)
    vmax[rows_c, rank] = seg_max[same_row]
    tdur[rows_c, rank] = dur[same_row]
    first = np.full(r, np.nan)
    lastc = np.full(r, np.nan)
    first_idx = np.searchsorted(rows, np.arange(r), side="left")
    last_idx = np.searchsorted(rows, np.arange(r), side="right") - 1
    has = last_idx >= first_idx
    first[has] = t_cross[first_idx[has]]
    lastc[has] = t_cross[last_idx[has]]
    return vmax, tdur, n_cyc, np.stack([first, lastc], axis=1)


def _period(vmax: np.ndarray, tdur: np.ndarray, n_cyc: np.ndarray, tol_v: np.ndarray,
            tol_t: np.ndarray, max_period: int) -> np.ndarray:
    """Smallest k ≤ max_period for which maxima and durations repeat after k cycles within
    the absolute tolerances `tol_v` (R,) and `tol_t` (R,) in samples; 0: none."""
    r = vmax.shape[0]
    period = np.zeros(r, dtype=np.int64)
    for k in range(max_period, 0, -1):
        if vmax.shape[1] <= k:
            continue
        dv = np.abs(vmax[:, k:] - vmax[:, :-k])
        dt = np.abs(tdur[:, k:] - tdur[:, :-k])
        ok_v = np.nanmax(np.where(np.isfinite(dv), dv, -np.inf), axis=1) <= tol_v
        ok_t = np.nanmax(np.where(np.isfinite(dt), dt, -np.inf), axis=1) <= tol_t
        enough = n_cyc >= 2 * k + 2
        period = np.where(ok_v & ok_t & enough, k, period)
    return period


def _ratio(f_l: np.ndarray, f_r: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Simplest p:q (p, q ≤ 8) with |f_L/f_R − p/q| ≤ tol·p/q; (0, 0) when none."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = f_l / f_r
    cand = np.array([p / q for p, q in _RATIOS])
    match = np.abs(ratio[:, None] / cand - 1.0) <= tol
    match &= np.isfinite(ratio)[:, None]
    idx = np.argmax(match, axis=1)
    found = match[np.arange(len(ratio)), idx]
    pq = np.array(_RATIOS)[idx]
    return np.where(found, pq[:, 0], 0), np.where(found, pq[:, 1], 0)


def _spectral(spec: np.ndarray, n: int, fs_hz: float, f_cycle: np.ndarray,
              period: np.ndarray, sigma: np.ndarray, n_peaks: int = 24
              ) -> tuple[np.ndarray, np.ndarray]:
    """Line fraction of the power and the strongest subharmonic/fundamental amplitude ratio
    (0 where the subharmonic line does not stand `NOISE_Z` noise amplitudes above the noise
    of σ `sigma` (R,)), from the Hann spectra `spec` (R, n // 2 + 1) of windows of `n`
    samples (`noise.noise_floor_spectrum`: mean removed, `spectra.amplitude_spectrum`'s
    convention)."""
    w = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)
    f = np.fft.rfftfreq(n, 1.0 / fs_hz)
    amp = 2.0 * np.abs(spec) / w.sum()
    noise_amp = 2.0 * sigma * np.sqrt(np.sum(w * w)) / np.sum(w)  # rms amplitude per bin
    p = amp**2
    p[:, :3] = 0.0  # DC and drift (the Hann main lobe is ±2 bins)
    total = p.sum(axis=1)
    is_pk = np.zeros_like(p, dtype=bool)
    is_pk[:, 1:-1] = (p[:, 1:-1] > p[:, :-2]) & (p[:, 1:-1] >= p[:, 2:])
    pk_pow = np.where(is_pk, p, 0.0)
    n_top = min(n_peaks, p.shape[1])
    top = np.argpartition(-pk_pow, n_top - 1, axis=1)[:, :n_top]
    in_line = np.zeros_like(p, dtype=bool)
    rows = np.arange(p.shape[0])[:, None]
    for off in range(-2, 3):
        in_line[rows, np.clip(top + off, 0, p.shape[1] - 1)] = True
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(total > 0, (p * in_line).sum(axis=1) / total, 0.0)
    # Subharmonic lines j f_c / k, j = 1..k−1, against the line at f_c (max over ±1 bin).
    df = f[1] - f[0]

    def line(freq: np.ndarray) -> np.ndarray:
        k = np.rint(np.nan_to_num(freq) / df).astype(np.int64)
        k = np.clip(k, 1, amp.shape[1] - 2)
        return np.max(np.stack([amp[np.arange(len(k)), k + o] for o in (-1, 0, 1)]), axis=0)

    a_c = line(f_cycle)
    sub = np.zeros(len(spec))
    for kp in range(2, int(period.max(initial=1)) + 1):
        sel = period == kp
        if not np.any(sel):
            continue
        for j in range(1, kp):
            sub = np.where(sel, np.maximum(sub, line(f_cycle * j / kp)), sub)
    sub = np.where(sub > NOISE_Z * noise_amp, sub, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        sub_ratio = np.where(a_c > 0, sub / a_c, 0.0)
    return frac, sub_ratio


def _noise_removed_ptp(x: np.ndarray, sigma: np.ndarray | None, axis: int = -2
                       ) -> np.ndarray:
    """Peak-to-peak (..., channels) of `x` (..., samples, channels), each scaled by the part
    of its rms that is not noise of σ `sigma` (..., channels), √(1 − σ²/variance). `axis`
    is that of the samples (-1 for channel-major `x` (..., channels, samples))."""
    ptp = np.ptp(x, axis=axis)
    if sigma is None:
        return ptp
    var = np.var(x, axis=axis)
    with np.errstate(divide="ignore", invalid="ignore"):
        keep = np.sqrt(np.clip(1.0 - sigma**2 / var, 0.0, 1.0))
    return np.where(var > 0, ptp * keep, 0.0)


def _thirds(x: np.ndarray, noise: np.ndarray | None, axis: int = -2
            ) -> tuple[np.ndarray, np.ndarray]:
    """Largest-channel noise-removed peak-to-peak of the middle and last thirds (...,);
    `axis` as in `_noise_removed_ptp`."""
    axis = axis % x.ndim
    s = x.shape[axis]
    third = s // 3

    def window(a: int, b: int) -> np.ndarray:
        return x[(slice(None),) * axis + (slice(a, b),)]

    mid = _noise_removed_ptp(window(s - 2 * third, s - third), noise, axis).max(axis=-1)
    last = _noise_removed_ptp(window(s - third, s), noise, axis).max(axis=-1)
    return mid, last


def sustained(edges: np.ndarray, diverged: np.ndarray | None = None, *,
              noise: np.ndarray | None = None, ratio: float = SUSTAIN_RATIO,
              floor: float = SUSTAIN_FLOOR) -> np.ndarray:
    """Whether vibration is sustained over the window: (...,) bool for `edges`
    (..., samples, channels) (one member, or members first; for one channel at a time pass
    (..., samples, 1)). The project's one definition of it.

    Sustained: every value finite, not flagged in `diverged` (...,), and the largest
    channel's peak-to-peak of the last third of the window at least `ratio` × that of the
    middle third, at least `floor` (edge units; 1e-4 cm) and at least `NOISE_PTP` × the
    noise σ. `noise` (..., channels), the measurement noise σ in edge units
    (`noise.noise_floor`), is removed from each peak-to-peak first (docs/analysis.md);
    None: noise-free (a simulation). Needs at least three samples.
    """
    x = np.asarray(edges, dtype=np.float64)
    if x.shape[-2] < 3:
        raise ValueError(f"sustained needs at least 3 samples, got {x.shape[-2]}")
    finite = np.isfinite(x).all(axis=(-2, -1))
    x = np.where(finite[..., None, None], x, 0.0)
    mid, last = _thirds(x, noise)
    need = floor if noise is None else np.maximum(floor, NOISE_PTP * np.max(noise, axis=-1))
    ok = finite & (last >= ratio * mid) & (last >= need)
    if diverged is not None:
        ok &= ~np.asarray(diverged, dtype=bool)
    return ok


def classify_regimes(edges: np.ndarray, fs_hz: float, diverged: np.ndarray | None = None, *,
                     damp_ratio: float = SUSTAIN_RATIO, floor: float = SUSTAIN_FLOOR,
                     max_abs: float = 10.0, hysteresis: float = 0.25, tol: float = 0.05,
                     max_period: int = 8, sub_min: float = 0.01, ratio_tol: float = 0.01,
                     line_fraction: float = 0.9, excess_max: float = 1.4,
                     fit_tol: float = 0.02, chunk: int = 2000) -> Regimes:
    """The vibration regime of every member: damped, periodic, subharmonic, quasiperiodic,
    irregular, diverged or unavailable (the rules: docs/analysis.md, "Vibration regimes").

    Pass the tail window only (e.g. the last 256 ms). Channels are left fold first, then
    right (docs/model.md §2). A window of fewer than `MIN_SAMPLES` samples gives
    `unavailable` for every member that is not diverged.

    Args:
        edges: (members, samples, channels) or (samples, channels) edge positions, in any
            length unit (`floor` is in the same unit).
        fs_hz: Sample rate (Hz).
        diverged: (members,) the simulation's divergence flags, or None.
        damp_ratio: Sustained when the last third's peak-to-peak is at least this times the
            middle third's (`sustained`).
        floor: Smallest peak-to-peak that counts as vibration (edge units; 1e-4 cm).
        max_abs: |edge| beyond which a member counts as diverged.
        hysteresis: Of the peak-to-peak, for the Poincaré section's crossings.
        tol: Relative tolerance of the period test.
        max_period: Largest period k tested.
        sub_min: Smallest subharmonic line (of the fundamental's amplitude) that confirms
            a period k > 1.
        ratio_tol: Relative tolerance of the left/right p:q ratio.
        line_fraction: Power fraction in spectral lines above which unlocked folds are
            quasiperiodic rather than irregular.
        excess_max: The periodic fit's residual excess below which a noisy member is
            periodic.
        fit_tol: The periodic fit's allowance, as a fraction of the peak-to-peak.
        chunk: Members processed at once (bounds memory).

    Returns:
        Per-member arrays (`Regimes`): `code` and `regime` (names), `period`, the
        left/right ratio, each fold's cycle rate (Hz), the noise σ per channel (edge
        units) and the quantities the rules used.

    Raises:
        ValueError: An odd number of channels (left and right must pair up).
    """
    edges = np.asarray(edges)
    if edges.ndim == 2:
        edges = edges[None]
    m, s, c = edges.shape
    if c % 2:
        raise ValueError(f"expected left and right channels, got {c} channels")
    if m == 0:  # e.g. the sustained members of a sweep shard where none sustain
        return _too_short(np.zeros((0, s, c)), np.zeros(0, dtype=bool))
    parts = [_classify_chunk(edges[i:i + chunk], fs_hz,
                             None if diverged is None else np.asarray(diverged)[i:i + chunk],
                             damp_ratio, floor, max_abs, hysteresis, tol, max_period,
                             sub_min, ratio_tol, line_fraction, excess_max, fit_tol)
             for i in range(0, m, chunk)]
    return Regimes(*(np.concatenate([getattr(p, name) for p in parts])
                     for name in Regimes.__dataclass_fields__))


def _diverged(hi: np.ndarray, lo: np.ndarray, diverged: np.ndarray | None, max_abs: float
              ) -> np.ndarray:
    """Members with a non-finite value or one beyond `max_abs`, from the largest `hi` and
    smallest `lo` value of each of their channels (members, channels), NaN where a
    channel holds one."""
    peak = np.max(np.maximum(hi, -lo), axis=1)  # NaN propagates
    div = ~np.isfinite(peak) | ~(peak <= max_abs)
    if diverged is not None:
        div |= np.asarray(diverged, dtype=bool)
    return div


def _too_short(x: np.ndarray, div: np.ndarray) -> Regimes:
    m, _, c = x.shape
    nan = np.full(m, np.nan)
    zero = np.zeros(m, np.int64)
    code = np.where(div, DIVERGED, UNAVAILABLE).astype(np.int8)
    return Regimes(code, zero, zero, zero.copy(), nan, nan.copy(), nan.copy(), nan.copy(),
                   nan.copy(), nan.copy(), np.full((m, c), np.nan), nan.copy())


def _still(div: np.ndarray, ptp_last: np.ndarray, ptp_ratio: np.ndarray, sigma: np.ndarray
           ) -> Regimes:
    """Diverged or damped members (`div` tells which): their thirds and noise as measured;
    no period (0), no left/right ratio, cycle rates and spectral quantities NaN."""
    m = div.shape[0]
    nan = np.full(m, np.nan)
    zero = np.zeros(m, np.int64)
    code = np.where(div, DIVERGED, DAMPED).astype(np.int8)
    return Regimes(code, zero, zero.copy(), zero.copy(), nan, nan.copy(), ptp_last.copy(),
                   ptp_ratio.copy(), nan.copy(), nan.copy(), sigma.copy(), nan.copy())


def _fundamental(ref: np.ndarray, fs_hz: float, f_guess: float) -> float:
    """The Hann-spectrum line of `ref` (samples,) within ±20 % of `f_guess`, interpolated
    (parabola through the log amplitudes)."""
    f, amp, _ = amplitude_spectrum(ref, fs_hz, window="hann")
    sel = np.flatnonzero((f > 0.8 * f_guess) & (f < 1.2 * f_guess))
    sel = sel[(sel >= 1) & (sel < len(f) - 1)]
    if sel.size == 0:
        return f_guess
    k = int(sel[np.argmax(amp[sel])])
    lo, mid, hi = np.log(np.maximum(amp[k - 1:k + 2], 1e-300))
    den = lo - 2.0 * mid + hi
    d = 0.5 * (lo - hi) / den if den < 0 else 0.0
    return float((k + np.clip(d, -0.5, 0.5)) * (f[1] - f[0]))


def _classify_chunk(x: np.ndarray, fs_hz: float, diverged: np.ndarray | None,
                    damp_ratio: float, floor: float, max_abs: float, hysteresis: float,
                    tol: float, max_period: int, sub_min: float, ratio_tol: float,
                    line_fraction: float, excess_max: float, fit_tol: float) -> Regimes:
    m, s, c = x.shape
    x = np.asarray(x, dtype=np.float64)
    # Channel-major copy (members, channels, samples): every reduction over the samples
    # then runs along contiguous memory (over the middle axis it ran 3-5x slower). Each
    # row's extremes, read once, serve the divergence test, the section and the ptp.
    xt = np.array(np.moveaxis(x, 2, 1), order="C")
    hi, lo = xt.max(axis=-1), xt.min(axis=-1)  # (m, c); NaN where a row holds one
    div = _diverged(hi, lo, diverged, max_abs)
    if div.any():
        x = np.where(div[:, None, None], 0.0, x)
        xt[div], hi[div], lo[div] = 0.0, 0.0, 0.0
    if s < MIN_SAMPLES:
        return _too_short(x, div)
    sigma, spec = noise_floor_spectrum(xt)  # (m, c); (m, c, bins)
    # Last third against the middle third: the first third of a tail window may still hold
    # the start transient (P2 settles on a small limit cycle only after ~80 ms).
    ptp_prev, ptp_last = _thirds(xt, sigma, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ptp_ratio = np.where(ptp_prev > 0, ptp_last / ptp_prev, 0.0)
    # `sustained` (every value is finite here), from the same thirds.
    need = np.maximum(floor, NOISE_PTP * np.max(sigma, axis=-1))
    damped = ~div & ~((ptp_last >= damp_ratio * ptp_prev) & (ptp_last >= need))
    live = ~div & ~damped
    if not live.all():
        # The cycle and spectral rules only for members that vibrate on (in a sweep often a
        # small minority: 893 of the main job's 6500): every rule is row by row, so each of
        # them gets what it would in the whole chunk.
        out = _still(div, ptp_last, ptp_ratio, sigma)
        if live.any():
            rest = _classify_chunk(x[live], fs_hz, None, damp_ratio, floor, max_abs, hysteresis,
                                   tol, max_period, sub_min, ratio_tol, line_fraction,
                                   excess_max, fit_tol)
            for name in Regimes.__dataclass_fields__:
                getattr(out, name)[live] = getattr(rest, name)
        return out

    # Poincaré section per channel: rows are (member, channel).
    # Excursions: left edges are negative (docs/model.md §2); flipping them makes every
    # channel cross its section on the opening flank, which is slower and better sampled
    # than the closing flank.
    left = np.arange(c) < c // 2
    z = xt * np.where(left, -1.0, 1.0)[:, None]
    # Section at mid-range, on the steep flanks: the mean can sit near the kink where the
    # folds close, where a linearly interpolated crossing time is poor. (The flipped rows'
    # extremes are the others' negated: exact, as are max(z - a) = max(z) - a and ptp.)
    z_hi, z_lo = np.where(left, -lo, hi), np.where(left, -hi, lo)
    centre = 0.5 * (z_hi + z_lo)
    z -= centre[..., None]
    z = z.reshape(m * c, s)
    ptp = ((z_hi - centre) - (z_lo - centre)).reshape(m * c)
    vmax, tdur, n_cyc, ends = _cycles(z, ptp, hysteresis)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # rows without cycles: NaN
        t_mean = np.nanmean(tdur, axis=1)
    per_ch = _period(vmax, tdur, n_cyc, tol * ptp, tol * t_mean, max_period).reshape(m, c)
    ptp_mc = ptp.reshape(m, c)
    with np.errstate(divide="ignore", invalid="ignore"):  # `_noise_removed_ptp`
        var = np.var(xt, axis=-1)
        keep = np.sqrt(np.clip(1.0 - sigma**2 / var, 0.0, 1.0))
    ptp_sig = np.where(var > 0, (hi - lo) * keep, 0.0)
    vibrating = ptp_sig >= np.maximum(np.maximum(floor, NOISE_PTP * sigma),
                                      0.01 * ptp_sig.max(axis=1, keepdims=True))
    aperiodic = np.any(vibrating & (per_ch == 0), axis=1)
    period = np.lcm.reduce(np.where(vibrating, np.maximum(per_ch, 1), 1), axis=1)
    period = np.where(aperiodic | (period > max_period), 0, period)

    # Cycle rates of each fold's largest channel (complete cycles over their time span).
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = (n_cyc / (ends[:, 1] - ends[:, 0]) * fs_hz).reshape(m, c)
    n = c // 2
    il = np.argmax(ptp_mc[:, :n], axis=1)
    ir = n + np.argmax(ptp_mc[:, n:], axis=1)
    rows = np.arange(m)
    f_l, f_r = rate[rows, il], rate[rows, ir]
    iref = np.argmax(ptp_mc, axis=1)
    cycles_ref = n_cyc.reshape(m, c)[rows, iref]
    f_cycle = rate[rows, iref]

    # Noise the section cannot absorb: white (not an orbit's continuum) and, over a
    # difference of two maxima, larger than the tolerance on some vibrating channel. Such a
    # member is judged by the periodic fit at its fundamental instead.
    noisy = np.any(vibrating & (NOISE_Z * np.sqrt(2.0) * sigma > tol * ptp_mc), axis=1)
    excess = np.full(m, np.nan)
    # ... and only where the cycle maxima repeat within the tolerance widened by the noise
    # (durations are left out: noise makes the section miss or split a crossing).
    widened = tol * ptp + NOISE_Z * np.sqrt(2.0) * sigma.reshape(m * c)
    per_v = _period(vmax, tdur, n_cyc, widened, np.full(m * c, np.inf), 1).reshape(m, c)
    cand = (~div & ~damped & (period == 0) & noisy & (cycles_ref >= MIN_CYCLES)
            & ~np.any(vibrating & (per_v == 0), axis=1))
    if np.any(cand):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # no vibrating channel: NaN
            white = np.nanmedian(np.where(vibrating[cand], whiteness(xt[cand], axis=-1), np.nan),
                                 axis=1)
        cand[cand] = white >= WHITE_MIN
    idx = np.flatnonzero(cand)
    tdur_c = tdur.reshape(m, c, -1)[idx]  # (candidates, c, cycles): few, often none
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # rows without cycles: NaN
        t_med = np.nanmedian(tdur_c, axis=2)
        # Noise that makes the section miss or split crossings leaves cycles of about
        # twice or half the median duration on a fold's largest channel.
        t_rel = tdur_c / t_med[:, :, None]
        odd = np.any((t_rel > 1.6) | (t_rel < 0.6), axis=2)
    for j, i in enumerate(idx):
        miscounted = odd[j, il[i]] | odd[j, ir[i]]
        f_c = _fundamental(x[i, :, iref[i]], fs_hz, fs_hz / t_med[j, iref[i]])
        var, white_var, f_fit = periodic_residual(x[i], fs_hz, f_c)
        excess[i] = np.sum(var) / max(np.sum(white_var), 1e-300)
        if np.sum(var) <= excess_max * np.sum(white_var) + np.sum((fit_tol * ptp_sig[i]) ** 2):
            # One fundamental fits every channel: period 1, the folds locked 1:1.
            period[i], f_cycle[i] = 1, f_fit
            f_l[i] = f_r[i] = f_fit
        elif miscounted:  # each fold's rate from its spectral line instead
            f_l[i], f_r[i] = (_fundamental(x[i, :, ch], fs_hz, fs_hz / t_med[j, ch])
                              for ch in (il[i], ir[i]))
    lr_p, lr_q = _ratio(f_l, f_r, ratio_tol)

    frac, sub_ratio = _spectral(spec[rows, iref], s, fs_hz, f_cycle, period, sigma[rows, iref])
    # A Poincaré period k > 1 needs its subharmonic line in the spectrum.
    period = np.where((period > 1) & (sub_ratio < sub_min), 1, period)

    locked11 = (lr_p == 1) & (lr_q == 1)
    locked_other = (lr_p > 0) & ~locked11
    # Aperiodic: two incommensurate frequencies are recognised where they are the two folds'
    # (unlocked) and the spectrum is made of lines; an aperiodic orbit of locked folds
    # (e.g. the intermittent bursts of the nominal set with aero = global) is irregular.
    # [choice] A torus of locked folds would be called irregular too: documented limit.
    code = np.where((frac >= line_fraction) & (lr_p == 0), QUASIPERIODIC, IRREGULAR)
    # Unlocked folds are never periodic, whatever each fold does on its own.
    code = np.where((period > 1) & (lr_p > 0), SUBHARMONIC, code)
    code = np.where((period >= 1) & locked_other, SUBHARMONIC, code)
    code = np.where((period == 1) & locked11, PERIODIC, code)
    if s < MIN_CYCLES * fs_hz / F_MIN_HZ:
        code = np.where(cycles_ref < MIN_CYCLES, UNAVAILABLE, code)
    code = np.where(damped, DAMPED, code)
    code = np.where(div, DIVERGED, code)
    return Regimes(code.astype(np.int8), period, lr_p, lr_q, f_l, f_r, ptp_last, ptp_ratio,
                   frac, sub_ratio, sigma, excess)


def first_harmonics(edges: np.ndarray, fs_hz: float, *, n_fft: int | None = None,
                    window: str = "rect", fmin_hz: float = 50.0
                    ) -> tuple[np.ndarray, np.ndarray]:
    """First-harmonic frequency (Hz) and amplitude (edge units), each (members, channels), of
    edges (members, samples, channels) by the interpolated FFT (thesis eqs. 5.1-5.4); NaN
    where the window holds fewer than three cycles."""
    from .spectra import interpolated_fft

    h = interpolated_fft(edges, fs_hz, n_fft=n_fft, window=window, fmin_hz=fmin_hz, axis=-2)
    return h.f0_hz, h.a0
