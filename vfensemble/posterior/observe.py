"""What the estimator sees: the camera model on an ensemble, and the summary features of a
waveform (the six visible edges y^α_i of thesis 4.1/5.1, in cm).

Camera (thesis 5.1, the clinical system: 2000 frames/s, a glottal length of about 256 px):
per member, the first frame at its drawn time after the start from rest (the onset and a
random phase, resolved to the simulation's output step), `frames` frames at the frame
rate, Gaussian segmentation noise of `noise_px` rms, quantized to the member's pixel
(glottal length / pixels), written back in cm.

Features (`FEATURES`, 65 per waveform), all from the first harmonic of the glottal
opening g(t) = mean_i (y^R_i − y^L_i) as the reference, so that the random start phase and
the camera's scale drop out where they should:

- log f0 of g (interpolated FFT, thesis eqs. 5.1-5.4) and log of its first-harmonic
  amplitude |G1| (cm);
- per channel c and harmonic h = 1..3, the complex amplitude of the least-squares harmonic
  fit at h·f0 divided by |G1| e^{i h φ_G1} (real and imaginary parts): amplitude ratios
  and phases relative to the opening, what left/right and anterior/posterior asymmetry
  change (eqs. 5.11-5.13);
- per channel the mean position / |G1|, the rms of what the harmonic fit leaves / |G1|
  (irregularity, noise), the channel's own f0 minus g's (Hz/f0: a fold that vibrates at
  its own frequency), the log peak-to-peak / |G1|;
- per segment the fraction of frames closed (y^R − y^L below 2 % of its largest value).
"""

from __future__ import annotations

import numpy as np

from .prior import Camera

HARMONICS = 3
CHANNELS = ("left_ventral", "left_medial", "left_dorsal", "right_ventral", "right_medial",
            "right_dorsal")


def _feature_names() -> tuple[str, ...]:
    names = ["log_f0", "log_g1"]
    for c in CHANNELS:
        for h in range(1, HARMONICS + 1):
            names += [f"{c}_h{h}_re", f"{c}_h{h}_im"]
    for what in ("offset", "resid", "df0", "log_ptp"):
        names += [f"{c}_{what}" for c in CHANNELS]
    names += [f"closed_{s}" for s in ("ventral", "medial", "dorsal")]
    return tuple(names)


FEATURES = _feature_names()


def camera_frames(fine: np.ndarray, fine_fs_hz: float, camera: Camera, glottal_px: np.ndarray,
                  noise_px: np.ndarray, start_ms: np.ndarray, rng: np.random.Generator
                  ) -> np.ndarray:
    """Frames (N, frames, C) in cm of finely sampled edges `fine` (N, samples, C) whose
    first sample is the start from rest (module docstring)."""
    step = int(round(fine_fs_hz / camera.frame_rate_hz))
    first = np.rint(np.asarray(start_ms) * fine_fs_hz / 1000.0).astype(np.int64)
    idx = first[:, None] + step * np.arange(camera.frames)[None, :]
    if idx.max() >= fine.shape[1]:
        raise ValueError(f"camera: the edges hold {fine.shape[1]} samples, the frames need "
                         f"{idx.max() + 1}")
    y = np.take_along_axis(fine, idx[:, :, None], axis=1)
    px_cm = camera.glottal_length_cm / np.asarray(glottal_px, dtype=np.float64)
    noise = np.asarray(noise_px, dtype=np.float64)[:, None, None]
    noisy = y / px_cm[:, None, None] + noise * rng.standard_normal(y.shape)
    return np.rint(noisy) * px_cm[:, None, None]


def features(x: np.ndarray, fs_hz: float, harmonics: int = HARMONICS) -> np.ndarray:
    """The summary features (N, len(FEATURES)) of waveforms x (N, L, 6) in cm (module
    docstring; `harmonics` per channel, `feature_names`); rows of a waveform without a
    first harmonic hold NaN."""
    with np.errstate(all="ignore"):
        return _features(np.asarray(x, dtype=np.float64), fs_hz, harmonics)


