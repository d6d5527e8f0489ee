"""Regimes of the nominal set and the 14 Wei subjects in both aero modes (docs/readings.md).

Usage: python benchmarks/regimes_table.py [--dt MS] [--collision k|3k] [--body-damping ...]
280 ms simulated, regimes on the last 256 ms (vfensemble.analysis.regimes).
"""

from __future__ import annotations

import argparse

import numpy as np

from vfensemble.analysis.regimes import classify_regimes, first_harmonics
from vfensemble.model.params import nominal, subject, subject_ids
from vfensemble.run.simulate import simulate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dt", type=float, default=None)
    ap.add_argument("--collision", default="k")
    ap.add_argument("--body-damping", default="nominal")
    args = ap.parse_args()
    names = ["nominal", *subject_ids()]
    print("| set | aero global | f0 (Hz) | aero segment | f0 (Hz) |")
    print("|---|---|---|---|---|")
    rows = {}
    for aero in ("global", "segment"):
        sets = [nominal(aero=aero)] + [
            subject(s, aero=aero, collision=args.collision, body_damping=args.body_damping)
            for s in subject_ids()]
        res = simulate(sets, duration_ms=280.0, dt_ms=args.dt)
        tail = res.edges[:, -512:]
        reg = classify_regimes(tail, 2000.0, res.diverged)
        f0, _ = first_harmonics(np.nan_to_num(tail), 2000.0)
        for i, name in enumerate(names):
            rows.setdefault(name, []).append((reg.regime[i], reg.lr_ratio[i], f0[i, 1]))
    for name in names:
        cells = []
        for regime, lr, f in rows[name]:
            label = regime + (f" {lr}" if lr and lr != "1:1" else "")
            cells += [label, f"{f:.1f}" if regime not in ("damped", "diverged") else "-"]
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
