"""Vibration regimes: synthetic members and model runs."""

import numpy as np
import pytest

from vfensemble.analysis import classify_regimes, first_harmonics

FS = 2000.0
T = np.arange(512) / FS


def fold(f, a=0.05, ph=0.0, mod=0.0):
    th = 2 * np.pi * f * T + ph
    return a * (1 + mod * np.cos(th / 2)) * np.maximum(np.sin(th) - 0.2, 0) / 0.8


def member(e_l, e_r):
    return np.stack([-e_l, -0.9 * e_l, -0.8 * e_l, e_r, 0.9 * e_r, 0.8 * e_r], axis=1)


def test_synthetic_regimes():
    div = member(fold(191.5), fold(191.5))
    div[100, 2] = np.nan
    cases = {
        "periodic": member(fold(191.5), fold(191.5, 0.045, 0.3)),
        "subharmonic": member(fold(191.5, mod=0.1), fold(191.5, 0.045, 0.3, mod=0.1)),
        "quasiperiodic": member(fold(173.3), fold(191.5, 0.045)),
        "damped": member(fold(191.5) * np.exp(-20 * T), fold(191.5) * np.exp(-20 * T)),
        "diverged": div,
    }
    r = classify_regimes(np.stack(list(cases.values())), FS)
    assert list(r.regime) == list(cases)
    assert list(r.period[:2]) == [1, 2]
    assert list(r.lr_ratio[:3]) == ["1:1", "1:1", "unlocked"]
    one_two = classify_regimes(member(fold(95.75), fold(191.5, 0.045))[None], FS)
    assert one_two.lr_ratio[0] == "1:2" and one_two.regime[0] == "subharmonic"
    flagged = classify_regimes(np.stack([cases["periodic"]] * 2), FS,
                               diverged=np.array([False, True]))
    assert list(flagged.regime) == ["periodic", "diverged"]


def test_vectorized_chunks_agree():
    base = np.stack([member(fold(191.5), fold(191.5, 0.045, 0.3)),
                     member(fold(173.3), fold(191.5, 0.045))])
    x = np.tile(base, (50, 1, 1))
    whole = classify_regimes(x, FS)
    chunked = classify_regimes(x, FS, chunk=7)
    assert np.array_equal(whole.code, chunked.code)
    f0, a0 = first_harmonics(x, FS)
    assert f0.shape == (100, 6) and a0.shape == (100, 6)
    assert np.allclose(f0[::2], 191.5, atol=0.1)


def test_members_that_stop_vibrating_get_no_cycle_quantities():
    """Damped and diverged members: no period, no left/right ratio, no cycle rates; the
    members that vibrate on get exactly what they get classified alone (the rules are row
    by row, and only those rows run them)."""
    damped = member(fold(191.5) * np.exp(-20 * T), fold(191.5) * np.exp(-20 * T))
    div = member(fold(191.5), fold(191.5))
    div[100, 2] = np.nan
    vibrating = np.stack([member(fold(191.5), fold(191.5, 0.045, 0.3)),
                          member(fold(173.3), fold(191.5, 0.045))])
    mixed = classify_regimes(np.stack([damped, vibrating[0], div, vibrating[1]]), FS)
    assert list(mixed.regime) == ["damped", "periodic", "diverged", "quasiperiodic"]
    still = [0, 2]
    assert list(mixed.period[still]) == [0, 0] and list(mixed.lr_ratio[still]) == ["", ""]
    assert np.isnan(mixed.f_left_hz[still]).all() and np.isnan(mixed.f_right_hz[still]).all()
    assert np.isnan(mixed.line_fraction[still]).all()
    assert mixed.ptp_ratio[0] < 0.5 and np.all(mixed.noise[0] >= 0)  # measured, not blank
    alone = classify_regimes(vibrating, FS)
    for name in type(alone).__dataclass_fields__:
        assert np.array_equal(getattr(mixed, name)[[1, 3]], getattr(alone, name),
                              equal_nan=getattr(alone, name).dtype.kind == "f"), name
    empty = classify_regimes(np.zeros((0, 512, 6)), FS)
    assert empty.code.shape == (0,) and empty.noise.shape == (0, 6)


@pytest.fixture(scope="module")
def model_runs():
    pytest.importorskip("taichi")
    from vfensemble.model.params import nominal, preset
    from vfensemble.run.simulate import simulate

    sets = {
        "seg": nominal(aero="segment"),
        "global": nominal(aero="global"),
        "below_onset": nominal(aero="segment").replace(Ps=0.0005),
        "unstable": nominal(aero="segment").replace(Ps=1.0),
        "two_mass_q1": preset("two-mass", q=1.0),
    }
    # The regimes below are those of the two-mass model with the seven-mass collision form
    # (twice Steinecke & Herzel's force), which has clean period-2 and unlocked orbits.
    for q in (0.3, 0.4, 0.7, 1.0):
        for ps in (0.008, 0.015, 0.025):
            sets[f"sweep_{q}_{ps}"] = preset("two-mass-c-g", q=q, Ps=ps)
    out = {}
    for name, ps in sets.items():  # one ensemble needs one (n, body, aero): run each alone
        res = simulate(ps, duration_ms=280, fs_hz=FS)
        reg = classify_regimes(res.edges[:, -512:], FS, diverged=res.diverged)
        out[name] = (reg.regime[0], reg.lr_ratio[0])
    return out