def _features(x: np.ndarray, fs_hz: float, harmonics: int) -> np.ndarray:
    from ..analysis import interpolated_fft

    _, length, c = x.shape
    if c % 2 or c < 2:
        raise ValueError(f"features: expected an even number of channels (left probes, "
                         f"then right), got {c}")
    nseg = c // 2
    gap = (x[..., nseg:] - x[..., :nseg]).mean(axis=-1)  # (N, L) the opening
    hg = interpolated_fft(gap, fs_hz, axis=-1)
    f0 = hg.freq_hz[..., 0]
    f0_safe = np.where(np.isfinite(f0), f0, 100.0)
    t = np.arange(length) / fs_hz
    w = 2.0 * np.pi * f0_safe[:, None] * t[None, :]  # (N, L)
    basis = [np.ones_like(w)]
    for h in range(1, harmonics + 1):
        basis += [np.cos(h * w), np.sin(h * w)]
    b = np.stack(basis, axis=-1)  # (N, L, 1 + 2H)
    gram = np.einsum("nli,nlj->nij", b, b)
    coef = np.linalg.solve(gram, np.einsum("nli,nlc->nic", b, x))  # (N, 1 + 2H, C)
    coef_g = np.linalg.solve(gram, np.einsum("nli,nl->ni", b, gap)[..., None])[..., 0]
    fit = np.einsum("nli,nic->nlc", b, coef)
    # x ≈ a cos + b sin = Re[(a − i b) e^{iωt}]: the complex amplitude a − i b.
    cplx = coef[:, 1::2, :] - 1j * coef[:, 2::2, :]  # (N, H, C)
    g1 = coef_g[:, 1] - 1j * coef_g[:, 2]  # (N,)
    mag = np.maximum(np.abs(g1), 1e-9)
    rot = (g1 / mag)[:, None] ** np.arange(1, harmonics + 1)[None, :]  # (N, H)
    rel = cplx / (mag[:, None, None] * rot[:, :, None])  # (N, H, C)
    hc = interpolated_fft(x, fs_hz, axis=-2).freq_hz[..., 0]  # (N, C) each channel's f0
    closed = (np.moveaxis(x[..., nseg:] - x[..., :nseg], -1, -2)
              <= 0.02 * np.maximum((x[..., nseg:] - x[..., :nseg]).max(axis=1), 1e-12)[
                  ..., None]).mean(axis=-1)  # (N, nseg)
    cols = [np.log(f0_safe)[:, None], np.log(mag)[:, None]]
    for ch in range(c):
        for h in range(harmonics):
            cols += [rel[:, h, ch].real[:, None], rel[:, h, ch].imag[:, None]]
    cols.append(coef[:, 0, :] / mag[:, None])
    cols.append(np.sqrt(np.mean((x - fit) ** 2, axis=1)) / mag[:, None])
    cols.append(np.nan_to_num((hc - f0_safe[:, None]) / f0_safe[:, None]))
    cols.append(np.log(np.maximum(np.ptp(x, axis=1), 1e-9) / mag[:, None]))
    cols.append(closed)
    out = np.concatenate(cols, axis=1)
    # No first harmonic: no f0, or an opening that does not move (below 1e-6 cm).
    out[~np.isfinite(f0) | (np.abs(g1) < 1e-6)] = np.nan
    return out


def mirror(x: np.ndarray) -> np.ndarray:
    """The waveform (..., L, 6) of the mirrored larynx (left and right folds exchanged):
    y^L_i → −y^R_i, y^R_i → −y^L_i. Its (Q_lr, Q_ap) are those of the original."""
    nseg = x.shape[-1] // 2
    return -np.concatenate([x[..., nseg:], x[..., :nseg]], axis=-1)


def mirror_features(f: np.ndarray, names: tuple[str, ...] | list[str] = FEATURES
                    ) -> np.ndarray:
    """`features(mirror(x))` from `features(x)` (N, F) (or of any feature set `names` of
    this module): the opening is unchanged, the left and right channels' entries exchange,
    harmonic amplitudes and offsets change sign."""
    idx = {name: i for i, name in enumerate(names)}
    out = f.copy()
    for name, ia in idx.items():
        if not name.startswith("left_"):
            continue
        ib = idx["right_" + name[len("left_"):]]
        sign = -1.0 if name.endswith(("_re", "_im", "_offset")) else 1.0
        out[:, ia] = sign * f[:, ib]
        out[:, ib] = sign * f[:, ia]
    return out


# --- Other camera settings (`posterior.settings`): probes, any frame rate, 30-frame clips.

#: Harmonics of the clip features: a third harmonic is nearly degenerate with the others
#: over the 1-4 cycles of a 30-frame clip (its basis spans less than a period of h = 1).
CLIP_HARMONICS = 2
#: The short-clip f0 fit's range, in cycles per frame: 40 Hz at 8 kHz to 0.45 × fs.
CLIP_F0_CPF = (0.005, 0.45)


