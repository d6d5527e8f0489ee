"""Train the posterior estimator (vfensemble/posterior/estimator.py) on a population sweep.

    pip install -e ".[train]"
    vfensemble sweep population --out out/population      # or: --resume
    for s in 1 2 3 4; do python tools/train_posterior.py out/population --seed $s \
        --out out/est_s$s; done
    python tools/train_posterior.py out/population --out vfensemble/data/posterior \
        --pool out/est_s1 out/est_s2 out/est_s3 out/est_s4     # (the shipped: --epochs 25
        # --batch 2048 --lr 3e-3 for every seed)
    # The per-fold prior's estimator (docs/posterior.md, section 5): five networks on 10^6
    vfensemble sweep benchmarks/specs/population_perfold_1e6.toml --out out/perfold_1e6
    for s in 1 2 3 4; do python tools/train_posterior.py out/perfold_1e6 \
        --name population_perfold --epochs 30 --batch 4096 --lr 3e-3 --seed $s --no-bank \
        --out out/perfold_s$s; done
    python tools/train_posterior.py out/perfold_1e6 --name population_perfold \
        --out vfensemble/data/posterior --epochs 30 --batch 4096 --lr 3e-3 --seed 0 \
        --pool out/perfold_s1 out/perfold_s2 out/perfold_s3 out/perfold_s4

The training set is every sustained member of the sweep (a member that does not sustain
has no waveform to see; the sustained fraction is reported) and its mirror image (left and
right folds exchanged: the same (Q_lr, Q_ap), `observe.mirror_features`). 5 % of the
members (by member id, both images) are the validation set that picks the epoch kept.
Reproducible: torch and NumPy seeded, 2 threads; the time is written in the .json. `--pool`
adds the networks trained in other folders (other seeds) as `<name>_s<i>.npz`, pooled with
equal weight at inference (a deep ensemble, `estimator.Estimator`); then the temperature is
chosen for the pool on the validation members, and the predictive check's bank is written
(`<name>_bank.npz`, `posterior.check.build_bank`).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

EPS = 0.005  # t = log(Q − 1 + ε): Q = 1 (no asymmetry) at t = log ε ≈ −5.3
COMPONENTS = 8
HIDDEN = 192
LAYERS = 3


def load(sweep: Path, setting: str | None = None):
    """(source, member table, features (R, F) with mirror images, Q (R, 2), ids (R,),
    feature names): of a population sweep, or with `setting` of the generator's folder
    (`tools/simulate_settings.py`)."""
    from vfensemble.posterior.observe import FEATURES, mirror_features

    if setting is None:
        from vfensemble.sweep.run import read_members, read_spec

        spec = read_spec(sweep)
        df = read_members(sweep)
        names = list(FEATURES)
        sub = df[df["sustained"].to_numpy()]
    else:
        from vfensemble.posterior.settings import read_generated

        spec, df, sub = read_generated(sweep, setting)
        names = list(spec["setting"]["feature_names"])
    sub = sub[np.isfinite(sub[names].to_numpy()).any(axis=1)]
    x = sub[names].to_numpy(dtype=np.float64)
    q = sub[["Q_lr", "Q_ap"]].to_numpy(dtype=np.float64)
    ids = sub["member"].to_numpy()
    x = np.concatenate([x, mirror_features(x, names)])
    q = np.concatenate([q, q])
    ids = np.concatenate([ids, ids])
    return spec, df, x, q, ids, names


def main() -> None:
    import torch

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep", type=Path)
    ap.add_argument("--out", type=Path, default=Path("vfensemble/data/posterior"))
    ap.add_argument("--name", default="population")
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pool", type=Path, nargs="*", default=[],
                    help="folders of networks trained alike with other seeds, to pool")
    ap.add_argument("--setting", default=None,
                    help="a camera setting (vfensemble.posterior.settings): SWEEP is then "
                         "a tools/simulate_settings.py folder")
    ap.add_argument("--hidden", type=int, default=HIDDEN)
    ap.add_argument("--layers", type=int, default=LAYERS)
    ap.add_argument("--components", type=int, default=COMPONENTS)
    ap.add_argument("--max-members", type=int, default=None,
                    help="train on the members with id below this only (a smaller set)")
    ap.add_argument("--no-bank", action="store_true",
                    help="skip the predictive check's bank (estimators not shipped)")
    args = ap.parse_args()
    torch.manual_seed(args.seed)
    torch.set_num_threads(2)
    t0 = time.perf_counter()
    spec, df, x, q, ids, names = load(args.sweep, args.setting)
    if args.max_members is not None:
        keep = ids < args.max_members
        x, q, ids = x[keep], q[keep], ids[keep]
        df = df[df["member"].to_numpy() < args.max_members]
    t = np.log(q - 1.0 + EPS)
    val = (ids % 20) == 0
    mean = np.nanmean(x[~val], axis=0)
    std = np.nanstd(x[~val], axis=0)
    # A constant feature (the frame rate of a one-rate setting) stays 0 after
    # standardization: a floor of 1e-9 would blow up its float32 rounding at inference.
    std = np.where(std > 1e-6 * (1.0 + np.abs(mean)), std, 1.0)
    z = np.clip(np.nan_to_num((x - mean) / std, nan=0.0), -8.0, 8.0)
    xt = torch.tensor(z[~val], dtype=torch.float32)
    yt = torch.tensor(t[~val], dtype=torch.float32)
    xv = torch.tensor(z[val], dtype=torch.float32)
    yv = torch.tensor(t[val], dtype=torch.float32)
    k = args.components
    layers: list[torch.nn.Module] = []
    width = z.shape[1]
    for _ in range(args.layers):
        layers += [torch.nn.Linear(width, args.hidden), torch.nn.SiLU()]
        width = args.hidden
    layers.append(torch.nn.Linear(width, 6 * k))
    net = torch.nn.Sequential(*layers)

    def nll(out: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return mixture_nll(out, y, k)

    opt = torch.optim.AdamW(net.parameters(), lr=args.lr, weight_decay=1e-5)
    steps = args.epochs * (len(xt) // args.batch + 1)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr, total_steps=steps)
    best, best_state, history = np.inf, None, []
    gen = torch.Generator().manual_seed(args.seed)
    for epoch in range(args.epochs):
        one_epoch(net, opt, sched, torch.randperm(len(xt), generator=gen), args.batch,
                  lambda b: nll(net(xt[b]), yt[b]))
        with torch.no_grad():
            v = float(nll(net(xv), yv))
        history.append(v)
        if v < best:
            best = v
            best_state = {n: p.detach().clone() for n, p in net.state_dict().items()}
        print(f"epoch {epoch + 1}: validation NLL {v:.4f}", flush=True)
    net.load_state_dict(best_state)
    train_s = time.perf_counter() - t0
    weights = {"feat_mean": mean.astype(np.float32), "feat_std": std.astype(np.float32)}
    lin = [m for m in net if isinstance(m, torch.nn.Linear)]
    for i, m in enumerate(lin[:-1]):
        weights[f"W{i}"] = m.weight.detach().numpy().astype(np.float32)
        weights[f"b{i}"] = m.bias.detach().numpy().astype(np.float32)
    weights["Wout"] = lin[-1].weight.detach().numpy().astype(np.float32)
    weights["bout"] = lin[-1].bias.detach().numpy().astype(np.float32)
    meta = {"name": args.name, "eps": EPS, "components": k, "hidden": args.hidden,
            "hidden_layers": args.layers, "features": names,
            **source_meta(spec, args.setting)}
    sustained = df["sustained"].to_numpy()
    labels = df.loc[sustained, "label"].astype(str).value_counts(normalize=True).to_dict()
    meta.update({
        "sweep_members": int(len(df)),
        "sustained_fraction": float(sustained.mean()),
        "class_base_rates": {c: float(labels.get(c, 0.0))
                             for c in ("healthy", "nodule", "polyp", "paralysis")},
        "training_rows": int((~val).sum()), "validation_rows": int(val.sum()),
        "mirrored": True, "epochs": args.epochs, "batch": args.batch, "lr": args.lr,
        "seed": args.seed, "validation_nll": history, "best_validation_nll": best,
        "train_s": train_s, "torch": torch.__version__})
    # What a waveform may hold: the 0.1-99.9 % range of the training set.
    for key in ("log_g1", "log_f0"):
        if key in names:
            v = x[:, names.index(key)]
            meta[f"{key}_range"] = [float(np.nanpercentile(v, 0.1)),
                                    float(np.nanpercentile(v, 99.9))]
    args.out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out / f"{args.name}.npz", **weights)
    (args.out / f"{args.name}.json").write_text(json.dumps(meta, indent=1) + "\n")
    print(f"trained on {meta['training_rows']} rows in {train_s:.0f} s; best validation "
          f"NLL {best:.4f}; wrote {args.out / args.name}.npz")
    if args.pool:
        pool(args.out, args.name, args.pool)
    first = np.unique(ids, return_index=True)[1]  # one image of every member
    keep = np.zeros(len(ids), dtype=bool)
    keep[first] = True
    pick = keep & val & np.isfinite(x).all(axis=1)
    write_temperature(x[pick], q[pick], args.out, args.name)
    write_separation(x[pick], q[pick], args.out, args.name)
    if not args.no_bank:
        write_bank(args.sweep, args.out, args.name, args.setting)


def mixture_nll(out, y, k: int):
    """Mean negative log density (torch) of targets y (N, 2) in t under the K-component
    mixtures of the network's last layer `out` (N, 6K) (`estimator.heads`' layout)."""
    import torch

    logits = out[:, :k]
    mu = out[:, k:3 * k].reshape(-1, k, 2)
    logd = out[:, 3 * k:5 * k].reshape(-1, k, 2).clamp(-7.0, 3.0)
    off = out[:, 5 * k:6 * k]
    d = y[:, None, :] - mu
    z0 = d[..., 0] / logd[..., 0].exp()
    z1 = (d[..., 1] - off * z0) / logd[..., 1].exp()
    logn = -0.5 * (z0 ** 2 + z1 ** 2) - logd.sum(-1) - np.log(2 * np.pi)
    return -(torch.log_softmax(logits, 1) + logn).logsumexp(1).mean()


def one_epoch(net, opt, sched, perm, batch: int, loss_of) -> None:
    """One pass over the rows in the order `perm` (a torch index tensor), `batch` at a
    time: `loss_of(rows)` back-propagated, gradients clipped to norm 10, one step of the
    optimizer and of the schedule each; the network left in eval mode."""
    import torch

    net.train()
    for i in range(0, len(perm), batch):
        opt.zero_grad()
        loss = loss_of(perm[i:i + batch])
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
        opt.step()
        sched.step()
    net.eval()


def source_meta(spec, setting: str | None) -> dict:
    """What the estimator was trained on and supports: prior, camera, training source."""
    if setting is None:
        prior = spec.load_prior()
        cam = prior.camera
        return {"prior": prior.name, "prior_file": f"priors/{prior.name}.toml",
                "frame_rate_hz": cam.frame_rate_hz, "frames": cam.frames, "units": "cm",
                "noise_px": cam.noise_px, "glottal_px": list(cam.glottal_px),
                "sweep_fingerprint": spec.fingerprint}
    s = spec["setting"]
    lo, hi = s["frame_rate_hz"]
    return {"prior": spec["prior"], "prior_file": f"priors/{spec['prior']}.toml",
            "setting": {k: v for k, v in s.items() if k != "feature_names"},
            "frame_rate_hz": lo if lo == hi else [lo, hi], "frames": s["frames"],
            "units": "cm", "noise_px": s["noise_px"], "glottal_px": s["glottal_px"],
            "generator": {k: spec[k] for k in ("seed", "prior_sha256", "shard_members",
                                               "members", "fine_hz", "dt_ms",
                                               "sustain_ms", "folder", "shards")}}


def pool(out: Path, name: str, folders: list[Path]) -> None:
    """Copy each folder's `<name>.npz` beside ours as `<name>_s<i>.npz` and list them in
    our .json (`ensemble`), with their seeds, validation NLLs and training times."""
    import shutil

    path = out / f"{name}.json"
    meta = json.loads(path.read_text())
    files, seeds, nll, secs = [], [meta["seed"]], [meta["best_validation_nll"]], [
        meta["train_s"]]
    for i, d in enumerate(folders, start=1):
        other = json.loads((d / f"{name}.json").read_text())
        shutil.copyfile(d / f"{name}.npz", out / f"{name}_s{i}.npz")
        files.append(f"{name}_s{i}.npz")
        seeds.append(other["seed"])
        nll.append(other["best_validation_nll"])
        secs.append(other["train_s"])
    meta.update({"ensemble": files, "ensemble_seeds": seeds, "ensemble_validation_nll": nll,
                 "ensemble_train_s": secs})
    path.write_text(json.dumps(meta, indent=1) + "\n")


# Below 1 for a pool: its mixture of networks that disagree is wider than each network.
TEMPERATURES = tuple(round(0.85 + 0.025 * i, 3) for i in range(19))  # 0.85, 0.875, ..., 1.3
LEVELS = (0.5, 0.8, 0.95)


def choose_temperature(mix, q: np.ndarray) -> tuple[float, dict[str, list[float]]]:
    """(the T of `TEMPERATURES` that minimizes the largest |coverage − level| at 50/80/95 %,
    the coverage at every T) of mixtures `mix` (`estimator.Mixture`, N rows) at their
    members' true `q` (N, 2): 2000 draws a row, 500 rows at a time, seeded alike per T."""
    from vfensemble.posterior.estimator import Mixture, credibility

    table = {}
    for t in TEMPERATURES:
        rng = np.random.default_rng(1)
        cred = []
        for s in range(0, len(q), 500):
            m = Mixture(mix.weights[s:s + 500], mix.means[s:s + 500],
                        mix.chol[s:s + 500] * t, mix.eps)
            d = m.sample(2000, rng)
            cred.append(credibility(m.log_density_q(d),
                                    m.log_density_q(q[s:s + 500, None])[:, 0]))
        c = np.concatenate(cred)
        table[f"{t:g}"] = [float((c < a).mean()) for a in LEVELS]
    best = min(TEMPERATURES, key=lambda t: max(abs(v - a) for v, a in
                                               zip(table[f"{t:g}"], LEVELS, strict=True)))
    return best, table