def test_model_regimes(model_runs):
    assert model_runs["seg"] == ("periodic", "1:1")
    assert model_runs["global"][0] == "irregular"  # docs/model.md §6: aero = global is irregular
    assert model_runs["below_onset"][0] == "damped"
    assert model_runs["unstable"][0] == "diverged"
    assert model_runs["two_mass_q1"] == ("periodic", "1:1")


def test_two_mass_sweep_leaves_periodic_at_small_q_raised_ps(model_runs):
    assert model_runs["sweep_0.3_0.008"] == ("periodic", "1:1")  # locked down to Q = 0.3
    assert model_runs["sweep_0.4_0.015"][0] == "subharmonic"      # the period-2 orbit
    other = [k for k, v in model_runs.items() if k.startswith("sweep") and v != ("periodic", "1:1")]
    assert other and all(float(k.split("_")[1]) <= 0.4 for k in other)


def test_two_mass_unlocked_folds_at_q03_ps0015():
    """Q = 0.3, Ps = 0.015: the folds unlock (docs/model.md reading). The two-mass-c-g model
    needs ~0.5 s to leave its start transient there (at 280 ms it still looks locked), so
    this run is 1 s long and the regime is judged on its last 256 ms."""
    pytest.importorskip("taichi")
    from vfensemble.model.params import preset
    from vfensemble.run.simulate import simulate

    res = simulate(preset("two-mass-c-g", q=0.3, Ps=0.015), duration_ms=1000, fs_hz=FS)
    reg = classify_regimes(res.edges[:, -512:], FS, diverged=res.diverged)
    assert reg.regime[0] == "quasiperiodic" and reg.lr_ratio[0] == "unlocked"
    # the left fold runs near twice the right one's rate, but not locked at 2:1
    assert 1.9 < reg.f_left_hz[0] / reg.f_right_hz[0] < 2.2


# --- Measurement noise, short windows and the one `sustained` rule.

PX_CM = 1.2 / 256  # the twins' pixel (twins.pixel_cm())
PERIODIC_TWINS = ("H1", "H3", "P1", "N2", "N3", "U2", "U4")


def test_sustained_is_one_rule_for_members_and_channels():
    from vfensemble.analysis.regimes import sustained

    x = np.stack([member(fold(191.5), fold(191.5)),
                  member(fold(191.5) * np.exp(-20 * T), fold(191.5) * np.exp(-20 * T)),
                  member(fold(191.5) * 1e-4, fold(191.5) * 1e-4)])
    assert sustained(x).tolist() == [True, False, False]  # limit cycle, decay, below floor
    assert sustained(x, diverged=np.array([True, False, False])).tolist() == [False] * 3
    # per channel: (channels, samples, 1)
    per_ch = sustained(np.moveaxis(x[1], 1, 0)[:, :, None])
    assert per_ch.shape == (6,) and not per_ch.any()
    rng = np.random.default_rng(0)
    noise = rng.standard_normal((512, 6)) * PX_CM
    sigma = np.full(6, PX_CM)
    # Pure camera noise is sustained only if the noise is not allowed for.
    assert sustained(noise) and not sustained(noise, noise=sigma)
    assert sustained(x[0] + noise, noise=sigma)


def test_noise_floor_recovers_a_known_noise():
    from vfensemble.analysis.noise import noise_floor

    rng = np.random.default_rng(1)
    clean = np.stack([member(fold(191.5), fold(191.5, 0.045, 0.3)),
                      member(fold(173.3), fold(191.5, 0.045))])
    for sd in (0.5 * PX_CM, 2 * PX_CM):
        est = noise_floor(clean + sd * rng.standard_normal(clean.shape))
        assert est.shape == (2, 6)
        assert np.all(np.abs(est / sd - 1) < 0.2), est / sd
    assert np.all(noise_floor(clean) < 0.05 * PX_CM)  # the lines leave the median alone


def test_too_short_windows_are_unavailable_not_an_error():
    x = np.stack([member(fold(191.5), fold(191.5))] * 2)
    r = classify_regimes(x[:, :10], FS, diverged=np.array([False, True]))
    assert list(r.regime) == ["unavailable", "diverged"] and r.lr_ratio[0] == ""
    # 15 ms: 16 samples or more, but under three cycles
    r = classify_regimes(x[:, :30], FS)
    assert list(r.regime) == ["unavailable"] * 2
    assert r.counts()["periodic"] == 0


