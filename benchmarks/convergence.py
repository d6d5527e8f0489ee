"""Convergence study that chooses the default RK4 step (issue: core, section 3).

For several parameter sets and both aero modes, compares the Taichi RK4 at
dt = 0.02, 0.01, 0.005, 0.0025, 0.001 ms with scipy's DOP853 (rtol 1e-10, atol 1e-13,
max_step 0.001 ms) on the plain-numpy right-hand side:

(a) the largest observed-edge deviation over the first 20 ms (cm);
(b) for sets on a clean limit cycle, the first-harmonic frequency of the 256 ms window
    (24-280 ms) against the reference's, relative.

Usage: python benchmarks/convergence.py [--quick] [--out benchmarks/results]
Writes convergence.json and convergence.md (the table in docs/readings.md, "Choosing dt").
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from vfensemble.analysis.spectra import interpolated_fft
from vfensemble.model.ensemble import Ensemble
from vfensemble.model.params import nominal, subject
from vfensemble.model.reference import Reference
from vfensemble.run.simulate import initial_state, simulate

DTS = (0.02, 0.01, 0.005, 0.0025, 0.001)
FS = 2000.0


def reference_edges(ps, t_end_ms: float, max_step: float = 0.001) -> np.ndarray:
    ref = Reference(ps)
    y0 = initial_state(Ensemble.from_sets([ps]))[0]
    t_eval = np.arange(int(round(t_end_ms * FS / 1000.0))) / FS * 1000.0
    sol = solve_ivp(ref.rhs, (0.0, t_eval[-1]), y0, method="DOP853", rtol=1e-10,
                    atol=1e-13, max_step=max_step, t_eval=t_eval)
    if not sol.success:
        raise RuntimeError(sol.message)
    return np.array([ref.observe(y) for y in sol.y.T])


def f0_tail(edges: np.ndarray) -> float:
    tail = edges[-512:, 1]  # left medial, 256 ms at 2 kHz
    return float(interpolated_fft(tail, FS, n_fft=512).f0_hz)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer sets, no long references")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    args = ap.parse_args()
    cases = [("nominal", "global"), ("nominal", "segment"), ("H1", "global"),
             ("H1", "segment"), ("P1", "global"), ("N1", "global"), ("U4", "global"),
             ("U4", "segment")]
    # Sets on a clean limit cycle at every dt (benchmarks/regimes_table.py): the others are
    # irregular, and their long-time frequencies differ between correct integrators.
    limit_cycles = [("nominal", "segment"), ("H1", "global"), ("N3", "global"),
                    ("U4", "global"), ("U4", "segment")]
    if args.quick:
        cases = cases[:3]
        limit_cycles = limit_cycles[:1]
    rows = []
    for name, aero in cases:
        ps = nominal(aero=aero) if name == "nominal" else subject(name, aero=aero)
        t0 = time.perf_counter()
        ref = reference_edges(ps, 20.0)
        t_ref = time.perf_counter() - t0
        row = {"set": name, "aero": aero, "reference_s": round(t_ref, 2), "dev20_cm": {}}
        for dt in DTS:
            edges = simulate([ps], duration_ms=20.0, dt_ms=dt, fs_hz=FS).edges[0]
            row["dev20_cm"][str(dt)] = float(np.abs(edges - ref).max())
        rows.append(row)
        print(name, aero, row["dev20_cm"], flush=True)
    freq_rows = []
    for name, aero in limit_cycles:
        ps = nominal(aero=aero) if name == "nominal" else subject(name, aero=aero)
        ref = reference_edges(ps, 280.0, max_step=0.0025)
        f_ref = f0_tail(ref)
        row = {"set": name, "aero": aero, "f0_ref_hz": f_ref, "f0_rel_err": {}}
        for dt in DTS:
            edges = simulate([ps], duration_ms=280.0, dt_ms=dt, fs_hz=FS).edges[0]
            row["f0_rel_err"][str(dt)] = abs(f0_tail(edges) - f_ref) / f_ref
        freq_rows.append(row)
        print(name, aero, f_ref, row["f0_rel_err"], flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "convergence.json").write_text(json.dumps(
        {"dts_ms": DTS, "first_20ms": rows, "limit_cycle_f0": freq_rows}, indent=2))
    head = "| set | aero | " + " | ".join(f"dt {dt:g}" for dt in DTS) + " |"
    sep = "|---|---|" + "---|" * len(DTS)
    md = ["(a) largest edge deviation over the first 20 ms vs DOP853 (cm)", "", head, sep]
    md += [f"| {r['set']} | {r['aero']} | " + " | ".join(
        f"{r['dev20_cm'][str(dt)]:.1e}" for dt in DTS) + " |" for r in rows]
    md += ["", "(b) first-harmonic frequency of the 256 ms window, relative error vs DOP853",
           "", head.replace("| set | aero |", "| set | aero | f0 (Hz) |"),
           sep + "---|"]
    md += [f"| {r['set']} | {r['aero']} | {r['f0_ref_hz']:.2f} | " + " | ".join(
        f"{r['f0_rel_err'][str(dt)]:.1e}" for dt in DTS) + " |" for r in freq_rows]
    (args.out / "convergence.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
