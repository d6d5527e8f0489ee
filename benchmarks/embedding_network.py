"""Does a network that reads the six edge waveforms sharpen the posterior? The baseline
recording (256 ms, 1 px, 2000 frames/s, 3 probes: the `rec_base` setting) of the same
simulated patients, two estimators trained alike (same rows, optimizer, epochs, mixture
head): one on the 65 summary features (as shipped), one on the features and an embedding
of the frames (a 1-D convolutional network over the six edges, pooled over time so the
random start drops out), both calibrated on the same held-out patients with the blocks of
benchmarks/setting_calibration.py. The tempered-SMC check (docs/posterior.md, section 5)
says the waveform pins the plane far more than the features let the estimator say; this
measures how much of that an embedding recovers at this training-set size. Writes
benchmarks/results/embedding_network.json. Needs the `[train]` extra (torch).

    python tools/simulate_settings.py out/settings_frames --members 50000 \
        --settings rec_base --frames
    python tools/simulate_settings.py out/settings_frames_heldout --members 3000 --seed 8 \
        --settings rec_base --frames
    python benchmarks/embedding_network.py [--epochs 15]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from setting_calibration import calibrate, cpu_name

from vfensemble.io import write_json_atomic
from vfensemble.posterior.estimator import Mixture, heads
from vfensemble.posterior.observe import mirror_features
from vfensemble.posterior.settings import read_generated

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))  # the shipped estimators' loss and epoch
from train_posterior import (  # noqa: E402
    COMPONENTS,
    EPS,
    choose_temperature,
    mixture_nll,
    one_epoch,
)

SETTING = "rec_base"


def load(folder: Path) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, np.ndarray, list]:
    """(base rates, features (N, F), frames (N, L, 6) px int16, Q (N, 2), member ids (N,),
    feature names) of a generated folder's sustained rows with every feature finite."""
    meta, members, rows = read_generated(folder, SETTING)
    files = sorted((folder / SETTING).glob("frames-*.npy"))
    if len(files) != meta["shards"]:
        raise SystemExit(f"error: {folder / SETTING}: {len(files)} frames files for "
                         f"{meta['shards']} shards (generate with --frames)")
    frames = np.concatenate([np.load(f) for f in files])
    names = list(meta["setting"]["feature_names"])
    x = rows[names].to_numpy(dtype=np.float64)
    ok = np.isfinite(x).all(axis=1)
    sus = members["sustained"].to_numpy()
    lab = members.loc[sus, "label"].astype(str).value_counts(normalize=True).to_dict()
    base = {c: float(lab.get(c, 0.0)) for c in ("healthy", "nodule", "polyp", "paralysis")}
    return (base, x[ok], frames[ok], rows.loc[ok, ["Q_lr", "Q_ap"]].to_numpy(np.float64),
            rows.loc[ok, "member"].to_numpy(), names)


def waveform_input(frames: np.ndarray) -> np.ndarray:
    """The embedding's input (N, 6, L) float32: every edge less the row's midline, in units
    of the opening's rms (the camera's scale drops out; the pixel's size stays, as the
    noise)."""
    x = frames.astype(np.float32)
    gap = (x[..., 3:] - x[..., :3]).mean(axis=-1)
    scale = np.maximum(gap.std(axis=1), 1e-3)[:, None, None]
    x = (x - x.mean(axis=(1, 2), keepdims=True)) / scale
    return np.ascontiguousarray(np.moveaxis(x, -1, 1))


def mirror_frames(frames: np.ndarray) -> np.ndarray:
    """Left and right folds exchanged (positions reflected: left' = −right, right' =
    −left), the image `observe.mirror_features` describes."""
    return np.concatenate([-frames[..., 3:], -frames[..., :3]], axis=-1)