def test_shipped_noisy_twins():
    """The 1 px twins: periodic sets stay periodic, H2 and N4 (irregular orbits) irregular.
    H4, N1 and U3 are periodic orbits that the noise-free classifier calls irregular at
    2000 Hz only by the wobble of their sampled maxima (see test_sampling_wobble_sets)."""
    from vfensemble.tuning.twins import SYNTHETIC_DIR
    from vfensemble.waveform import read_waveform

    names = PERIODIC_TWINS + ("H2", "N4")
    x = np.stack([read_waveform(f"{SYNTHETIC_DIR}/{s}.csv").data for s in names])
    r = classify_regimes(x, FS)
    got = dict(zip(names, r.regime, strict=True))
    assert all(got[s] == "periodic" for s in PERIODIC_TWINS), got
    assert got["H2"] == "irregular" and got["N4"] == "irregular", got
    assert np.all(np.abs(r.noise.max(axis=1) / PX_CM - 1.05) < 0.25)  # 1 px + quantization
    assert np.all(r.periodic_excess[: len(PERIODIC_TWINS)] < 1.4)


@pytest.fixture(scope="module")
def global_runs():
    pytest.importorskip("taichi")
    from vfensemble.model.params import nominal, subject
    from vfensemble.run.simulate import simulate

    names = ["nominal", "H1", "U4", "H2", "N4"]
    sets = [nominal(aero="global")] + [subject(s) for s in names[1:]]
    res = simulate(sets, duration_ms=280, fs_hz=FS)
    below = simulate(nominal(aero="segment").replace(Ps=0.0005), duration_ms=280, fs_hz=FS)
    tails = np.concatenate([res.edges[:, -512:], below.edges[:, -512:]])
    return names + ["below_onset"], tails


def test_simulated_regimes_with_known_noise(global_runs):
    """Gaussian noise of 0.5 px (plus pixel quantization) on simulated trajectories: the clean
    classification holds (limit cycles periodic, the irregular sets irregular, a decaying run
    damped), and so does pure noise of that size (damped: nothing vibrates)."""
    names, clean = global_runs
    expect = ["irregular", "periodic", "periodic", "irregular", "irregular", "damped"]
    assert list(classify_regimes(clean, FS).regime) == expect
    for seed in (0, 1):
        rng = np.random.default_rng(seed)
        noisy = np.rint(clean / PX_CM + 0.5 * rng.standard_normal(clean.shape)) * PX_CM
        r = classify_regimes(noisy, FS)
        assert list(r.regime) == expect, (seed, dict(zip(names, r.regime, strict=True)))
        assert list(r.lr_ratio[1:3]) == ["1:1", "1:1"]
    pure = np.random.default_rng(2).standard_normal((1, 512, 6)) * PX_CM
    assert classify_regimes(pure, FS).regime[0] == "damped"


def test_sampling_wobble_sets_are_periodic_when_finely_sampled():
    """H4, N1, U3 (aero = global): irregular at 2000 Hz noise-free (sampled maxima wobble by
    7-12 % of the peak-to-peak), periodic at 20 kHz (< 0.5 %) and their 1 px twins periodic:
    the noise-robust verdict on the twins is the orbit's."""
    pytest.importorskip("taichi")
    from vfensemble.model.params import subject
    from vfensemble.run.simulate import simulate
    from vfensemble.tuning.twins import SYNTHETIC_DIR
    from vfensemble.waveform import read_waveform

    names = ("H4", "N1", "U3")
    res = simulate([subject(s) for s in names], duration_ms=280, fs_hz=20000.0)
    fine = classify_regimes(res.edges[:, -5120:], 20000.0)
    coarse = classify_regimes(res.edges[:, ::10][:, -512:], FS)
    twins = classify_regimes(
        np.stack([read_waveform(f"{SYNTHETIC_DIR}/{s}.csv").data for s in names]), FS)
    assert list(fine.regime) == ["periodic"] * 3
    assert list(coarse.regime) == ["irregular"] * 3
    assert list(twins.regime) == ["periodic"] * 3


def test_summary_of_short_runs_marks_the_regime_unavailable():
    pytest.importorskip("taichi")
    from vfensemble.model.params import subject
    from vfensemble.run.simulate import simulate
    from vfensemble.run.summary import summarize

    for duration in (1.0, 5.0, 20.0):
        s = summarize(simulate(subject("H1"), duration_ms=duration, fs_hz=FS), 0)
        assert s["regime"] is None and s["unavailable"]["regime"], (duration, s)
        if duration < 16:  # fewer than 16 samples in the tail window
            assert s["unavailable"]["sustained"]
            assert all(ch["sustained"] is None for ch in s["channels"].values())
    s = summarize(simulate(subject("H1"), duration_ms=280, fs_hz=FS), 0)
    assert s["regime"] == "periodic" and "regime" not in s["unavailable"]
    assert all(ch["sustained"] for ch in s["channels"].values())
