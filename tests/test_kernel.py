"""The Taichi integrator against the plain-numpy reference and physical properties."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vfensemble.kernels import StateLayout, build
from vfensemble.kernels.target import current as current_target
from vfensemble.model.ensemble import Ensemble
from vfensemble.model.params import nominal, preset, subject
from vfensemble.model.reference import Reference
from vfensemble.run.simulate import initial_state, simulate


def five_segments():
    """An n = 5 chain (after Wong et al. 1991): the nominal cover split over five segments."""
    from vfensemble.model.params import ParameterSet

    n, nom = 5, nominal()

    def per_layer(a, count=n, scale=1.0):
        return np.broadcast_to(a[:, :, :1] * scale, (2, 2, count)).copy()

    return ParameterSet(
        m=per_layer(nom.m, scale=0.6), k=per_layer(nom.k, scale=0.6),
        kappa_s=np.full((2, n), 0.6 * 0.00067), kappa=per_layer(nom.kappa, n + 1),
        c=per_layer(nom.c, scale=0.6),
        d=np.broadcast_to(np.linspace(0.0045, 0.032, n), (2, 2, n)).copy(),
        zeta_open=np.full((2, 2, n), 0.4), zeta_closed=np.full((2, 2, n), 0.8),
        m_body=nom.m_body, k_body=nom.k_body, zeta_body=nom.zeta_body,
        L=np.full(n, 0.24), w=np.full(n, 0.15), Ps=0.008, name="five")


CASES = [
    ("nominal global", lambda: nominal()),
    ("nominal segment", lambda: nominal(aero="segment")),
    ("nominal body fixed", lambda: nominal(body="fixed")),
    ("H1", lambda: subject("H1")),
    ("P1", lambda: subject("P1")),
    ("N3 segment", lambda: subject("N3", aero="segment")),
    ("U2", lambda: subject("U2")),
    ("two-mass Q=0.6", lambda: preset("two-mass", q=0.6)),
    ("two-mass segment", lambda: preset("two-mass", aero="segment")),
    ("three-mass", lambda: preset("three-mass")),
    ("five segments", five_segments),
]


def reference_states(ps, duration_ms, dt_ms, fs_hz=2000.0, y0=None):
    ens = Ensemble.from_sets([ps])
    y0 = initial_state(ens)[0] if y0 is None else y0
    decim = int(round(1000.0 / fs_hz / dt_ms))
    n_samples = int(duration_ms * fs_hz / 1000.0)
    Y = Reference(ps).rk4(y0, dt_ms, (n_samples - 1) * decim, decim)
    return Y


@pytest.mark.parametrize("name,make", CASES, ids=[c[0] for c in CASES])
def test_taichi_equals_numpy_rk4(name, make):
    ps = make()
    res = simulate([ps], duration_ms=15.0, dt_ms=0.01, states=True)
    Y = reference_states(ps, 15.0, 0.01)
    ref = Reference(ps)
    scale = np.abs(Y).max()
    np.testing.assert_allclose(res.states[0], Y, rtol=0, atol=1e-10 * scale)
    edges = np.array([ref.observe(y) for y in Y])
    np.testing.assert_allclose(res.edges[0], edges, rtol=0, atol=1e-10 * np.abs(edges).max())
    assert not res.diverged[0]


@pytest.mark.parametrize("ps_name", ["nominal", "H1", "U4"])
def test_taichi_vs_dop853_first_20ms(ps_name):
    """Within the convergence study's bounds (docs/readings.md, "Choosing dt"): a few 1e-4 cm
    at dt 0.005 ms."""
    ps = nominal() if ps_name == "nominal" else subject(ps_name)
    ens = Ensemble.from_sets([ps])
    ref = Reference(ps)
    t_eval = np.arange(40) * 0.5
    sol = solve_ivp(ref.rhs, (0, t_eval[-1]), initial_state(ens)[0], method="DOP853",
                    rtol=1e-10, atol=1e-13, max_step=0.002, t_eval=t_eval)
    edges_ref = np.array([ref.observe(y) for y in sol.y.T])
    res = simulate([ps], duration_ms=20.0, dt_ms=0.005)
    assert np.abs(res.edges[0] - edges_ref).max() < 1e-3


def _errors_vs_dt(ps, y0, dts, duration_ms, dt_ref):
    ens = Ensemble.from_sets([ps])
    ref = simulate(ens, duration_ms=duration_ms, dt_ms=dt_ref, y0=y0[None],
                   states=True, fs_hz=1000.0 / 0.08).states[0]
    errs = []
    for dt in dts:
        got = simulate(ens, duration_ms=duration_ms, dt_ms=dt, y0=y0[None], states=True,
                       fs_hz=1000.0 / 0.08).states[0]
        errs.append(np.abs(got - ref).max())
    return np.array(errs)


def test_fourth_order_on_a_smooth_case():
    """Ps = 0 from a small displaced start: no collision, no pressure or ζ switch."""
    ps = nominal().replace(Ps=0.0)
    sl = StateLayout(3)
    y0 = np.zeros(sl.size)
    y0[sl.pos(0, 0, 1)] = 0.003
    y0[sl.pos(1, 1, 2)] = -0.002
    dts = np.array([0.08, 0.04, 0.02])
    errs = _errors_vs_dt(ps, y0, dts, 10.0, 0.0025)
    order = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert 3.7 < order < 4.3, (order, errs)


def test_first_order_through_contact_and_pressure_switches():
    """docs/model.md §6: through the switches fixed-step RK4 is only first order (measured ~1-2)."""
    ps = nominal()
    y0 = initial_state(Ensemble.from_sets([ps]))[0]
    dts = np.array([0.04, 0.02, 0.01])
    errs = _errors_vs_dt(ps, y0, dts, 8.0, 0.0005)
    order = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert 0.5 < order < 2.5, (order, errs)


@pytest.mark.parametrize("make", [lambda: subject("P1"), lambda: subject("U1", aero="segment"),
                                  lambda: preset("two-mass", q=0.5)])
def test_mirror_symmetry(make):
    ps = make()
    a = simulate([ps], duration_ms=40.0, dt_ms=0.01).edges[0]
    b = simulate([ps.mirrored()], duration_ms=40.0, dt_ms=0.01).edges[0]
    n = ps.n
    np.testing.assert_allclose(a[:, :n], -b[:, n:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(a[:, n:], -b[:, :n], rtol=0, atol=1e-12)


def test_symmetric_parameters_give_symmetric_edges():
    e = simulate([nominal()], duration_ms=40.0, dt_ms=0.01).edges[0]
    np.testing.assert_allclose(e[:, :3], -e[:, 3:], rtol=0, atol=1e-12)


def test_member_alone_equals_member_in_a_random_ensemble(rng):
    base = subject("H3")
    m = base.m[None] * rng.uniform(0.6, 1.6, (999, 2, 2, 3))
    k = base.k[None] * rng.uniform(0.3, 2.0, (999, 2, 2, 3))
    crowd = Ensemble.from_arrays(3, base=base, m=m, k=k, Ps=rng.uniform(0.0, 0.03, 999))
    values = np.insert(crowd.values, 517, base.to_vector(), axis=0)
    ens = Ensemble(values, 3)
    together = simulate(ens, duration_ms=20.0, dt_ms=0.01).edges[517]
    alone = simulate([base], duration_ms=20.0, dt_ms=0.01).edges[0]
    np.testing.assert_array_equal(together, alone)


def test_lanes_are_the_default_on_the_cpu_for_small_n_only():
    from vfensemble.kernels import LANES, LANES_MAX_N
    from vfensemble.kernels.body_cover import LANES_512, default_lanes

    # one 512-bit register of float64 lanes where the vectorizer plans with 512 bits
    w = LANES_512 if current_target().vector_bits == 512 else LANES
    assert [default_lanes(n) for n in (1, 3, 4, 5)] == [w, w, 0, 0]
    assert LANES_MAX_N == 3 and default_lanes(3, "cuda") == 0


def test_lanes_and_one_member_forms_agree():
    """The SIMD-lanes kernel (the CPU default for n = 3) and the one-member form: the same
    equations, the same divergence step, outputs equal but for rounding (FMA contraction
    differs between vector and scalar code)."""
    from vfensemble.kernels import LANES, run_chunk

    good = [subject(s) for s in ("H1", "P2", "U3")]
    bad = nominal().replace(m=np.full((2, 2, 3), 1e-6), k=np.full((2, 2, 3), 1e-6),
                            kappa=np.zeros((2, 2, 4)), kappa_s=np.zeros((2, 3)), Ps=50.0)
    ens = Ensemble.from_sets(good[:2] + [bad] + good[2:] + [nominal()])  # 5: not a block
    y0 = initial_state(ens)
    out = [run_chunk(ens.values, 3, "moving", "global", y0, 1500, 10, 0.01, 151,
                     want_states=True, lanes=lanes) for lanes in (LANES, 0)]
    np.testing.assert_array_equal(out[0].diverged_step, out[1].diverged_step)
    assert list(out[0].diverged_step >= 0) == [False, False, True, False, False]
    healthy = [0, 1, 3, 4]
    for a, b in ((out[0].edges, out[1].edges), (out[0].states, out[1].states),
                 (out[0].final_state, out[1].final_state)):
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
        a, b = a[healthy], b[healthy]
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.abs(b).max())
    # the stopped member's final state is the one at which it left the bound
    np.testing.assert_allclose(out[0].final_state[2], out[1].final_state[2], rtol=1e-6)
    assert np.abs(out[0].final_state[2, :StateLayout(3).n_pos]).max() > 1.0


def _energy_series(ps, y0, duration_ms=20.0, dt_ms=0.005):
    res = simulate([ps], duration_ms=duration_ms, dt_ms=dt_ms, y0=y0[None], states=True)
    ref = Reference(ps)
    return np.array([ref.energy(y) for y in res.states[0]]), res


def test_energy_conserved_without_pressure_and_damping():
    ps = nominal().replace(Ps=0.0, zeta_open=np.zeros((2, 2, 3)),
                           zeta_closed=np.zeros((2, 2, 3)), zeta_body=np.zeros(2))
    sl = StateLayout(3)
    y0 = np.zeros(sl.size)
    y0[sl.pos(0, 0, 0)] = 0.002
    y0[sl.pos(1, 1, 1)] = 0.003
    y0[sl.body(0)] = 0.001
    E, res = _energy_series(ps, y0)
    g = (res.states[0][:, [sl.pos(1, l, i) for l in range(2) for i in range(3)]]
         + res.states[0][:, [sl.pos(0, l, i) for l in range(2) for i in range(3)]])
    assert (g + 2 * ps.d[0].ravel() > 0).all()  # never in contact
    assert np.abs(E / E[0] - 1).max() < 1e-8


def test_energy_decays_with_damping():
    ps = nominal().replace(Ps=0.0)
    sl = StateLayout(3)
    y0 = np.zeros(sl.size)
    y0[sl.pos(0, 0, 0)] = 0.002
    y0[sl.pos(1, 1, 1)] = 0.003
    E, _ = _energy_series(ps, y0)
    assert (np.diff(E) < 0).all()
    assert E[-1] < 0.2 * E[0]


def test_nominal_sustains_and_lower_mass_leads_upper():
    """Thesis Fig. 3.4: sustained within a few cycles, lower masses leading in phase."""
    fs = 20000.0
    res = simulate([nominal(aero="segment")], duration_ms=100.0, fs_hz=fs, states=True)
    e = res.edges[0]
    first, last = np.ptp(e[-400:-200, 1]), np.ptp(e[-200:, 1])
    assert last > 0.03 and last > 0.9 * first
    sl = StateLayout(3)
    lo = res.states[0][-1000:, sl.pos(0, 0, 1)]
    up = res.states[0][-1000:, sl.pos(0, 1, 1)]
    lo, up = lo - lo.mean(), up - up.mean()
    lags = np.arange(-40, 41)  # ±2 ms, less than half a period
    corr = [np.dot(lo[50:-50], np.roll(up, -lag)[50:-50]) for lag in lags]
    best = lags[int(np.argmax(corr))]
    assert best > 0  # the upper mass repeats the lower one's motion later


def test_divergence_is_flagged_and_isolated():
    good = nominal()
    # a negative-stiffness-like blow-up: enormous pressure on a tiny, soft mass
    bad = nominal().replace(m=np.full((2, 2, 3), 1e-6), k=np.full((2, 2, 3), 1e-6),
                            kappa=np.zeros((2, 2, 4)), kappa_s=np.zeros((2, 3)), Ps=50.0)
    res = simulate([good, bad, good], duration_ms=20.0, dt_ms=0.01)
    assert list(res.diverged) == [False, True, False]
    assert 0 < res.diverged_at_ms[1] < 20.0 and np.isnan(res.diverged_at_ms[0])
    assert np.isnan(res.edges[1, -1]).all()
    np.testing.assert_array_equal(res.edges[0], res.edges[2])
    alone = simulate([good], duration_ms=20.0, dt_ms=0.01).edges[0]
    np.testing.assert_array_equal(res.edges[0], alone)


def test_one_compiled_kernel_for_any_size_and_duration():
    simulate([nominal()], duration_ms=5.0)
    kernel = build(3, "moving", "global")
    before = len(kernel._primal.compiled_kernels)
    simulate([nominal()] * 17, duration_ms=12.5, dt_ms=0.01)
    simulate([nominal()] * 3, duration_ms=3.0, dt_ms=0.0025, fs_hz=4000.0, states=True,
             aero=True)
    assert len(kernel._primal.compiled_kernels) == before == 1


def test_chunks_equal_one_launch():
    sets = [subject(s) for s in ("H1", "H2", "P2", "N1", "U3")]
    whole = simulate(sets, duration_ms=15.0, dt_ms=0.01)
    chunked = simulate(sets, duration_ms=15.0, dt_ms=0.01, chunk_members=2)
    np.testing.assert_array_equal(whole.edges, chunked.edges)


def test_aero_outputs_follow_eq_3_6_to_3_8():
    ps = nominal()
    res = simulate([ps], duration_ms=20.0, dt_ms=0.01, aero=True, states=True)
    A = res.aero[0]
    names = res.aero_names
    a_lo, a_up = A[:, names.index("area_lower")], A[:, names.index("area_upper")]
    p = A[:, names.index("pressure_1")]
    conv = (a_lo > a_up) & (a_up > 0)
    np.testing.assert_allclose(p[conv], ps.Ps * (1 - (a_up[conv] / a_lo[conv]) ** 2))
    assert (p[(a_up >= a_lo) & (a_lo > 0)] == 0).all()
    assert (p[a_lo == 0] == 0).all()
    flow = A[:, names.index("flow")]
    np.testing.assert_allclose(flow, np.minimum(a_lo, a_up) * np.sqrt(2 * ps.Ps / 1.14e-3))


def test_offline_cache_is_on_in_the_user_cache():
    import taichi as ti

    from vfensemble.kernels.backend import cache_dir

    cfg = ti.lang.impl.current_cfg()
    assert cfg.offline_cache
    # one folder per LLVM target: kernels vectorized for one CPU are not reused on another
    target = current_target()
    assert Path(cfg.offline_cache_file_path) == cache_dir() / "taichi" / target.cache_name


def test_cache_dir_falls_back_when_not_writable(tmp_path, monkeypatch):
    from vfensemble.kernels.backend import cache_dir

    (tmp_path / "file").write_text("")
    monkeypatch.setenv("VFENSEMBLE_CACHE", str(tmp_path / "file" / "cache"))
    got = cache_dir()
    assert got.is_dir() and os.access(got, os.W_OK) and tmp_path not in got.parents


def chain(n):
    """The nominal cover split into n segments."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "compile_time", Path(__file__).resolve().parent.parent / "benchmarks" /
        "compile_time.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.chain(n)


