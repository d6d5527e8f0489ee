"""The exact edge likelihood, the prior's standard-normal coordinates and tempered SMC
(vfensemble/posterior/likelihood.py, latent.py, smc.py)."""

from __future__ import annotations

import numpy as np
import pytest

from vfensemble.posterior import latent
from vfensemble.posterior.likelihood import ROUNDING_VAR_PX2, edge_log_likelihood, pixel_cm
from vfensemble.posterior.prior import load_prior
from vfensemble.posterior.smc import _next_temperature, _systematic

FS = 2000.0
EDGES_FS = 20000.0
PX = 1.2 / 256
AMP = np.array([-0.03, -0.05, -0.04, 0.035, 0.055, 0.045])


def edges(t_ms: np.ndarray, f_hz: float = 151.3) -> np.ndarray:
    """Smooth six-channel edges (T, 6) cm: two harmonics per channel, channel phases apart."""
    w = 2 * np.pi * f_hz * t_ms[:, None] / 1000.0
    ph = np.linspace(0.0, 0.6, 6)
    return AMP * (np.sin(w + ph) + 0.3 * np.sin(2 * w + 2 * ph))


def camera(t0_ms: float, seed: int = 0, frames: int = 512) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = edges(t0_ms + np.arange(frames) * 1000.0 / FS)
    return np.rint(x / PX + rng.standard_normal(x.shape)) * PX


def test_the_pixel_is_read_off_a_quantized_waveform_and_others_are_refused():
    y = camera(43.2)
    assert pixel_cm(y) == pytest.approx(PX, rel=1e-9)
    with pytest.raises(ValueError, match="not quantized"):
        pixel_cm(y + 0.3 * PX * np.random.default_rng(1).random(y.shape))


def test_laplace_onset_integral_matches_brute_force_and_finds_the_onset():
    t0 = 43.217
    y = camera(t0)
    onset = (38.0, 52.0)  # two periods: two minima of the misfit
    t = np.arange(int(340 * EDGES_FS / 1000)) * 1000.0 / EDGES_FS
    lik = edge_log_likelihood(np.stack([edges(t), edges(t, 152.0)]), EDGES_FS, y, FS,
                              PX, 1.0, onset)
    # A perfect model leaves the camera's noise and rounding, and is far likelier than one
    # 0.5 % off in frequency.
    assert lik.rms_px[0] == pytest.approx(np.sqrt(1 + ROUNDING_VAR_PX2), abs=0.05)
    assert lik.log_lik[0] - lik.log_lik[1] > 100
    period = 1000.0 / 151.3
    off = (lik.onset_ms[0] - t0 + period / 2) % period - period / 2
    assert abs(off) < 0.002
    # Brute force: the onset integral on a 0.5 µs grid of the analytic edges.
    var = PX ** 2 * (1 + ROUNDING_VAR_PX2)
    grid = np.arange(onset[0], onset[1], 0.0005)
    k = np.arange(512) * 1000.0 / FS
    sse = np.concatenate([((y - edges((g[:, None] + k).ravel()).reshape(len(g), 512, 6))
                           ** 2).sum(axis=(1, 2)) for g in np.array_split(grid, 14)])
    a = -sse / (2 * var)
    brute = (a.max() + np.log(np.exp(a - a.max()).sum() * 0.0005) - np.log(14.0)
             - 0.5 * y.size * np.log(2 * np.pi * var))
    assert lik.log_lik[0] == pytest.approx(brute, abs=0.1)


def test_members_without_finite_edges_get_no_likelihood_and_short_edges_are_refused():
    t = np.arange(int(340 * EDGES_FS / 1000)) * 1000.0 / EDGES_FS
    x = np.stack([edges(t), edges(t)])
    x[1, 500:] = np.nan
    lik = edge_log_likelihood(x, EDGES_FS, camera(30.0), FS, PX, 1.0, (20.0, 80.0))
    assert np.isfinite(lik.log_lik[0]) and lik.log_lik[1] == -np.inf
    with pytest.raises(ValueError, match="onsets up to 80 ms need"):
        edge_log_likelihood(x[:, :5000], EDGES_FS, camera(30.0), FS, PX, 1.0, (20.0, 80.0))
    with pytest.raises(ValueError, match="whole multiple"):
        edge_log_likelihood(x, 15000.0, camera(30.0), FS, PX, 1.0, (20.0, 80.0))


def test_latent_coordinates_map_to_the_priors_draws_and_back():
    pr = load_prior("population")
    d = pr.draws(4000, np.random.default_rng(3))
    z = latent.from_draws(pr, d, np.random.default_rng(4))
    assert z.shape == (4000, latent.DIM)
    # The prior's draws are standard normal in z ...
    assert np.abs(z.mean(axis=0)).max() < 0.1 and np.abs(z.std(axis=0) - 1).max() < 0.08
    back = latent.to_draws(pr, z, 256.0, 40.0)
    for key in d:
        if key not in ("log_glottal_px", "start_ms"):
            np.testing.assert_allclose(np.asarray(back[key], float),
                                       np.asarray(d[key], float), atol=1e-12)
    # ... and standard normal z are the prior's draws: the same choices and spreads.
    zz = latent.to_draws(pr, np.random.default_rng(5).standard_normal((4000, latent.DIM)),
                         256.0, 40.0)
    counts = np.bincount(zz["subject"], minlength=14) / 4000
    assert np.abs(counts - 1 / 14).max() < 0.02
    assert np.mean(zz["seg_u"] < pr.segment["p"]) == pytest.approx(pr.segment["p"], abs=0.03)
    np.testing.assert_allclose(np.cov(zz["levels"], rowvar=False), pr.level_cov,
                               atol=0.15 * np.abs(pr.level_cov).max())


def test_the_next_temperature_keeps_the_asked_effective_sample_size():
    ll = np.random.default_rng(0).normal(-5000.0, 300.0, 1000)
    phi = _next_temperature(ll, 0.0, 0.5)
    w = np.exp(phi * (ll - ll.max()))
    assert 0 < phi < 1 and w.sum() ** 2 / (w * w).sum() == pytest.approx(500, rel=0.01)
    assert _next_temperature(np.full(10, -3.0), 0.2, 0.5) == 1.0  # flat: straight to 1
    idx = _systematic(np.array([0.5, 0.25, 0.25, 0.0]), np.random.default_rng(1))
    assert np.bincount(idx, minlength=4).tolist() == [2, 1, 1, 0]


def test_tempered_smc_on_a_twin_climbs_towards_its_waveform():
    from vfensemble.posterior.smc import tempered_smc
    from vfensemble.tuning.twins import CALIBRATION_DIR
    from vfensemble.waveform import read_waveform

    wf = read_waveform(CALIBRATION_DIR / "C_healthy_1.csv")
    res = tempered_smc(wf.data, wf.fs_hz, particles=48, moves=2, max_steps=5, seed=1)
    temps = np.array(res.temperatures)
    assert len(temps) == 5 and res.launches == 1 + sum(res.moves)
    assert all(2 <= m <= 6 for m in res.moves)
    assert np.all(np.diff(temps) > 0) and 0 < temps[0] and temps[-1] <= 1
    # Each step kept half the particles' weight (ESS 24 of 48), unless it reached 1.
    assert np.allclose(np.array(res.ess)[temps < 1], 24, rtol=0.05)
    assert np.median(res.rms_px) < res.rms_px_start
    assert res.q.shape == (48, 2) and (res.q >= 1).all()
    assert set(res.labels) <= {"healthy", "nodule", "polyp", "paralysis"}
