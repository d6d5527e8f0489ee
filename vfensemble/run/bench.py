"""`vfensemble bench`: ensemble throughput of the Taichi kernel against scipy.

Integrates seven-mass ensembles (nominal set with ±10% jitter on m and k, seeded) for
280 ms at the default dt and reports members/s, member-steps/s, simulated seconds per wall
second and the peak resident memory during each run; in the same run it times scipy's
solve_ivp (RK45, rtol 1e-6, the plain-numpy right-hand side) on 3 members, and the
vectorized regime analysis of (at most) 10,000 members' 256 ms tails against their simulation.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from ..model.ensemble import Ensemble
from ..model.params import nominal
from .simulate import DEFAULT_DT_MS, initial_state, iter_chunks, step_plan


class PeakRSS:
    """Samples this process's resident set size (VmRSS) in a thread: the peak of one run."""

    def __init__(self, interval_s: float = 0.02) -> None:
        self.interval = interval_s
        self.peak_kb = 0
        self._stop = threading.Event()

    @staticmethod
    def current_kb() -> int:
        try:
            with open("/proc/self/status") as fh:
                for line in fh:
                    if line.startswith("VmRSS:"):
                        return int(line.split()[1])
        except OSError:
            pass
        import resource

        return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak_kb = max(self.peak_kb, self.current_kb())
            self._stop.wait(self.interval)

    def __enter__(self) -> PeakRSS:
        self.peak_kb = self.current_kb()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._thread.join()
        self.peak_kb = max(self.peak_kb, self.current_kb())


def bench_ensemble(n_members: int, seed: int = 0) -> Ensemble:
    base = nominal()
    rng = np.random.default_rng(seed)
    jitter = rng.uniform(0.9, 1.1, (n_members, 2, 2, 3))
    return Ensemble.from_arrays(3, base=base, m=base.m[None] * jitter,
                                k=base.k[None] * rng.uniform(0.9, 1.1, (n_members, 2, 2, 3)))


ANALYSIS_MEMBERS = 10000  # the yardstick: 10,000 members of 256 ms


def time_taichi(n_members: int, duration_ms: float, dt_ms: float, budget_mb: float,
                keep_tail: int = 0) -> tuple[dict[str, Any], np.ndarray | None]:
    """Time one ensemble; keep the last `keep_tail` samples of at most ANALYSIS_MEMBERS
    members for the analysis timing (so that the memory reported stays the chunks')."""
    ens = bench_ensemble(n_members)
    n_samples, _, n_steps = step_plan(duration_ms, dt_ms, 2000.0)
    tails = []
    with PeakRSS() as rss:
        t0 = time.perf_counter()
        for _, chunk in iter_chunks(ens, duration_ms=duration_ms, dt_ms=dt_ms,
                                    budget_mb=budget_mb):
            kept = sum(t.shape[0] for t in tails)
            if keep_tail and kept < ANALYSIS_MEMBERS:
                tails.append(chunk.edges[:ANALYSIS_MEMBERS - kept, -keep_tail:].copy())
        seconds = time.perf_counter() - t0
    run = {"n_members": n_members, "seconds": seconds,
           "members_per_s": n_members / seconds,
           "member_steps_per_s": n_members * n_steps / seconds,
           "simulated_s_per_wall_s": n_members * duration_ms * 1e-3 / seconds,
           "peak_rss_mb": rss.peak_kb / 1024.0}
    return run, (np.concatenate(tails) if tails else None)


def time_scipy(n_members: int, duration_ms: float) -> dict[str, Any]:
    from scipy.integrate import solve_ivp

    from ..model.reference import Reference

    ens = bench_ensemble(n_members, seed=1)
    y0 = initial_state(ens)
    t0 = time.perf_counter()
    steps = 0
    for i in range(n_members):
        ref = Reference(ens.member(i))
        sol = solve_ivp(ref.rhs, (0.0, duration_ms), y0[i], method="RK45", rtol=1e-6,
                        atol=1e-9)
        steps += sol.t.size - 1
    seconds = time.perf_counter() - t0
    return {"n_members": n_members, "seconds": seconds, "members_per_s": n_members / seconds,
            "steps_per_member": steps / n_members}