def write_temperature(f: np.ndarray, q: np.ndarray, out: Path, name: str) -> None:
    """The temperature T (every mixture component's spread × T) that minimizes the largest
    |coverage − level| at 50/80/95 % on the validation members `f` (N, F), `q` (N, 2)
    (ids ≡ 0 mod 20, never trained on, one image each), written into the .json with the
    coverage at every T."""
    from vfensemble.posterior.estimator import load_estimator

    path = out / f"{name}.json"
    meta = json.loads(path.read_text())
    meta["temperature"] = 1.0
    path.write_text(json.dumps(meta, indent=1) + "\n")
    best, table = choose_temperature(load_estimator(str(out / f"{name}.npz")).mixture(f), q)
    meta.update({"temperature": best, "temperature_coverage_50_80_95": table,
                 "temperature_rule": "the T that minimizes the largest |coverage - level| at "
                                     "50/80/95 % on the validation members",
                 "temperature_members": int(len(f))})
    path.write_text(json.dumps(meta, indent=1) + "\n")
    print(f"temperature {best:g}: coverage {table[f'{best:g}']}")


SEPARATION_THRESHOLDS = (0.0, 0.025, 0.05, 0.075, 0.1, 0.125, 0.15, 0.2, 0.25, 0.3)
SEPARATION_MARGIN = 0.05


