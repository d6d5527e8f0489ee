"""float32 kernels against float64: speed in the same run, accuracy where it matters.

    python benchmarks/precision.py [--members 1000] [--steps 28000] [--repeats 3]
                                   [--sweep default] [--out benchmarks/results/precision.json]

Taichi's floating-point type is one choice per process (`kernels.init(precision=...)`), so
each precision runs in its own child process, the two interleaved `--repeats` times for the
speed (2 threads, the yardstick's members, medians of per-repeat ratios). Accuracy:

- the 14 Appendix A sets (thesis, errata applied) simulated for 280 ms at 2 kHz: the largest
  edge difference f32 - f64 (cm), and the f0 of the glottal opening in each (Hz);
- the sweep `--sweep` (the main job's spec by default, every member): the fraction of
  members whose regime agrees, and the f0 difference on the members both call periodic.

Both against a control: the same f64 kernels without fused multiply-add, two correct float64
builds whose last bits differ, so that what f32 changes reads against what any change of
rounding changes on the irregular members.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

CHILD = r"""
import json, sys, time
import numpy as np
from vfensemble.kernels import init
precision, what, out = sys.argv[1], sys.argv[2], sys.argv[3]
init("cpu", 2, precision=precision)
if what == "speed":
    from pathlib import Path
    from vfensemble.run import yardstick as ys
    members, steps = int(sys.argv[4]), int(sys.argv[5])
    nom = ys.read_nominal(Path(sys.argv[6]))
    ens = ys.kernel_ensemble(*ys.members(members, nom), nom)
    ys.run_kernel(ens, nom, 64)  # compile, warm
    _, sec = ys.run_kernel(ens, nom, steps)
    json.dump({"seconds": sec, "member_steps_per_s": members * steps / sec}, open(out, "w"))
elif what == "sets":
    from vfensemble.model.params import subject, subject_ids
    from vfensemble.run.simulate import simulate
    ids = subject_ids()
    res = simulate([subject(i) for i in ids], duration_ms=280.0, progress=False)
    np.savez(out, edges=res.edges, ids=np.array(ids))
elif what == "sweep":
    from vfensemble.sweep.run import read_members, run_sweep
    from vfensemble.sweep import load_spec
    t0 = time.perf_counter()
    from vfensemble.data import SWEEPS
    name = sys.argv[4]
    run_sweep(load_spec(SWEEPS / f"{name}.toml" if "/" not in name else name), out,
              progress=False, threads=2)
    members = read_members(out)
    members.to_parquet(out + "/members_all.parquet")
    print(json.dumps({"seconds": time.perf_counter() - t0}))
"""


def child(precision: str, what: str, out: str, *extra: str) -> str:
    """Run CHILD for `precision`: "f64", "f32", or "f64-nofma" (f64 with every multiply and
    add rounded apart, VFENSEMBLE_FP_CONTRACT=off: the control that shows how far two
    correct float64 builds already disagree on the same members)."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    if precision == "f64-nofma":
        precision, env["VFENSEMBLE_FP_CONTRACT"] = "f64", "off"
    run = subprocess.run([sys.executable, "-c", CHILD, precision, what, out, *extra],
                         capture_output=True, text=True, env=env, timeout=3600)
    if run.returncode != 0:
        raise SystemExit(f"{precision} {what}: {run.stderr.strip().splitlines()[-1:]}")
    return run.stdout


