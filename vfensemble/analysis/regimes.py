"""Vibration regimes of every member of an ensemble (issue 3 section 4).

Input: the tail window of a simulation, edges (members, samples, channels) with the
project's channel order (left fold first). Everything is numpy, vectorized over members and
channels, and processed in chunks of members to bound memory.

Per member, in this order:

1. `diverged`: flagged by the simulation, or a non-finite value, or |edge| > `max_abs`.
2. `damped`: no sustained vibration: the largest channel peak-to-peak of the last third of
   the window is below `damp_ratio` × that of the middle third (the first third may still
   hold the start transient; default 0.8: a limit cycle keeps
   ≈ 1, a decaying oscillation falls), or below the absolute floor `floor` (default 1e-4, in
   the edges' units: 1 µm for cm).
3. Poincaré section per channel: upward crossings of the channel's mid-range level (half
   way between its minimum and maximum, on the steep flanks rather than near the kink of
   closure), with hysteresis (a crossing counts only after the signal went below that level
   − `hysteresis` × peak-to-peak,
   default 0.25, so that ripples do not split a cycle). Each cycle gives its maximum
   (parabolically refined sample maximum) and its duration (crossings interpolated
   linearly). A channel has period k (k = 1..`max_period`, default 8) when the sequences of
   maxima and durations repeat after k cycles within `tol` (default 5 % of the channel's
   peak-to-peak, resp. of the mean cycle), for the smallest such k. The member's period is
   the least common multiple over its vibrating channels. The tolerance absorbs sampling:
   at 2000 Hz a 190 Hz cycle has ~10 samples, and the harmonics of the contact kink alias
   (fs − m f0 is no multiple of f0), so the sampled maxima of a period-1 orbit wobble by
   1-2 % of the peak-to-peak.
4. Spectral confirmation of a period k > 1: a line at a subharmonic j f_c / k (f_c the
   cycle rate) of at least `sub_min` (default 1 %) of the amplitude at f_c in the Hann
   spectrum of the member's largest channel; otherwise the member is periodic (period 1)
   (aliased harmonics of the contact kink reach ~0.7 % near f_c/2 on synthetic tests).
5. Left/right synchronisation p:q = f_L : f_R (cycle rates of each fold's largest channel),
   the simplest ratio with p, q ≤ 8 within `ratio_tol` (default 1 %), else "unlocked".
6. Regime: `periodic` (period 1 and 1:1), `subharmonic` (period k > 1 with locked folds,
   or locked at p:q ≠ 1:1); otherwise (aperiodic channels or unlocked folds)
   `quasiperiodic` when the folds are unlocked (their two incommensurate frequencies) and
   the spectrum is made of lines (at least `line_fraction` of the power, default 0.9,
   within ±2 bins of its 24 largest peaks), and `irregular` when it is broadband or when
   locked folds move aperiodically (the nominal seven-mass set with aero = global: bursts of
   a period-5 pattern between laminar phases, spectrum still 99.9 % lines). Limit: a
   torus on which the folds stay locked is reported as irregular.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from math import gcd

import numpy as np

from .spectra import amplitude_spectrum

REGIMES = ("diverged", "damped", "periodic", "subharmonic", "quasiperiodic", "irregular")
DIVERGED, DAMPED, PERIODIC, SUBHARMONIC, QUASIPERIODIC, IRREGULAR = range(6)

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

    @property
    def regime(self) -> np.ndarray:
        return np.asarray(REGIMES)[self.code]

    @property
    def lr_ratio(self) -> np.ndarray:
        """"p:q", "unlocked", or "" where the member does not vibrate."""
        out = np.empty(self.code.shape, dtype=object)
        for i, (p, q, c) in enumerate(zip(self.lr_p, self.lr_q, self.code, strict=True)):
            out[i] = "" if c in (DIVERGED, DAMPED) else (f"{p}:{q}" if p > 0 else "unlocked")
        return out

    def counts(self) -> dict[str, int]:
        return {name: int(np.sum(self.code == i)) for i, name in enumerate(REGIMES)}


def _cycles(z: np.ndarray, ptp: np.ndarray, hysteresis: float
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Poincaré section of rows `z` (R, S) (mean removed).

    Returns the cycle maxima (R, J) and durations (R, J) in samples (NaN-padded), the number
    of complete cycles (R,) and the first and last crossing times (R,) in samples.
    """
    r, s = z.shape
    low = -hysteresis * ptp[:, None]
    up = (z[:, :-1] < 0) & (z[:, 1:] >= 0)            # event at n = index + 1
    down = (z[:, :-1] >= low) & (z[:, 1:] < low)
    ev = np.zeros((r, s), dtype=np.int8)
    ev[:, 1:][up] = 1
    ev[:, 1:][down] = -1
    # A crossing is valid when the last event before it was a "down" (hysteresis).
    pos = np.where(ev != 0, np.arange(s), -1)
    last = np.maximum.accumulate(pos, axis=1)
    prev = np.concatenate([np.full((r, 1), -1), last[:, :-1]], axis=1)
    prev_ev = np.take_along_axis(ev, np.maximum(prev, 0), axis=1)
    valid = (ev == 1) & (prev >= 0) & (prev_ev == -1)
    rows, cols = np.nonzero(valid)
    z0, z1 = z[rows, cols - 1], z[rows, cols]
    t_cross = cols - 1 + (-z0) / np.where(z1 > z0, z1 - z0, 1.0)
    # Refined maxima: parabola through local maxima; elsewhere the sample itself.
    zc = z[:, 1:-1]
    zl, zr = z[:, :-2], z[:, 2:]
    is_max = (zc > zl) & (zc >= zr)
    den = zl - 2.0 * zc + zr
    with np.errstate(divide="ignore", invalid="ignore"):
        refined = np.where(is_max & (den < 0), zc - 0.125 * (zr - zl) ** 2 / den, zc)
    vals = z.copy()
    vals[:, 1:-1] = refined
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
    keep = np.ones(rank.shape, dtype=bool)
    n_cyc = np.bincount(rows_c[keep], minlength=r)
    j = int(n_cyc.max()) if n_cyc.size else 0
    vmax = np.full((r, max(j, 1)), np.nan)
    tdur = np.full((r, max(j, 1)), np.nan)
    vmax[rows_c[keep], rank[keep]] = seg_max[same_row][keep]
    tdur[rows_c[keep], rank[keep]] = dur[same_row][keep]
    first = np.full(r, np.nan)
    lastc = np.full(r, np.nan)
    first_idx = np.searchsorted(rows, np.arange(r), side="left")
    last_idx = np.searchsorted(rows, np.arange(r), side="right") - 1
    has = last_idx >= first_idx
    first[has] = t_cross[first_idx[has]]
    lastc[has] = t_cross[last_idx[has]]
    return vmax, tdur, n_cyc, np.stack([first, lastc], axis=1)


