"""Train the posterior estimator (vfensemble/posterior/estimator.py) on a population sweep.

    pip install -e ".[train]"
    vfensemble sweep population --out out/population      # or: --resume
    for s in 1 2 3 4; do python tools/train_posterior.py out/population --seed $s \
        --out out/est_s$s; done
    python tools/train_posterior.py out/population --out vfensemble/data/posterior \
        --pool out/est_s1 out/est_s2 out/est_s3 out/est_s4     # (the shipped: --epochs 25
        # --batch 2048 --lr 3e-3 for every seed)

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


def load(sweep: Path):
    from vfensemble.posterior.observe import FEATURES, mirror_features
    from vfensemble.sweep.run import read_members, read_spec

    spec = read_spec(sweep)
    df = read_members(sweep)
    ok = df["sustained"].to_numpy() & np.isfinite(df[list(FEATURES)].to_numpy()).any(axis=1)
    sub = df[ok]
    x = sub[list(FEATURES)].to_numpy(dtype=np.float64)
    q = sub[["Q_lr", "Q_ap"]].to_numpy(dtype=np.float64)
    ids = sub["member"].to_numpy()
    x = np.concatenate([x, mirror_features(x)])
    q = np.concatenate([q, q])
    ids = np.concatenate([ids, ids])
    return spec, df, x, q, ids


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
    args = ap.parse_args()
    torch.manual_seed(args.seed)
    torch.set_num_threads(2)
    t0 = time.perf_counter()
    spec, df, x, q, ids = load(args.sweep)
    t = np.log(q - 1.0 + EPS)
    val = (ids % 20) == 0
    mean = np.nanmean(x[~val], axis=0)
    std = np.nanstd(x[~val], axis=0) + 1e-9
    z = np.clip(np.nan_to_num((x - mean) / std, nan=0.0), -8.0, 8.0)
    xt = torch.tensor(z[~val], dtype=torch.float32)
    yt = torch.tensor(t[~val], dtype=torch.float32)
    xv = torch.tensor(z[val], dtype=torch.float32)
    yv = torch.tensor(t[val], dtype=torch.float32)
    k = COMPONENTS
    layers: list[torch.nn.Module] = []
    width = z.shape[1]
    for _ in range(LAYERS):
        layers += [torch.nn.Linear(width, HIDDEN), torch.nn.SiLU()]
        width = HIDDEN
    layers.append(torch.nn.Linear(width, 6 * k))
    net = torch.nn.Sequential(*layers)

    def nll(out: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        logits = out[:, :k]
        mu = out[:, k:3 * k].reshape(-1, k, 2)
        logd = out[:, 3 * k:5 * k].reshape(-1, k, 2).clamp(-7.0, 3.0)
        off = out[:, 5 * k:6 * k]
        d = y[:, None, :] - mu
        z0 = d[..., 0] / logd[..., 0].exp()
        z1 = (d[..., 1] - off * z0) / logd[..., 1].exp()
        logn = -0.5 * (z0 ** 2 + z1 ** 2) - logd.sum(-1) - np.log(2 * np.pi)
        return -(torch.log_softmax(logits, 1) + logn).logsumexp(1).mean()

    opt = torch.optim.AdamW(net.parameters(), lr=args.lr, weight_decay=1e-5)
    steps = args.epochs * (len(xt) // args.batch + 1)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr, total_steps=steps)
    best, best_state, history = np.inf, None, []
    gen = torch.Generator().manual_seed(args.seed)
    for epoch in range(args.epochs):
        net.train()
        perm = torch.randperm(len(xt), generator=gen)
        for i in range(0, len(xt), args.batch):
            b = perm[i:i + args.batch]
            opt.zero_grad()
            loss = nll(net(xt[b]), yt[b])
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
            opt.step()
            sched.step()
        net.eval()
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
    from vfensemble.posterior.observe import FEATURES

    prior = spec.load_prior()
    cam = prior.camera
    g1 = x[:, list(FEATURES).index("log_g1")]
    f0 = x[:, list(FEATURES).index("log_f0")]
    sustained = df["sustained"].to_numpy()
    labels = df.loc[sustained, "label"].astype(str).value_counts(normalize=True).to_dict()
    meta = {
        "name": args.name, "prior": prior.name, "prior_file": f"priors/{prior.name}.toml",
        "eps": EPS, "components": k, "hidden": HIDDEN, "hidden_layers": LAYERS,
        "features": list(FEATURES),
        "frame_rate_hz": cam.frame_rate_hz, "frames": cam.frames, "units": "cm",
        "noise_px": cam.noise_px, "glottal_px": list(cam.glottal_px),
        "sweep_fingerprint": spec.fingerprint, "sweep_members": int(len(df)),
        "sustained_fraction": float(sustained.mean()),
        "class_base_rates": {c: float(labels.get(c, 0.0))
                             for c in ("healthy", "nodule", "polyp", "paralysis")},
        "training_rows": int((~val).sum()), "validation_rows": int(val.sum()),
        "mirrored": True, "epochs": args.epochs, "batch": args.batch, "lr": args.lr,
        "seed": args.seed, "validation_nll": history, "best_validation_nll": best,
        "train_s": train_s, "torch": torch.__version__,
        # What a waveform may hold: the 0.1-99.9 % range of the training set.
        "log_g1_range": [float(np.percentile(g1, 0.1)), float(np.percentile(g1, 99.9))],
        "log_f0_range": [float(np.percentile(f0, 0.1)), float(np.percentile(f0, 99.9))],
    }
    args.out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out / f"{args.name}.npz", **weights)
    (args.out / f"{args.name}.json").write_text(json.dumps(meta, indent=1) + "\n")
    print(f"trained on {meta['training_rows']} rows in {train_s:.0f} s; best validation "
          f"NLL {best:.4f}; wrote {args.out / args.name}.npz")
    if args.pool:
        pool(args.out, args.name, args.pool)
    write_temperature(args.sweep, args.out, args.name)
    write_bank(args.sweep, args.out, args.name)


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


TEMPERATURES = (1.0, 1.05, 1.1, 1.15, 1.2, 1.3)
LEVELS = (0.5, 0.8, 0.95)


def write_temperature(sweep: Path, out: Path, name: str) -> None:
    """The temperature T (every mixture component's spread × T) that minimizes the largest
    |coverage − level| at 50/80/95 % on the validation members (ids ≡ 0 mod 20, never
    trained on, one image each), written into the .json with the coverage at every T."""
    from vfensemble.posterior.estimator import Mixture, credibility, load_estimator
    from vfensemble.posterior.observe import FEATURES
    from vfensemble.sweep.run import read_members

    df = read_members(sweep)
    ok = df["sustained"].to_numpy() & np.isfinite(df[list(FEATURES)].to_numpy()).all(axis=1)
    sub = df[ok & (df["member"].to_numpy() % 20 == 0)]
    f = sub[list(FEATURES)].to_numpy(dtype=np.float64)
    q = sub[["Q_lr", "Q_ap"]].to_numpy(dtype=np.float64)
    path = out / f"{name}.json"
    meta = json.loads(path.read_text())
    meta["temperature"] = 1.0
    path.write_text(json.dumps(meta, indent=1) + "\n")
    mix = load_estimator(str(out / f"{name}.npz")).mixture(f)
    table = {}
    for t in TEMPERATURES:
        rng = np.random.default_rng(1)
        cred = []
        for s in range(0, len(f), 500):
            m = Mixture(mix.weights[s:s + 500], mix.means[s:s + 500],
                        mix.chol[s:s + 500] * t, mix.eps)
            d = m.sample(2000, rng)
            cred.append(credibility(m.log_density_q(d),
                                    m.log_density_q(q[s:s + 500, None])[:, 0]))
        c = np.concatenate(cred)
        table[f"{t:g}"] = [float((c < a).mean()) for a in LEVELS]
    best = min(TEMPERATURES, key=lambda t: max(abs(v - a) for v, a in
                                               zip(table[f"{t:g}"], LEVELS, strict=True)))
    meta.update({"temperature": best, "temperature_coverage_50_80_95": table,
                 "temperature_rule": "the T that minimizes the largest |coverage - level| at "
                                     "50/80/95 % on the validation members",
                 "temperature_members": int(len(f))})
    path.write_text(json.dumps(meta, indent=1) + "\n")
    print(f"temperature {best:g}: coverage {table[f'{best:g}']}")


def write_bank(sweep: Path, out: Path, name: str) -> None:
    """The predictive check's bank (`posterior.check`): member ids and projected features
    of 30000 training patients."""
    from vfensemble.posterior.check import build_bank
    from vfensemble.posterior.estimator import load_estimator

    arrays, meta = build_bank(sweep, load_estimator(str(out / f"{name}.npz")))
    np.savez_compressed(out / f"{name}_bank.npz", **arrays)
    (out / f"{name}_bank.json").write_text(json.dumps(meta, indent=1) + "\n")


if __name__ == "__main__":
    main()