def build(n_feat: int, embed: bool, hidden: int):
    import torch

    class Net(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            width = n_feat
            if embed:
                chans = (6, 32, 48, 64, 64)
                layers: list[torch.nn.Module] = []
                for a, b in zip(chans[:-1], chans[1:], strict=True):
                    layers += [torch.nn.Conv1d(a, b, 9, stride=2, padding=4), torch.nn.SiLU()]
                self.conv = torch.nn.Sequential(*layers)
                width += 2 * chans[-1]  # mean and max over time
            mlp: list[torch.nn.Module] = []
            for _ in range(3):
                mlp += [torch.nn.Linear(width, hidden), torch.nn.SiLU()]
                width = hidden
            mlp.append(torch.nn.Linear(width, 6 * COMPONENTS))
            self.mlp = torch.nn.Sequential(*mlp)
            self.embed = embed

        def forward(self, f, w):
            if self.embed:
                h = self.conv(w)
                f = torch.cat([f, h.mean(dim=-1), h.amax(dim=-1)], dim=1)
            return self.mlp(f)

    return Net()


class TorchEstimator:
    """What `setting_calibration.calibrate` needs of an estimator: `meta` and
    `mixture(rows)`, here of row indices into the held-out arrays."""

    def __init__(self, net, feats, waves, meta: dict) -> None:
        self.net, self.feats, self.waves, self.meta = net, feats, waves, meta

    def mixture(self, idx: np.ndarray) -> Mixture:
        import torch

        idx = np.asarray(idx, dtype=np.int64).ravel()
        with torch.no_grad():
            out = self.net(torch.from_numpy(self.feats[idx]),
                           torch.from_numpy(self.waves[idx])).double().numpy()
        m = heads(out, COMPONENTS, EPS)
        return Mixture(m.weights, m.means, m.chol * self.meta["temperature"], m.eps)


def train(embed: bool, data: dict, args) -> tuple[object, dict]:
    import torch

    torch.manual_seed(args.seed)
    torch.set_num_threads(2)
    f, w, t, val = data["feats"], data["waves"], data["t"], data["val"]
    net = build(f.shape[1], embed, args.hidden)
    opt = torch.optim.AdamW(net.parameters(), lr=args.lr, weight_decay=1e-5)
    tr = np.flatnonzero(~val)
    steps = args.epochs * (len(tr) // args.batch + 1)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr, total_steps=steps)
    ft, wt, yt = (torch.from_numpy(a) for a in (f, w, t))
    vi = torch.from_numpy(np.flatnonzero(val))
    gen = torch.Generator().manual_seed(args.seed)
    best, state, history = np.inf, None, []
    t0 = time.perf_counter()
    for _ in range(args.epochs):
        one_epoch(net, opt, sched, torch.from_numpy(tr)[torch.randperm(len(tr), generator=gen)],
                  args.batch, lambda b: mixture_nll(net(ft[b], wt[b]), yt[b], COMPONENTS))
        with torch.no_grad():
            v = sum(float(mixture_nll(net(ft[b], wt[b]), yt[b], COMPONENTS)) * len(b)
                    for b in vi.split(2048)) / len(vi)
        history.append(v)
        print(f"{'embedding' if embed else 'features'} epoch {len(history)}: validation "
              f"NLL {v:.4f} ({time.perf_counter() - t0:.0f} s)", flush=True)
        if v < best:
            best, state = v, {k: p.detach().clone() for k, p in net.state_dict().items()}
    net.load_state_dict(state)
    net.eval()
    info = {"train_s": time.perf_counter() - t0, "validation_nll": history,
            "best_validation_nll": best,
            "parameters": int(sum(p.numel() for p in net.parameters()))}
    return net, info


def temperature(net, data: dict) -> tuple[float, dict]:
    """The temperature of the validation rows (one image of each member), chosen as the
    shipped estimators' (`train_posterior.choose_temperature`)."""
    pick = np.flatnonzero(data["val"] & data["first"])
    est = TorchEstimator(net, data["feats"], data["waves"], {"temperature": 1.0})
    return choose_temperature(est.mixture(pick), data["q"][pick])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", type=Path, default=ROOT / "out" / "settings_frames")
    ap.add_argument("--heldout", type=Path, default=ROOT / "out" / "settings_frames_heldout")
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--hidden", type=int, default=96)
    ap.add_argument("--batch", type=int, default=512)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path,
                    default=ROOT / "benchmarks" / "results" / "embedding_network.json")
    args = ap.parse_args()
    base, x, frames, q, ids, names = load(args.train)
    x = np.concatenate([x, mirror_features(x, names)])
    frames = np.concatenate([frames, mirror_frames(frames)])
    n = len(q)
    q = np.concatenate([q, q])
    ids = np.concatenate([ids, ids])
    val = (ids % 20) == 0
    mean, std = x[~val].mean(axis=0), x[~val].std(axis=0)
    std = np.where(std > 1e-6 * (1.0 + np.abs(mean)), std, 1.0)

    def standard(a: np.ndarray) -> np.ndarray:
        return np.clip((a - mean) / std, -8.0, 8.0).astype(np.float32)

    data = {"feats": standard(x), "waves": waveform_input(frames), "q": q, "val": val,
            "t": np.log(q - 1.0 + EPS).astype(np.float32),
            "first": np.arange(len(q)) < n}
    _, hx, hframes, hq, _, _ = load(args.heldout)
    from vfensemble.plane.classify import CANONICAL_CLASSES, default_classifier

    truth = np.array([CANONICAL_CLASSES.index(c) for c in default_classifier().predict(
        hq[:, 0], hq[:, 1]).labels.astype(str)])
    hf, hw = standard(hx), waveform_input(hframes)
    rows = []
    for embed in (False, True):
        net, info = train(embed, data, args)
        temp, table = temperature(net, data)
        est = TorchEstimator(net, hf, hw, {"temperature": temp, "class_base_rates": base})
        cal = calibrate(est, np.arange(len(hq)), hq, truth)
        cal.pop("_info")
        cal.pop("_ev")
        rows.append({"input": "features + waveform embedding" if embed else "features",
                     **info, "temperature": temp, "temperature_coverage_50_80_95": table,
                     **cal})
        print(json.dumps({k: rows[-1][k] for k in ("input", "train_s", "best_validation_nll",
                                                   "coverage", "mean_widths", "classes")}),
              flush=True)
    write_json_atomic(args.json, {
        "cpu": cpu_name(), "threads": 2, "setting": SETTING, "training_rows": int((~val).sum()),
        "training_members": int(n), "heldout_patients": int(len(hq)),
        "network": {"hidden": args.hidden, "hidden_layers": 3, "components": COMPONENTS,
                    "epochs": args.epochs, "batch": args.batch, "lr": args.lr,
                    "embedding": "Conv1d 6-32-48-64-64, kernel 9, stride 2, SiLU; mean and "
                                 "max over time, beside the features"},
        "estimators": rows})


if __name__ == "__main__":
    main()