def run_bench(sizes: tuple[int, ...] = (1, 1000, 10000), duration_ms: float = 280.0,
              dt_ms: float | None = None, budget_mb: float = 2000.0,
              scipy_members: int = 3, analysis: bool = True) -> dict[str, Any]:
    dt_ms = DEFAULT_DT_MS if dt_ms is None else dt_ms
    time_taichi(1, 5.0, dt_ms, budget_mb)  # compile outside the timings
    runs = []
    tail = None
    analysed = min(sizes, key=lambda n: (abs(n - ANALYSIS_MEMBERS), -n))
    for n in sizes:
        run, t = time_taichi(n, duration_ms, dt_ms, budget_mb,
                             keep_tail=512 if analysis and n == analysed else 0)
        runs.append(run)
        tail = t if t is not None else tail
    sp = time_scipy(scipy_members, duration_ms)
    best = max(runs, key=lambda r: r["n_members"])
    from .yardstick import machine

    out: dict[str, Any] = {
        "model": "seven-mass", "dt_ms": dt_ms, "duration_ms": duration_ms,
        "machine": machine(), "runs": runs, "scipy": sp,
        "speedup_vs_scipy": best["members_per_s"] / sp["members_per_s"],
    }
    per_member = [r["seconds"] / r["n_members"] for r in runs if r["n_members"] >= 1000]
    if len(per_member) >= 2:
        out["per_member_cost_spread"] = max(per_member) / min(per_member) - 1.0
    if analysis and tail is not None:
        from ..analysis.regimes import classify_regimes

        t0 = time.perf_counter()
        classify_regimes(tail, 2000.0)
        a_s = time.perf_counter() - t0
        sim = next(r for r in runs if r["n_members"] == analysed)
        sim_s = sim["seconds"] * tail.shape[0] / sim["n_members"]
        out["analysis"] = {"n_members": int(tail.shape[0]), "tail_ms": tail.shape[1] / 2.0,
                           "seconds": a_s,
                           "ratio_to_simulation": a_s / sim_s}
    return out


def format_bench(res: dict[str, Any]) -> str:
    mach = res["machine"]
    lines = [f"{res['model']}: {res['duration_ms']:g} ms at dt {res['dt_ms']:g} ms "
             f"({int(round(res['duration_ms'] / res['dt_ms']))} RK4 steps per member) on "
             f"{mach['cpu']}, LLVM target {mach['llvm_target'] or '?'} "
             f"({mach['vector_bits']}-bit vectors{', FMA' if mach.get('fma') else ''})",
             f"{'members':>9} {'seconds':>9} {'members/s':>11} {'M steps/s':>10} "
             f"{'sim s/s':>9} {'peak MB':>8}"]
    for r in res["runs"]:
        lines.append(f"{r['n_members']:>9} {r['seconds']:>9.2f} {r['members_per_s']:>11.1f} "
                     f"{r['member_steps_per_s'] / 1e6:>10.2f} "
                     f"{r['simulated_s_per_wall_s']:>9.1f} {r['peak_rss_mb']:>8.0f}")
    sp = res["scipy"]
    lines.append(f"scipy solve_ivp RK45 rtol 1e-6 (numpy RHS): {sp['members_per_s']:.2f} "
                 f"members/s ({sp['steps_per_member']:.0f} steps/member)")
    lines.append(f"speedup vs scipy: {res['speedup_vs_scipy']:.0f}x")
    if "per_member_cost_spread" in res:
        lines.append(f"per-member cost spread over N >= 1000: "
                     f"{100 * res['per_member_cost_spread']:.1f}%")
    if "analysis" in res:
        a = res["analysis"]
        lines.append(f"regime analysis of {a['n_members']} members x {a['tail_ms']:g} ms: "
                     f"{a['seconds']:.2f} s"
                     f" = {a['ratio_to_simulation']:.3f} of their simulation time")
    return "\n".join(lines)
