"""Regime map of the asymmetric two-mass model over (Q, Ps).

Steinecke & Herzel (1995) map the regimes of their model over the asymmetry Q of the right
fold (eq. 2.18) and the subglottal pressure: 1:1 locking for mild asymmetry, other regimes
(subharmonic, toroidal, chaotic) for strong enough asymmetry and pressure; a secondary source
places the loss of 1:1 between Q ≈ 0.5 and 0.6. This script runs the `two-mass` preset (their
equations as written, `params.two_mass`) and, for comparison, `two-mass-c-g` (the seven-mass
model's collision form, twice their collision force) on a (Q, Ps) grid, from the rest position
with the thesis' start (every mass at 0.1 cm), RUN_MS long, the regime judged on the last
TAIL_MS (`vfensemble.analysis.regimes`).

Usage: python benchmarks/steinecke_herzel.py [--out benchmarks/results]
writes steinecke_herzel.json, steinecke_herzel.md (table) and steinecke_herzel.png (map).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from vfensemble.analysis.regimes import REGIMES, classify_regimes
from vfensemble.model.params import preset
from vfensemble.run.simulate import simulate

Q_VALUES = np.round(np.arange(0.30, 1.0001, 0.02), 3)
PS_VALUES = (0.004, 0.006, 0.008, 0.010, 0.012, 0.016, 0.020)  # g/(cm·ms²)
RUN_MS = 1500.0
TAIL_MS = 1000.0
FS_HZ = 2000.0
PRESETS = ("two-mass", "two-mass-c-g")


def regime_map(name: str, qs=Q_VALUES, pss=PS_VALUES, run_ms: float = RUN_MS,
               tail_ms: float = TAIL_MS) -> dict:
    """Regime, left:right ratio and left/right frequency of every (Q, Ps) grid point."""
    sets = [preset(name, q=float(q), Ps=ps) for ps in pss for q in qs]
    res = simulate(sets, duration_ms=run_ms, fs_hz=FS_HZ, progress=False)
    tail = int(round(tail_ms * FS_HZ / 1000.0))
    reg = classify_regimes(res.edges[:, -tail:], FS_HZ, res.diverged)
    shape = (len(pss), len(qs))
    return {"preset": name, "Q": [float(q) for q in qs], "Ps": list(pss),
            "regime": np.asarray(reg.regime).reshape(shape).tolist(),
            "lr_ratio": np.asarray(reg.lr_ratio).reshape(shape).tolist(),
            "f_left_hz": np.round(reg.f_left_hz, 2).reshape(shape).tolist(),
            "f_right_hz": np.round(reg.f_right_hz, 2).reshape(shape).tolist()}


def locked_1to1(m: dict) -> np.ndarray:
    """(Ps, Q) boolean: periodic with the folds locked 1:1."""
    return (np.array(m["regime"]) == "periodic") & (np.array(m["lr_ratio"]) == "1:1")


def table(m: dict) -> str:
    """Markdown: one row per pressure, the Q values where 1:1 is lost and their regimes."""
    ok = locked_1to1(m)
    rows = [f"| Ps (g/(cm·ms²)) | 1:1 at Q = 1 | Q where 1:1 is lost ({m['preset']}) |",
            "|---|---|---|"]
    for i, ps in enumerate(m["Ps"]):
        lost = [f"{q:.2f} {m['regime'][i][j]}"
                + (f" {m['lr_ratio'][i][j]}" if m["lr_ratio"][i][j] not in ("", "1:1") else "")
                for j, q in enumerate(m["Q"]) if not ok[i, j]]
        rows.append(f"| {ps:g} | {'yes' if ok[i, -1] else 'no'} | {', '.join(lost) or '-'} |")
    return "\n".join(rows)


def figure(maps: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    colours = ["#bbbbbb", "#7f7f7f", "#2ca02c", "#1f77b4", "#ff7f0e", "#d62728"]
    cmap = ListedColormap(colours[:len(REGIMES)])
    fig, axes = plt.subplots(1, len(maps), figsize=(6 * len(maps), 4), sharey=True,
                             constrained_layout=True)
    for ax, m in zip(np.atleast_1d(axes), maps, strict=True):
        codes = np.vectorize(REGIMES.index)(np.array(m["regime"]))
        q, ps = np.array(m["Q"]), np.array(m["Ps"]) * 100  # kPa
        im = ax.pcolormesh(q, ps, codes, cmap=cmap, vmin=-0.5, vmax=len(REGIMES) - 0.5,
                           shading="nearest")
        ax.set_title(f"{m['preset']}: regimes over (Q, Ps)")
        ax.set_xlabel("Q (right fold: masses ÷ Q, stiffnesses × Q; eq. 2.18)")
        ax.axvline(0.55, color="k", lw=0.8, ls="--")
        ax.text(0.553, ps.max(), "loss of 1:1 expected\nbetween 0.5 and 0.6", fontsize=7,
                va="top")
    np.atleast_1d(axes)[0].set_ylabel("Ps (kPa)")
    cb = fig.colorbar(im, ax=axes, ticks=range(len(REGIMES)))
    cb.ax.set_yticklabels(REGIMES)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    maps = [regime_map(name) for name in PRESETS]
    md = "\n\n".join(table(m) for m in maps)
    print(md)
    (args.out / "steinecke_herzel.json").write_text(json.dumps(maps) + "\n")
    (args.out / "steinecke_herzel.md").write_text(md + "\n")
    figure(maps, args.out / "steinecke_herzel.png")


if __name__ == "__main__":
    main()