def glottal_f0(edges: np.ndarray, fs_hz: float = 2000.0) -> np.ndarray:
    """f0 (Hz) of the mean glottal opening of each member over the last half, by the
    largest FFT bin with parabolic interpolation (enough to compare two precisions)."""
    n = edges.shape[2] // 2
    g = (edges[:, :, n:] - edges[:, :, :n]).mean(axis=2)
    g = g[:, g.shape[1] // 2:]
    g = g - g.mean(axis=1, keepdims=True)
    spec = np.abs(np.fft.rfft(g * np.hanning(g.shape[1]), n=8 * g.shape[1]))
    k = np.clip(spec[:, 1:].argmax(axis=1) + 1, 1, spec.shape[1] - 2)
    rows = np.arange(len(k))
    a, b, c = spec[rows, k - 1], spec[rows, k], spec[rows, k + 1]
    shift = 0.5 * (a - c) / np.where(a - 2 * b + c == 0, 1, a - 2 * b + c)
    return (k + shift) * fs_hz / (8 * g.shape[1])


def speed(members: int, steps: int, repeats: int, tmp: Path, yardstick: str) -> dict:
    rates: dict[str, list[float]] = {"f64": [], "f32": []}
    for r in range(repeats):
        for p in ("f64", "f32"):
            out = tmp / f"speed_{p}_{r}.json"
            child(p, "speed", str(out), str(members), str(steps), yardstick)
            rates[p].append(json.loads(out.read_text())["member_steps_per_s"])
    ratio = [b / a for a, b in zip(rates["f64"], rates["f32"], strict=True)]
    return {"members": members, "steps": steps, "repeats": repeats,
            "f64_member_steps_per_s": rates["f64"], "f32_member_steps_per_s": rates["f32"],
            "f32_over_f64_median": float(np.median(ratio)), "f32_over_f64": ratio}


def sets(tmp: Path) -> dict:
    got = {}
    for p in ("f64", "f32", "f64-nofma"):
        child(p, "sets", str(tmp / f"sets_{p}.npz"))
        got[p] = np.load(tmp / f"sets_{p}.npz")
    e64 = got["f64"]["edges"]
    f0 = {p: glottal_f0(got[p]["edges"]) for p in got}
    res = {"sets": [str(i) for i in got["f64"]["ids"]],
           "peak_to_peak_cm": np.ptp(e64, axis=1).max(axis=1).tolist(),
           "f0_f64_hz": f0["f64"].tolist()}
    for p, key in (("f32", ""), ("f64-nofma", "nofma_")):
        res[f"{key}max_edge_diff_cm"] = np.abs(got[p]["edges"] - e64).max(axis=(1, 2)).tolist()
        res[f"{key}max_f0_diff_hz"] = float(np.abs(f0[p] - f0["f64"]).max())
    return res


def sweep(name: str, tmp: Path) -> dict:
    import pandas as pd

    tables, secs = {}, {}
    for p in ("f64", "f32", "f64-nofma"):
        out = tmp / f"sweep_{p}"
        secs[p] = json.loads(child(p, "sweep", str(out), name).strip().splitlines()[-1])[
            "seconds"]
        tables[p] = pd.read_parquet(out / "members_all.parquet").sort_values(
            "member").reset_index(drop=True)
    a = tables["f64"]
    res = {"spec": name, "members": len(a), "seconds": secs}
    for p, key in (("f32", ""), ("f64-nofma", "nofma_")):
        b = tables[p]
        same = a["regime"].to_numpy() == b["regime"].to_numpy()
        periodic = (a["regime"] == "periodic") & (b["regime"] == "periodic")
        df0 = np.abs(a.loc[periodic, "f0_hz"] - b.loc[periodic, "f0_hz"])
        res.update({f"{key}regime_agreement": float(same.mean()),
                    f"{key}regime_f64_vs_other": pd.crosstab(a["regime"], b["regime"]).to_dict(),
                    f"{key}periodic_both": int(periodic.sum()),
                    f"{key}periodic_f64": int((a["regime"] == "periodic").sum()),
                    f"{key}f0_diff_hz_max": float(df0.max())})
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--members", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=28000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sweep", default="default")
    ap.add_argument("--yardstick", default="../shared/yardstick",
                    help="folder of the yardstick's nominal.json (its members are timed)")
    ap.add_argument("--out", default="benchmarks/results/precision.json")
    args = ap.parse_args()
    from vfensemble.kernels import init
    from vfensemble.run.yardstick import machine
    init("cpu", 2)
    res = {"machine": machine(), "load_average_start": os.getloadavg()[0],
           "date": time.strftime("%Y-%m-%d %H:%M")}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        res["speed"] = speed(args.members, args.steps, args.repeats, tmp, args.yardstick)
        print(json.dumps(res["speed"]), flush=True)
        res["sets"] = sets(tmp)
        print(json.dumps({k: v for k, v in res["sets"].items() if "diff" in k}), flush=True)
        res["sweep"] = sweep(args.sweep, tmp)
        print(json.dumps(res["sweep"]), flush=True)
    res["load_average_end"] = os.getloadavg()[0]
    Path(args.out).write_text(json.dumps(res, indent=1) + "\n")


if __name__ == "__main__":
    main()
