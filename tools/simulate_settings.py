"""Simulated patients of the population prior seen through several camera settings: the
training (and held-out) sets of the setting estimators (`vfensemble/posterior/settings.py`).

    python tools/simulate_settings.py out/settings --members 40000 --settings clip30
    python tools/simulate_settings.py out/settings --members 40000 --settings rec   # all rec_*
    python tools/simulate_settings.py out/settings_heldout --members 2000 --seed 7 ...

Member j is draw j mod `--shard-members` of `default_rng([seed, j // shard_members])` of
the prior (as a prior sweep draws, `sweep.members.prior_members`), simulated once from rest
(RK4, dt 0.01 ms, output at `settings.FINE_HZ`) for as long as the slowest requested
setting needs, and every setting's camera is applied to that one trajectory
(`Setting.observe`, camera draws from `default_rng([seed, shard, 1, setting.code])`).
`sustained` is the population sweep's: the regime of 189-317 ms at 2000 frames/s (neither
damped nor diverged), whatever the simulated length. Output, resumable shard by shard:

- `DIR/settings.json`: seed, prior and its sha256, shard size, members, fine rate;
- `DIR/members/shard-NNNNN.parquet`: every member (Q factors, class, regime, sustained);
- `DIR/<setting>/shard-NNNNN.parquet`: the sustained members' camera draws and features;
- with `--frames`, `DIR/<setting>/frames-NNNNN.npy`: their frames (rows of the parquet,
  frames, channels) in whole pixels, int16 (cm = px × 1.2 / glottal_px): the input of an
  embedding network (benchmarks/embedding_network.py);
- `DIR/timing.jsonl`: kernel and per-setting feature times of every shard.

Memory is bounded by one shard's trajectories (shard members × samples × 6 × 8 bytes).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

SUSTAIN_MS = 317.0  # the population sweep's duration: its tail decides `sustained`
TAIL_MS = 128.0
DT_MS = 0.01


def write_parquet(df, path: Path) -> None:
    tmp = path.with_suffix(".tmp")
    df.to_parquet(tmp, index=False)
    os.replace(tmp, path)


def save_npy(a: np.ndarray, path: Path) -> None:
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as fh:
        np.save(fh, a)
    os.replace(tmp, path)


def frames_path(out: Path, setting: str, index: int) -> Path:
    return out / setting / f"frames-{index:05d}.npy"


def run_shard(out: Path, meta: dict, index: int, todo: list) -> dict:
    import pandas as pd

    from vfensemble.posterior.check import prior_sha256  # noqa: F401 (same prior checked)
    from vfensemble.posterior.prior import load_prior
    from vfensemble.posterior.settings import FINE_HZ, GLOTTAL_LENGTH_CM
    from vfensemble.run.simulate import iter_chunks
    from vfensemble.sweep.members import PRIOR_COLUMNS
    from vfensemble.sweep.run import analyze_shard

    size, seed = meta["shard_members"], meta["seed"]
    n = min(size, meta["members"] - index * size)
    ens, lat = load_prior(meta["prior"]).ensemble(n, np.random.default_rng([seed, index]))
    ids = np.arange(index * size, index * size + n)
    sim_ms = max([SUSTAIN_MS] + [s.simulate_ms for s in todo])
    t0 = time.perf_counter()
    [(_, res)] = list(iter_chunks(ens, duration_ms=sim_ms, dt_ms=DT_MS, fs_hz=FINE_HZ,
                                  chunk_members=n, progress=False))
    t1 = time.perf_counter()
    fine = np.where(np.isfinite(res.edges), res.edges, 0.0)
    del res.edges
    step = int(round(FINE_HZ / 2000.0))
    coarse = fine[:, :int(round(SUSTAIN_MS * 2.0)) * step:step]
    spec = SimpleNamespace(tail_ms=TAIL_MS, fs_hz=2000.0, sampling="prior")
    points = np.stack([lat[k] for k in PRIOR_COLUMNS], axis=1)
    table = analyze_shard(spec, ens, points, ids, coarse, res.diverged)
    ok = table["sustained"].to_numpy() & ~res.diverged
    base = table.loc[ok, ["member", "Q_lr", "Q_ap", "label"]].reset_index(drop=True)
    timing = {"shard": index, "members": n, "sim_ms": sim_ms, "kernel_s": t1 - t0}
    for s in todo:
        t2 = time.perf_counter()
        rng = np.random.default_rng([seed, index, 1, s.code])
        cam = s.draw(n, rng)
        frames = s.observe(fine[ok], {k: v[ok] for k, v in cam.items()}, rng)
        f = s.features(frames, cam["frame_rate_hz"][ok])
        df = pd.concat([base, pd.DataFrame({k: v[ok] for k, v in cam.items()}),
                        pd.DataFrame(f, columns=list(s.feature_names))], axis=1)
        if meta.get("frames"):
            px = frames * (cam["glottal_px"][ok] / GLOTTAL_LENGTH_CM)[:, None, None]
            save_npy(np.rint(px).astype(np.int16), frames_path(out, s.name, index))
        write_parquet(df, out / s.name / f"shard-{index:05d}.parquet")
        timing[f"{s.name}_s"] = time.perf_counter() - t2
    write_parquet(table, out / "members" / f"shard-{index:05d}.parquet")
    return timing


def main() -> None:
    from vfensemble.posterior.check import prior_sha256
    from vfensemble.posterior.settings import FINE_HZ, RECORDING, get_setting

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--members", type=int, default=40000)
    ap.add_argument("--seed", type=int, default=2027)
    ap.add_argument("--shard-members", type=int, default=100)
    ap.add_argument("--prior", default="population")
    ap.add_argument("--settings", nargs="+", default=["clip30"],
                    help="setting names (vfensemble.posterior.settings); 'rec': all rec_*")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--frames", action="store_true",
                    help="also write every setting's frames in pixels (frames-NNNNN.npy)")
    args = ap.parse_args()
    names = [n for a in args.settings for n in (RECORDING if a == "rec" else [a])]
    settings = [get_setting(n) for n in names]
    meta = {"seed": args.seed, "prior": args.prior, "prior_sha256": prior_sha256(args.prior),
            "shard_members": args.shard_members, "members": args.members,
            "fine_hz": FINE_HZ, "dt_ms": DT_MS, "sustain_ms": SUSTAIN_MS}
    if args.frames:  # absent otherwise: folders written before the option stay readable
        meta["frames"] = True
    args.out.mkdir(parents=True, exist_ok=True)
    mpath = args.out / "settings.json"
    if mpath.exists():
        old = json.loads(mpath.read_text())
        diff = [k for k in sorted((set(meta) | set(old)) - {"settings"})
                if old.get(k) != meta.get(k)]
        if diff:
            raise SystemExit(f"error: {mpath}: another generation ({', '.join(diff)} "
                             f"differ); choose another folder")
        meta["settings"] = old.get("settings", {})
        changed = [s.name for s in settings
                   if meta["settings"].get(s.name, s.describe()) != s.describe()]
        if changed:
            raise SystemExit(f"error: {mpath}: setting {', '.join(changed)} changed since "
                             f"its shards were written; remove {args.out}/<setting> first")
    meta.setdefault("settings", {}).update({s.name: s.describe() for s in settings})
    mpath.write_text(json.dumps(meta, indent=1) + "\n")
    for d in ["members", *names]:
        (args.out / d).mkdir(exist_ok=True)
    from vfensemble.kernels import init

    init("cpu", args.threads)
    shards = -(-args.members // args.shard_members)
    t0 = time.perf_counter()
    with open(args.out / "timing.jsonl", "a") as log:
        for i in range(shards):
            name = f"shard-{i:05d}.parquet"
            # The member table is written last: without it the shard is redone whole.
            todo = [s for s in settings if not (args.out / s.name / name).exists()
                    or not (args.out / "members" / name).exists()
                    or (args.frames and not frames_path(args.out, s.name, i).exists())]
            if not todo:
                continue
            tm = run_shard(args.out, meta, i, todo)
            log.write(json.dumps(tm) + "\n")
            log.flush()
            print(f"shard {i + 1}/{shards}: {time.perf_counter() - t0:.0f} s "
                  + " ".join(f"{k} {v:.2f}" for k, v in tm.items() if k.endswith("_s")),
                  flush=True)


if __name__ == "__main__":
    main()