@pytest.fixture
def looped_everywhere(monkeypatch):
    import vfensemble.kernels as kernels

    monkeypatch.setattr(kernels, "UNROLL_MAX_N", 0)


LOOPED_CASES = [
    ("nominal global", lambda: nominal()),
    ("N3 segment body fixed", lambda: subject("N3", aero="segment").replace(body="fixed")),
    ("eight segments", lambda: chain(8)),
]


@pytest.mark.parametrize("name,make", LOOPED_CASES, ids=[c[0] for c in LOOPED_CASES])
def test_looped_kernel_equals_numpy_rk4(name, make, looped_everywhere):
    ps = make()
    res = simulate([ps], duration_ms=15.0, dt_ms=0.01, states=True, aero=True)
    Y = reference_states(ps, 15.0, 0.01)
    scale = np.abs(Y).max()
    np.testing.assert_allclose(res.states[0], Y, rtol=0, atol=1e-10 * scale)
    edges = np.array([Reference(ps).observe(y) for y in Y])
    np.testing.assert_allclose(res.edges[0], edges, rtol=0, atol=1e-10 * np.abs(edges).max())
    unrolled = simulate([ps], duration_ms=15.0, dt_ms=0.01, aero=True) if ps.n <= 5 else None
    if unrolled is not None:  # same aerodynamic outputs as the unrolled kernel
        np.testing.assert_allclose(res.aero[0], unrolled.aero[0], rtol=0,
                                   atol=1e-10 * np.abs(unrolled.aero[0]).max())