def _period(vmax: np.ndarray, tdur: np.ndarray, n_cyc: np.ndarray, ptp: np.ndarray,
            tol: float, max_period: int) -> np.ndarray:
    """Smallest k ≤ max_period for which maxima and durations repeat after k cycles; 0: none."""
    r = vmax.shape[0]
    period = np.zeros(r, dtype=np.int64)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # rows without cycles: NaN
        t_mean = np.nanmean(tdur, axis=1)
    for k in range(max_period, 0, -1):
        if vmax.shape[1] <= k:
            continue
        dv = np.abs(vmax[:, k:] - vmax[:, :-k])
        dt = np.abs(tdur[:, k:] - tdur[:, :-k])
        ok_v = np.nanmax(np.where(np.isfinite(dv), dv, -np.inf), axis=1) <= tol * ptp
        ok_t = np.nanmax(np.where(np.isfinite(dt), dt, -np.inf), axis=1) <= tol * t_mean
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


def _spectral(ref: np.ndarray, fs_hz: float, f_cycle: np.ndarray, period: np.ndarray,
              n_peaks: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Line fraction of the power and the strongest subharmonic/fundamental amplitude ratio."""
    f, amp, _ = amplitude_spectrum(ref, fs_hz, window="hann", axis=-1)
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
    sub = np.zeros(len(ref))
    for kp in range(2, int(period.max(initial=1)) + 1):
        sel = period == kp
        if not np.any(sel):
            continue
        for j in range(1, kp):
            sub = np.where(sel, np.maximum(sub, line(f_cycle * j / kp)), sub)
    with np.errstate(divide="ignore", invalid="ignore"):
        sub_ratio = np.where(a_c > 0, sub / a_c, 0.0)
    return frac, sub_ratio


def classify_regimes(edges: np.ndarray, fs_hz: float, diverged: np.ndarray | None = None, *,
                     damp_ratio: float = 0.8, floor: float = 1e-4, max_abs: float = 10.0,
                     hysteresis: float = 0.25, tol: float = 0.05, max_period: int = 8,
                     sub_min: float = 0.01, ratio_tol: float = 0.01,
                     line_fraction: float = 0.9, chunk: int = 2000) -> Regimes:
    """Regime of each member of `edges` (members, samples, channels) (module docstring).

    Pass the tail window only (e.g. the last 256 ms). `diverged` (members,) is the
    simulation's flag. Channels are left fold first, then right (MODEL.md section 2).
    """
    edges = np.asarray(edges)
    if edges.ndim == 2:
        edges = edges[None]
    m, s, c = edges.shape
    if s < 16:
        raise ValueError(f"tail window too short for regimes: {s} samples")
    if c % 2:
        raise ValueError(f"expected left and right channels, got {c} channels")
    parts = [_classify_chunk(edges[i:i + chunk], fs_hz,
                             None if diverged is None else np.asarray(diverged)[i:i + chunk],
                             damp_ratio, floor, max_abs, hysteresis, tol, max_period,
                             sub_min, ratio_tol, line_fraction)
             for i in range(0, m, chunk)]
    return Regimes(*(np.concatenate([getattr(p, name) for p in parts])
                     for name in Regimes.__dataclass_fields__))


def _classify_chunk(x: np.ndarray, fs_hz: float, diverged: np.ndarray | None,
                    damp_ratio: float, floor: float, max_abs: float, hysteresis: float,
                    tol: float, max_period: int, sub_min: float, ratio_tol: float,
                    line_fraction: float) -> Regimes:
    m, s, c = x.shape
    x = np.asarray(x, dtype=np.float64)
    finite = np.isfinite(x).all(axis=(1, 2))
    div = ~finite | ~(np.abs(np.where(np.isfinite(x), x, 0.0)) <= max_abs).all(axis=(1, 2))
    if diverged is not None:
        div |= np.asarray(diverged, dtype=bool)
    x = np.where(div[:, None, None], 0.0, x)
    # Last third against the middle third: the first third of a tail window may still hold
    # the start transient (P2 settles on a small limit cycle only after ~80 ms).
    third = s // 3
    ptp_prev = np.ptp(x[:, s - 2 * third:s - third], axis=1).max(axis=1)
    ptp_last = np.ptp(x[:, s - third:], axis=1).max(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ptp_ratio = np.where(ptp_prev > 0, ptp_last / ptp_prev, 0.0)
    damped = ~div & ((ptp_last < damp_ratio * ptp_prev) | (ptp_last < floor))

    # Poincaré section per channel: rows are (member, channel).
    # Excursions: left edges are negative (MODEL.md section 2); flipping them makes every
    # channel cross its section on the opening flank, which is slower and better sampled
    # than the closing flank.
    sign = np.where(np.arange(c) < c // 2, -1.0, 1.0)
    z = np.moveaxis(x * sign, 2, 1).reshape(m * c, s)
    # Section at mid-range, on the steep flanks: the mean can sit near the kink where the
    # folds close, where a linearly interpolated crossing time is poor.
    z = z - 0.5 * (z.max(axis=1, keepdims=True) + z.min(axis=1, keepdims=True))
    ptp = np.ptp(z, axis=1)
    vmax, tdur, n_cyc, ends = _cycles(z, ptp, hysteresis)
    per_ch = _period(vmax, tdur, n_cyc, ptp, tol, max_period).reshape(m, c)
    ptp_mc = ptp.reshape(m, c)
    vibrating = ptp_mc >= np.maximum(floor, 0.01 * ptp_mc.max(axis=1, keepdims=True))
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
    lr_p, lr_q = _ratio(f_l, f_r, ratio_tol)

    iref = np.argmax(ptp_mc, axis=1)
    ref = x[rows, :, iref]
    frac, sub_ratio = _spectral(ref, fs_hz, rate[rows, iref], period)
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
    code = np.where(damped, DAMPED, code)
    code = np.where(div, DIVERGED, code)
    return Regimes(code.astype(np.int8), period, lr_p, lr_q, f_l, f_r, ptp_last, ptp_ratio,
                   frac, sub_ratio)


def first_harmonics(edges: np.ndarray, fs_hz: float, *, n_fft: int | None = None,
                    window: str = "rect", fmin_hz: float = 50.0
                    ) -> tuple[np.ndarray, np.ndarray]:
    """First-harmonic frequency (Hz) and amplitude (edge units), each (members, channels), of
    edges (members, samples, channels) by the interpolated FFT (thesis eqs. 5.1-5.4); NaN
    where the window holds fewer than three cycles."""
    from .spectra import interpolated_fft

    h = interpolated_fft(edges, fs_hz, n_fft=n_fft, window=window, fmin_hz=fmin_hz, axis=-2)
    return h.f0_hz, h.a0