def write_separation(f: np.ndarray, q: np.ndarray, out: Path, name: str) -> None:
    """The class information (`posterior.api.class_information`) below which a waveform
    "cannot separate the classes", chosen on the validation members `f`, `q` (never
    trained on; their class is the plane classifier's at the true Q): the largest
    threshold below which the top class is right at most `SEPARATION_MARGIN` more often
    than always answering the prior's most common class (0 when none is), written into
    the .json with the accuracy below every threshold."""
    from vfensemble.plane.classify import CANONICAL_CLASSES, default_classifier
    from vfensemble.posterior.estimator import load_estimator

    path = out / f"{name}.json"
    meta = json.loads(path.read_text())
    est = load_estimator(str(out / f"{name}.npz"))
    clf = default_classifier()
    base = np.array([meta["class_base_rates"][c] for c in CANONICAL_CLASSES])
    truth = np.array([CANONICAL_CLASSES.index(c) for c in
                      clf.predict(q[:, 0], q[:, 1]).labels.astype(str)])
    rng = np.random.default_rng(2)
    probs = []
    for s in range(0, len(f), 500):
        d = est.mixture(f[s:s + 500]).sample(2000, rng)
        lab = clf.predict(d[..., 0].ravel(), d[..., 1].ravel()).labels.astype(str).reshape(
            d.shape[:2])
        probs.append(np.stack([(lab == c).mean(axis=1) for c in CANONICAL_CLASSES], 1))
    p = np.concatenate(probs)

    def ent(a: np.ndarray) -> np.ndarray:
        return -(np.where(a > 0, a * np.log(np.where(a > 0, a, 1.0)), 0.0)).sum(axis=-1)

    info = 1.0 - ent(p) / ent(base)
    right = p.argmax(axis=1) == truth
    table = {f"{t:g}": [float((info < t).mean()),
                        float(right[info < t].mean()) if (info < t).any() else None]
             for t in SEPARATION_THRESHOLDS}
    ok = [t for t in SEPARATION_THRESHOLDS if table[f"{t:g}"][1] is not None
          and table[f"{t:g}"][1] <= base.max() + SEPARATION_MARGIN]
    meta.update({"separation_min": max(ok) if ok else 0.0,
                 "separation_rule": (f"the largest class information 1 - H(p)/H(base "
                                     f"rates) below which the top class is right at most "
                                     f"{SEPARATION_MARGIN:g} more often than the prior's "
                                     f"most common class, on the validation members"),
                 "separation_table_fraction_accuracy_below": table,
                 "separation_members": int(len(f))})
    path.write_text(json.dumps(meta, indent=1) + "\n")
    print(f"separation_min {meta['separation_min']:g}: {table}")


def write_bank(sweep: Path, out: Path, name: str, setting: str | None = None) -> None:
    """The predictive check's bank (`posterior.check`): member ids and projected features
    of 30000 training patients."""
    from vfensemble.posterior.check import build_bank
    from vfensemble.posterior.estimator import load_estimator

    arrays, meta = build_bank(sweep, load_estimator(str(out / f"{name}.npz")), setting)
    np.savez_compressed(out / f"{name}_bank.npz", **arrays)
    (out / f"{name}_bank.json").write_text(json.dumps(meta, indent=1) + "\n")


if __name__ == "__main__":
    main()