def channel_names(probes: int) -> tuple[str, ...]:
    """The 2P channel names of P probes along the glottis (left first, anterior to
    posterior): the thesis' ventral/medial/dorsal for P = 3, `left_p1..` otherwise."""
    if probes == 3:
        return CHANNELS
    return tuple(f"{side}_p{j}" for side in ("left", "right") for j in range(1, probes + 1))


def feature_names(kind: str = "harmonic", probes: int = 3, harmonics: int = HARMONICS
                  ) -> tuple[str, ...]:
    """The features of `kind` ("harmonic": the 65 of `FEATURES` for P = 3 and 3 harmonics,
    generalized to P probes and `harmonics` per channel; "clip": `clip_features`) for P
    probes."""
    chans = channel_names(probes)
    left = chans[:probes]
    if kind == "harmonic":
        names = ["log_f0", "log_g1"]
        for c in chans:
            for h in range(1, harmonics + 1):
                names += [f"{c}_h{h}_re", f"{c}_h{h}_im"]
        for what in ("offset", "resid", "df0", "log_ptp"):
            names += [f"{c}_{what}" for c in chans]
    elif kind == "clip":
        names = ["log_fs", "log_f0", "cycles"]
        for c in chans:
            for h in range(1, CLIP_HARMONICS + 1):
                names += [f"{c}_h{h}_re", f"{c}_h{h}_im"]
        for what in ("offset", "resid", "log_ptp"):
            names += [f"{c}_{what}" for c in chans]
    else:
        raise ValueError(f"feature kind {kind!r}: supported 'harmonic', 'clip'")
    names += [f"closed_{c[len('left_'):]}" for c in left]
    return tuple(names)


def probe_weights(probes: int) -> np.ndarray:
    """(P, 3) weights of the P probes' edges on the model's three segment edges.

    The model's segments are seen at 25, 50 and 75 % of the glottal length from the
    anterior end (docs/model.md, section 2: the extraction's probe points). P probes lie at
    j/(P + 1), j = 1..P (25/50/75 % for P = 3); an edge between the model's points is the
    linear interpolation of the edge profile through them, pinned to the glottal axis (0)
    at the contour's anterior and posterior ends (0 and 100 %), where the axis meets the
    contour. So P = 5, 7 see the same three segments, interpolated, each probe with its
    own segmentation noise."""
    knots = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    w = np.zeros((probes, 5))
    for j, s in enumerate(np.arange(1, probes + 1) / (probes + 1)):
        for i in range(5):
            e = np.zeros(5)
            e[i] = 1.0
            w[j, i] = np.interp(s, knots, e)
    return w[:, 1:4]


def probe_edges(y: np.ndarray, probes: int) -> np.ndarray:
    """The edges (..., L, 2P) of P probes from the model's six (..., L, 6)
    (`probe_weights`)."""
    if probes == 3:
        return y
    w = probe_weights(probes)
    return np.concatenate([y[..., :3] @ w.T, y[..., 3:] @ w.T], axis=-1)


def camera_at(fine: np.ndarray, fine_fs_hz: float, frame_rate_hz: np.ndarray, frames: int,
              start_ms: np.ndarray, glottal_px: np.ndarray, noise_px: np.ndarray,
              glottal_length_cm: float, rng: np.random.Generator, probes: int = 3
              ) -> np.ndarray:
    """Frames (N, frames, 2P) in cm at per-member frame rates (N,) Hz of finely sampled
    edges `fine` (N, samples, 6) whose first sample is the start from rest: the first frame
    at the fine sample nearest `start_ms`, the others linearly interpolated between fine
    samples where the frame period is not a whole number of them (exact where it is); then
    the P probes' edges (`probe_edges`), noise and quantization as `camera_frames`."""
    start_ms = np.asarray(start_ms, dtype=np.float64)
    fs = np.broadcast_to(np.asarray(frame_rate_hz, dtype=np.float64), start_ms.shape)
    first = np.rint(start_ms * fine_fs_hz / 1000.0)
    pos = first[:, None] + np.arange(frames)[None, :] * (fine_fs_hz / fs)[:, None]
    i0 = np.floor(pos + 1e-9).astype(np.int64)
    w = np.clip(pos - i0, 0.0, 1.0)[:, :, None]
    if i0.max() + 1 >= fine.shape[1]:
        raise ValueError(f"camera: the edges hold {fine.shape[1]} samples, the frames need "
                         f"{i0.max() + 2}")
    a = np.take_along_axis(fine, i0[:, :, None], axis=1)
    b = np.take_along_axis(fine, i0[:, :, None] + 1, axis=1)
    y = probe_edges(a * (1.0 - w) + b * w, probes)
    px_cm = glottal_length_cm / np.asarray(glottal_px, dtype=np.float64)
    noise = np.asarray(noise_px, dtype=np.float64)[:, None, None]
    noisy = y / px_cm[:, None, None] + noise * rng.standard_normal(y.shape)
    return np.rint(noisy) * px_cm[:, None, None]