def test_large_n_runs_the_looped_kernel_alone_and_in_a_crowd(rng):
    from vfensemble.kernels import UNROLL_MAX_N, build_looped

    n = 8
    assert n > UNROLL_MAX_N
    base = chain(n)
    crowd = [base.scaled(m=f) for f in rng.uniform(0.8, 1.2, 6)]
    bad = base.replace(m=np.full((2, 2, n), 1e-6), k=np.full((2, 2, n), 1e-6),
                       kappa=np.zeros((2, 2, n + 1)), kappa_s=np.zeros((2, n)), Ps=50.0)
    res = simulate(crowd[:3] + [base, bad] + crowd[3:], duration_ms=20.0, dt_ms=0.01)
    alone = simulate([base], duration_ms=20.0, dt_ms=0.01)
    np.testing.assert_array_equal(res.edges[3], alone.edges[0])
    assert list(res.diverged) == [False] * 4 + [True] + [False] * 3
    assert np.isnan(res.edges[4, -1]).all() and np.isfinite(res.edges[[0, 1, 2, 3, 5]]).all()
    assert len(build_looped(n, "moving", "global")._primal.compiled_kernels) == 1


def test_a_stale_taichi_cache_lock_is_dropped_a_fresh_one_kept(tmp_path):
    """A process killed while Taichi held its cache lock leaves the file; later starts would
    wait on it and warn. init drops locks older than a minute, never a fresh one."""
    import os
    import time

    from vfensemble.kernels.backend import drop_stale_cache_locks

    (tmp_path / "ticache").mkdir()
    stale, fresh = tmp_path / "ticache" / "ticache.lock", tmp_path / "other.lock"
    stale.touch()
    fresh.touch()
    old = time.time() - 120
    os.utime(stale, (old, old))
    assert drop_stale_cache_locks(tmp_path) == [stale]
    assert not stale.exists() and fresh.exists()