def clip_features(x: np.ndarray, fs_hz: np.ndarray | float) -> np.ndarray:
    """The clip features (N, len(feature_names("clip", P))) of waveforms x (N, L, 2P) cm at
    frame rates fs_hz (N,) or one, defined on as few as 30 frames (docs/posterior.md,
    "The clip estimator"): log fs; log f0 of the opening g by the short-clip fit
    (`analysis.short_clip_f0`, in cycles per frame over `CLIP_F0_CPF`, then × fs) and the
    cycles the clip holds; per channel the complex amplitudes of harmonics 1-2 of the
    least-squares fit at f0 relative to g's first (as `features`), mean, rms residual and
    log peak-to-peak / |G1|; per probe the closed fraction. Not here, against `features`:
    log |G1| (an absolute amplitude in cm: a real clip has no pixel calibration), the third
    harmonic (see `CLIP_HARMONICS`) and each channel's own FFT f0 (the FFT's resolution over
    30 frames, fs/30, exceeds f0 itself). Rows without a first harmonic hold NaN."""
    with np.errstate(all="ignore"):
        return _clip_features(np.asarray(x, dtype=np.float64), fs_hz)


def _clip_features(x: np.ndarray, fs_hz: np.ndarray | float) -> np.ndarray:
    from ..analysis.f0 import short_clip_f0

    n, length, c = x.shape
    nseg = c // 2
    fs = np.broadcast_to(np.asarray(fs_hz, dtype=np.float64), (n,))
    gap = (x[..., nseg:] - x[..., :nseg]).mean(axis=-1)  # (N, L)
    cpf, _ = short_clip_f0(gap, 1.0, fmin_hz=CLIP_F0_CPF[0], fmax_hz=CLIP_F0_CPF[1],
                           harmonics=3)
    cpf = np.atleast_1d(cpf)
    safe = np.where(np.isfinite(cpf), cpf, 0.1)
    w = 2.0 * np.pi * safe[:, None] * np.arange(length)[None, :]
    basis = [np.ones_like(w)]
    for h in range(1, CLIP_HARMONICS + 1):
        basis += [np.cos(h * w), np.sin(h * w)]
    b = np.stack(basis, axis=-1)  # (N, L, p)
    gram = np.einsum("nli,nlj->nij", b, b)
    # A small ridge: below about one cycle the harmonics' columns are nearly collinear.
    gram = gram + 1e-6 * length * np.eye(b.shape[-1])
    coef = np.linalg.solve(gram, np.einsum("nli,nlc->nic", b, x))
    coef_g = np.linalg.solve(gram, np.einsum("nli,nl->ni", b, gap)[..., None])[..., 0]
    fit = np.einsum("nli,nic->nlc", b, coef)
    cplx = coef[:, 1::2, :] - 1j * coef[:, 2::2, :]  # (N, H, C)
    g1 = coef_g[:, 1] - 1j * coef_g[:, 2]
    mag = np.maximum(np.abs(g1), 1e-9)
    rot = (g1 / mag)[:, None] ** np.arange(1, CLIP_HARMONICS + 1)[None, :]
    rel = cplx / (mag[:, None, None] * rot[:, :, None])
    opening = x[..., nseg:] - x[..., :nseg]
    closed = (np.moveaxis(opening, -1, -2) <= 0.02 * np.maximum(opening.max(axis=1), 1e-12)[
        ..., None]).mean(axis=-1)
    cols = [np.log(fs)[:, None], np.log(safe * fs)[:, None], (safe * length)[:, None]]
    for ch in range(c):
        for h in range(CLIP_HARMONICS):
            cols += [rel[:, h, ch].real[:, None], rel[:, h, ch].imag[:, None]]
    cols.append(coef[:, 0, :] / mag[:, None])
    cols.append(np.sqrt(np.mean((x - fit) ** 2, axis=1)) / mag[:, None])
    cols.append(np.log(np.maximum(np.ptp(x, axis=1), 1e-9) / mag[:, None]))
    cols.append(closed)
    out = np.concatenate(cols, axis=1)
    out[~np.isfinite(cpf) | (np.abs(g1) < 1e-6)] = np.nan
    return out
