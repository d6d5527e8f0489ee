"""Train the glottis U-Net shipped as `vfensemble/hsv/models/glottis_unet.onnx`.
Needs the training extra: `pip install -e ".[train]"` (PyTorch, CPU is enough).

    python tools/train_segmenter.py --data /path/to/bagls_dev --out glottis_unet.onnx \
        [--init earlier.onnx|earlier.pt]

Reproducible: seeded (numpy, torch), a fixed number of steps, 1 thread. Trains on the
recordings of the development split that are not in `vfensemble.hsv.devset.HOLDOUT_IDS`;
the held-out ones are never read here, unless `--include-holdout` is given: then all 37 are
trained on (the final fit after the recipe was chosen and its held-out score taken: a model
so trained has no held-out score of its own). One network serves both passes of `vfensemble.hsv.
network` (locate on the whole frame, segment a crop around the candidate), so a training
sample is either a whole frame (`--whole` of them) or a crop around the expert glottis
(jittered in centre and size like the locating pass's boxes, some at the recording's glottis
place on closed frames, some anywhere), resampled by the same functions as at inference
(`preprocess`, `crop_affine`, `warp_to_input`, `standardise`), then augmented (rotation,
flips, scale, gamma, gain, illumination gradient, blur, noise, colour-to-grey weights).
Loss: binary cross-entropy plus a soft Dice per open sample (the score judged is per frame).
After training the model is exported to ONNX and checked: OpenCV's `cv2.dnn` must give the
same logits as PyTorch on a few inputs (printed).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from vfensemble.hsv.devset import HOLDOUT_IDS, read_recording_folder, recording_folders
from vfensemble.hsv.masks import to_mask
from vfensemble.hsv.network import (
    CROP_GAIN,
    CROP_MARGIN_PX,
    INPUT_HW,
    MIN_CROP_PX,
    crop_affine,
    segment_glottis_network,
    standardise,
    warp_to_input,
)
from vfensemble.hsv.video import read_frames


def block(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, padding=1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(True),
        nn.Conv2d(c_out, c_out, 3, padding=1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(True))


class UNet(nn.Module):
    """U-Net (Ronneberger 2015) with `widths` channels per level, one logit per pixel."""

    def __init__(self, widths: tuple[int, ...] = (8, 16, 32, 64, 128)):
        super().__init__()
        self.down = nn.ModuleList()
        c = 1
        for w in widths:
            self.down.append(block(c, w))
            c = w
        self.pool = nn.MaxPool2d(2)
        self.up = nn.ModuleList()
        self.merge = nn.ModuleList()
        for w in reversed(widths[:-1]):
            self.up.append(nn.ConvTranspose2d(c, w, 2, stride=2))
            self.merge.append(block(2 * w, w))
            c = w
        self.head = nn.Conv2d(c, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        skips = []
        for i, d in enumerate(self.down):
            x = d(x if i == 0 else self.pool(x))
            skips.append(x)
        for up, merge, skip in zip(self.up, self.merge, reversed(skips[:-1]), strict=True):
            x = merge(torch.cat([up(x), skip], dim=1))
        return self.head(x)


def load_onnx_weights(model: UNet, path: Path) -> None:
    """Weights of an exported `UNet` ONNX file (its batch norms folded into the convolutions
    by the export) into `model`: each convolution gets the folded weight, its batch norm
    becomes the identity plus the folded bias. Train such a model with its batch norms in
    eval mode (`freeze_norms`), so they stay the identity."""
    import onnx
    from onnx import numpy_helper

    graph = onnx.load(str(path)).graph
    init = {t.name: numpy_helper.to_array(t) for t in graph.initializer}
    convs = [n for n in graph.node if n.op_type == "Conv"]
    modules = [m for m in model.modules() if type(m) is nn.Conv2d]
    if len(convs) != len(modules):
        raise SystemExit(f"{path}: {len(convs)} convolutions, the UNet has {len(modules)}")
    norms = {id(seq[i]): seq[i + 1] for seq in model.modules() if isinstance(seq, nn.Sequential)
             for i in range(len(seq) - 1) if type(seq[i]) is nn.Conv2d}
    with torch.no_grad():
        for node, conv in zip(convs, modules, strict=True):
            conv.weight.copy_(torch.from_numpy(init[node.input[1]]))
            bias = torch.from_numpy(init[node.input[2]])
            if id(conv) in norms:
                bn = norms[id(conv)]
                bn.weight.fill_(1.0)
                bn.bias.copy_(bias)
                bn.running_mean.zero_()
                bn.running_var.fill_(1.0 - bn.eps)
            else:
                conv.bias.copy_(bias)
        for i, up in enumerate(model.up):
            up.weight.copy_(torch.from_numpy(init[f"up.{i}.weight"]))
            up.bias.copy_(torch.from_numpy(init[f"up.{i}.bias"]))


def onnx_widths(path: Path) -> tuple[int, ...]:
    """The per-level widths of an exported `UNet` ONNX file (from its down blocks' first
    convolutions)."""
    import onnx

    graph = onnx.load(str(path)).graph
    convs = [n for n in graph.node if n.op_type == "Conv"]
    shapes = {t.name: tuple(t.dims) for t in graph.initializer}
    levels = (len(convs) + 1) // 4  # 2 per down block, 2 per merge block (one fewer), 1 head
    return tuple(int(shapes[convs[2 * i].input[1]][0]) for i in range(levels))


def widen(narrow: UNet, wide: UNet, rng: torch.Generator) -> None:
    """`wide` (the same levels, at least as many channels at each) computing what `narrow`
    computes (function-preserving widening, as Net2Net's but with new channels that start
    small and random): each old channel keeps its weights and reads old channels only; each
    new channel reads every channel with small random weights (a tenth of He's scale), and
    no old channel reads it yet, so training grows it from zero influence."""
    def in_map(name: str, n_in: int, w_in: int) -> torch.Tensor:
        if name.split(".")[0] == "merge" and name.split(".")[2:] == ["0", "weight"]:
            half_n, half_w = n_in // 2, w_in // 2  # [up(x), skip]: both halves widen
            return torch.cat([torch.arange(half_n), half_w + torch.arange(half_n)])
        return torch.arange(n_in)

    old = dict(narrow.named_parameters()) | dict(narrow.named_buffers())
    eps = next(m.eps for m in wide.modules() if isinstance(m, nn.BatchNorm2d))
    with torch.no_grad():
        for name, t in list(wide.named_parameters()) + list(wide.named_buffers()):
            o = old[name]
            if t.shape == o.shape:
                t.copy_(o)
                continue
            if t.dim() == 1:  # biases and batch-norm vectors: old entries, then identity
                fill = {"weight": 1.0, "running_var": 1.0 - eps}.get(name.rsplit(".", 1)[-1],
                                                                       0.0)
                t.fill_(fill)
                t[:o.shape[0]] = o
                continue
            transposed = name.startswith("up.")  # ConvTranspose2d: (in, out, k, k)
            w = t.transpose(0, 1) if transposed else t
            ow = o.transpose(0, 1) if transposed else o
            fan_in = w.shape[1] * w.shape[2] * w.shape[3]
            w.copy_(torch.randn(w.shape, generator=rng) * 0.1 * np.sqrt(2.0 / fan_in))
            w[:ow.shape[0]] = 0.0
            w[:ow.shape[0]][:, in_map(name, ow.shape[1], w.shape[1])] = ow


def freeze_norms(model: nn.Module) -> None:
    """Batch norms to eval mode with fixed parameters (weights from a folded ONNX file)."""
    for m in model.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.eval()
            m.weight.requires_grad_(False)


@dataclass
class Frame:
    """One training frame: image (H, W) or (H, W, 3) float32, expert mask (H, W) float32, the
    box (x0, y0, x1, y1) of its glottis (None when closed) and of its recording's glottis."""

    image: np.ndarray
    mask: np.ndarray
    box: tuple[float, float, float, float] | None
    place: tuple[float, float, float, float]


def box_of(mask: np.ndarray) -> tuple[float, float, float, float] | None:
    ys, xs = np.nonzero(mask)
    if not ys.size:
        return None
    return float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1)


def load_split(root: Path, include_holdout: bool = False) -> list[Frame]:
    """The frames of the fitting part (of every recording when `include_holdout`) at native
    size; colour recordings keep their colour (turned grey with random weights when sampled)."""
    out = []
    for folder in recording_folders(root):
        if not include_holdout and int(folder.name.rsplit("_", 1)[-1]) in HOLDOUT_IDS:
            continue
        rec = read_recording_folder(folder)
        place = box_of(rec.masks.any(axis=0))
        files = sorted((p for p in folder.iterdir() if p.suffix in (".jpg", ".png")
                        and not p.stem.endswith("_seg")), key=lambda p: (len(p.stem), p.stem))
        for f, m, file in zip(rec.frames, rec.masks, files, strict=True):
            image = f
            colour = cv2.imread(str(file), cv2.IMREAD_COLOR).astype(np.float32)
            if np.abs(colour[..., 0] - colour[..., 2]).mean() > 1.0:
                image = colour
            out.append(Frame(image, m.astype(np.float32), box_of(m), place))
    return out


def load_frames_folder(folder: Path) -> list[Frame]:
    """Single frames of other recordings (`K.png`, `K_seg.png`: the flat layout of
    `bagls_frames_extra`), each its own recording: its place is its glottis's box, or the
    frame's middle half when closed (where a crop of a closed frame is drawn)."""
    out = []
    for image_file in sorted(folder.glob("*.png")):
        if image_file.stem.endswith("_seg"):
            continue
        image = read_frames(image_file)[0]
        mask = to_mask(read_frames(folder / f"{image_file.stem}_seg.png")[0])
        rows, cols = mask.shape
        box = box_of(mask)
        place = box or (cols / 4, rows / 4, 3 * cols / 4, 3 * rows / 4)
        out.append(Frame(image, mask.astype(np.float32), box, place))
    return out


def consistent(masks: np.ndarray, t: int, min_dice: float) -> bool:
    """Whether frame `t`'s mask agrees with both neighbours' (all three closed, or all open
    with a Dice of at least `min_dice` with each): a glottis moves little in one frame at
    3000-8000 frames/s, so a mask that jumps is a mistake of the network, not a motion."""
    trio = masks[t - 1:t + 2]
    open_ = trio.any(axis=(1, 2))
    if not open_.any():
        return True
    if not open_.all():
        return False
    a = masks[t]
    for b in (masks[t - 1], masks[t + 1]):
        if 2.0 * (a & b).sum() / (a.sum() + b.sum()) < min_dice:
            return False
    return True


def pseudo_labels(folder: Path, model: Path | None, min_dice: float = 0.6) -> list[Frame]:
    """Pseudo-labelled frames of unlabelled clips of consecutive frames (`clip*.mp4`, the
    layout of `bagls_clips_dev`): each clip segmented by the network at `model` (the shipped
    one when None) as `extract` does, keeping the frames whose mask is temporally consistent
    (`consistent`; first and last frames dropped); the clip's place is the box of all its
    masks."""
    out = []
    for video in sorted(folder.glob("clip*.mp4")):
        frames = read_frames(video)
        masks = segment_glottis_network(frames, model)
        place = box_of(masks.any(axis=0))
        if place is None:
            continue
        for t in range(1, len(frames) - 1):
            if consistent(masks, t, min_dice):
                out.append(Frame(frames[t], masks[t].astype(np.float32), box_of(masks[t]),
                                 place))
    return out


SMALL_PX = 100  # a glottis of fewer native pixels than this is "small" (`--small-weight`)


def grey(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    if image.ndim == 2:
        return image
    w = rng.dirichlet([4.0, 4.0, 4.0])
    return (image @ w).astype(np.float32)


def sample(fr: Frame, rng: np.random.Generator, whole: bool, strength: float = 1.0
           ) -> tuple[np.ndarray, np.ndarray]:
    """(input image before standardising, target) of `INPUT_HW` from one frame: the whole
    frame as the locating pass sees it, or a crop as the segmenting pass sees it, with
    random rotation, flips and scale, and `intensity` changes; `strength` scales the ranges
    of rotation, scale, shift and grey levels (1: the recipe's; the random stream is the same
    at any strength)."""
    image = grey(fr.image, rng)
    rows, cols = fr.mask.shape
    h, w = INPUT_HW
    if whole:
        image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)  # as `preprocess`
        mask = cv2.resize(fr.mask, (w, h), interpolation=cv2.INTER_AREA)
        center, scale = np.array([w / 2, h / 2]), 1.0
        base = np.eye(3)
    else:
        u = rng.random()
        if fr.box is not None and u < 0.85:
            x0, y0, x1, y1 = fr.box
            gain = rng.uniform(0.75, 1.45) * CROP_GAIN
        elif u < 0.92:
            x0, y0, x1, y1 = fr.place
            gain = rng.uniform(0.3, 1.2) * CROP_GAIN
        else:  # anywhere: what a wrong candidate of the locating pass would give
            cx, cy = rng.uniform(0, cols), rng.uniform(0, rows)
            half = rng.uniform(10, max(rows, cols) / 2)
            x0, y0, x1, y1 = cx - half, cy - half, cx + half, cy + half
            gain = CROP_GAIN
        side = max(MIN_CROP_PX * rng.uniform(0.8, 1.25),
                   gain * max(x1 - x0, y1 - y0) + CROP_MARGIN_PX * rng.uniform(0.5, 1.5))
        c = np.array([(x0 + x1) / 2, (y0 + y1) / 2]) + rng.normal(0, 0.1 * side, size=2)
        base = np.vstack([crop_affine(tuple(c), side), [0, 0, 1]])
        mask = fr.mask
        center, scale = np.array([w / 2, h / 2]), 1.0
    # Rotation, anisotropic scale, flips and shift about the input's centre, after `base`.
    angle = np.deg2rad(strength * rng.uniform(-25, 25))
    s = np.exp(strength * rng.uniform(-0.3, 0.3, size=2)) * scale
    flip = np.diag([-1.0 if rng.random() < 0.5 else 1.0, -1.0 if rng.random() < 0.3 else 1.0])
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    lin = rot @ np.diag(s) @ flip
    shift = strength * rng.uniform(-0.1, 0.1, size=2) * (w, h) if whole else np.zeros(2)
    aug = np.eye(3)
    aug[:2, :2] = lin
    aug[:2, 2] = center - lin @ center + shift
    affine = (aug @ base)[:2]
    if whole:
        x = cv2.warpAffine(image, affine, (w, h), flags=cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REFLECT)
        y = cv2.warpAffine(mask, affine, (w, h), flags=cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REFLECT)
    else:
        x = warp_to_input(image, affine)
        y = warp_to_input(mask, affine)
    return intensity(x, rng, strength), y


def intensity(x: np.ndarray, rng: np.random.Generator, strength: float = 1.0) -> np.ndarray:
    """Grey-level changes: gamma, gain and offset (with clipping), a linear illumination
    gradient, blur, noise; `strength` scales their ranges (in log for the gain)."""
    h, w = x.shape
    x = np.clip(x / 255.0, 0, 1) ** np.exp(strength * rng.uniform(-0.5, 0.5))
    yy, xx = np.mgrid[-0.5:0.5:h * 1j, -0.5:0.5:w * 1j]
    x = x * (1 + strength * rng.uniform(-0.5, 0.5) * xx + strength * rng.uniform(-0.5, 0.5) * yy)
    x = np.clip(x * rng.uniform(0.6, 1.5) ** strength + strength * rng.uniform(-0.1, 0.1), 0, 1.2)
    if rng.random() < 0.3 * strength:
        x = cv2.GaussianBlur(x.astype(np.float32), (0, 0), rng.uniform(0.5, 1.8))
    x = x + strength * rng.normal(0, rng.uniform(0, 0.05), size=x.shape)
    return (x * 255.0).astype(np.float32)


def loss_fn(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy plus a soft Dice per sample with a glottis (the score judged is
    per frame, so a small glottis weighs as much as a large one)."""
    bce = nn.functional.binary_cross_entropy_with_logits(logits, target)
    p = torch.sigmoid(logits)
    inter = (p * target).sum(dim=(1, 2, 3))
    total = p.sum(dim=(1, 2, 3)) + target.sum(dim=(1, 2, 3))
    open_ = target.sum(dim=(1, 2, 3)) > 0.5
    if not bool(open_.any()):
        return bce
    dice = 1 - (2 * inter[open_] + 1) / (total[open_] + 1)
    return bce + dice.mean()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--whole", type=float, default=0.35,
                    help="fraction of samples that are whole frames (the rest are crops)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--small-weight", type=float, default=1.0,
                    help=f"sampling weight of frames whose glottis covers fewer than {SMALL_PX} "
                         "native px (nearly closed: where the per-frame Dice is lost); others 1")
    ap.add_argument("--init", type=Path, default=None,
                    help="start from these weights (.pt written by an earlier run, or its .onnx)")
    ap.add_argument("--include-holdout", action="store_true",
                    help="train on all recordings, the held-out ones too (the final fit: the "
                         "held-out score then belongs to the model trained without them)")
    ap.add_argument("--widths", default=None,
                    help="channels per level, e.g. 8,16,32,128,256 (default: those of --init, "
                         "else 8,16,32,64,128); wider than --init's: the network is widened "
                         "without changing what it computes (`widen`), then trained")
    ap.add_argument("--augment-strength", type=float, default=1.0,
                    help="scale of the augmentation's ranges (1: the recipe's); a last, milder "
                         "run fits the frames as they are")
    ap.add_argument("--extra", type=Path, default=None,
                    help="a flat folder of single labelled frames of other recordings "
                         "(bagls_frames_extra): trained on as drawn by --mix")
    ap.add_argument("--clips", type=Path, default=None,
                    help="a folder of unlabelled clips of consecutive frames (bagls_clips_dev): "
                         "pseudo-labelled by --init's network (the shipped one if --init is "
                         "not an .onnx), temporally consistent frames only")
    ap.add_argument("--pseudo-min-dice", type=float, default=0.6,
                    help="a pseudo-labelled frame is kept when its mask has at least this Dice "
                         "with each neighbour's")
    ap.add_argument("--mix", default="0.6,0.15,0.25",
                    help="fractions of samples drawn from the development recordings, --extra "
                         "and --clips (those given; renormalised)")
    ap.add_argument("--checkpoint-every", type=int, default=0,
                    help="every this many steps, export the network to "
                         "OUT's folder/checkpoints/step_NNNNN.onnx (with its step and seconds "
                         "in a .json beside it): for a Dice curve scored outside this script")
    # One thread: on 2 shared cores, two OpenMP threads wait on each other (measured 6x slower)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(1)  # the augmentation is light; the cores belong to PyTorch
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    frames = load_split(args.data, args.include_holdout)
    part = "all recordings" if args.include_holdout else "held-out recordings left out"
    print(f"{len(frames)} frames to fit ({part}), {sum(f.box is None for f in frames)} closed",
          flush=True)
    small = np.array([0 < f.mask.sum() < SMALL_PX for f in frames])
    weights = np.where(small, args.small_weight, 1.0)
    weights /= weights.sum()
    print(f"{small.sum()} frames with a glottis below {SMALL_PX} px, sampled with weight "
          f"{args.small_weight}", flush=True)
    sources, source_p = other_sources(args, weights)
    frozen = args.init is not None and args.init.suffix == ".onnx"
    base = onnx_widths(args.init) if frozen else (8, 16, 32, 64, 128)
    widths = tuple(int(w) for w in args.widths.split(",")) if args.widths else base
    model = UNet(widths)
    if frozen and widths != base:
        narrow = UNet(base)
        load_onnx_weights(narrow, args.init)
        widen(narrow, model, torch.Generator().manual_seed(args.seed))
        print(f"widened {base} -> {widths}", flush=True)
    elif frozen:
        load_onnx_weights(model, args.init)
    elif args.init is not None:
        model.load_state_dict(torch.load(args.init))
    print(f"{sum(p.numel() for p in model.parameters())} parameters", flush=True)
    if frozen:
        freeze_norms(model)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=args.lr,
                            weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr, total_steps=args.steps,
                                                pct_start=0.1)
    t0 = time.time()
    running = 0.0
    for step in range(args.steps):
        if sources:  # each sample from a source drawn by --mix
            batch = [draw(sources, source_p, frames, weights, rng) for _ in range(args.batch)]
        elif args.small_weight == 1.0:  # uniform: the random stream of the earlier runs
            batch = [frames[i] for i in rng.integers(0, len(frames), size=args.batch)]
        else:
            batch = [frames[i] for i in rng.choice(len(frames), size=args.batch, p=weights)]
        pairs = [sample(fr, rng, rng.random() < args.whole, args.augment_strength)
                 for fr in batch]
        x = np.stack([standardise(p[0]) for p in pairs])[:, None].astype(np.float32)
        y = np.stack([p[1] for p in pairs])[:, None].astype(np.float32)
        model.train()
        if frozen:
            freeze_norms(model)
        loss = loss_fn(model(torch.from_numpy(x)), torch.from_numpy(y))
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        running = 0.98 * running + 0.02 * loss.item() if step else loss.item()
        if step % 50 == 0 or step == args.steps - 1:
            print(f"step {step} loss {running:.4f} {time.time() - t0:.0f} s", flush=True)
        if args.checkpoint_every and (step + 1) % args.checkpoint_every == 0:
            checkpoint(model, args.out.parent / "checkpoints", step + 1, time.time() - t0, x[:4])
            if frozen:
                freeze_norms(model)
    model.eval()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(model.state_dict(), args.out.with_suffix(".pt"))  # for a look with PyTorch
    export(model, args.out, x[:4])  # the last batch's inputs


def other_sources(args: argparse.Namespace, weights: np.ndarray
                  ) -> tuple[list[list[Frame]], np.ndarray]:
    """The --extra and --clips frames as sources beside the development recordings, with the
    probability of drawing each source (--mix); none given: ([], [])."""
    extra = load_frames_folder(args.extra) if args.extra is not None else []
    init = args.init if args.init is not None and args.init.suffix == ".onnx" else None
    clips = pseudo_labels(args.clips, init, args.pseudo_min_dice) if args.clips else []
    if extra:
        print(f"{len(extra)} frames of other recordings ({args.extra}), "
              f"{sum(f.box is None for f in extra)} closed", flush=True)
    if clips:
        print(f"{len(clips)} pseudo-labelled clip frames ({args.clips}, Dice with neighbours "
              f">= {args.pseudo_min_dice}), {sum(f.box is None for f in clips)} closed",
              flush=True)
    if not extra and not clips:
        return [], np.array([])
    mix = np.array([float(v) for v in args.mix.split(",")])
    use = np.array([True, bool(extra), bool(clips)])
    p = np.where(use, mix, 0.0)
    return [[], extra, clips], p / p.sum()


def draw(sources: list[list[Frame]], source_p: np.ndarray, frames: list[Frame],
         weights: np.ndarray, rng: np.random.Generator) -> Frame:
    """One training frame: a source by `source_p` (0: the development recordings, drawn by
    `weights`; the others uniformly)."""
    k = rng.choice(len(source_p), p=source_p)
    if k == 0:
        return frames[rng.choice(len(frames), p=weights)]
    return sources[k][rng.integers(0, len(sources[k]))]


def checkpoint(model: nn.Module, folder: Path, step: int, seconds: float, xin: np.ndarray
               ) -> None:
    """The network at `step` as folder/step_NNNNN.onnx, with {step, seconds} beside it."""
    import json

    folder.mkdir(parents=True, exist_ok=True)
    model.eval()
    out = folder / f"step_{step:05d}.onnx"
    export(model, out, xin)
    out.with_suffix(".json").write_text(json.dumps({"step": step, "seconds": seconds}) + "\n")


def export(model: nn.Module, out: Path, xin: np.ndarray) -> None:
    """ONNX export (batch axis dynamic) and the cv2.dnn-versus-PyTorch check on inputs `xin`."""
    x = torch.zeros(1, 1, *INPUT_HW)
    torch.onnx.export(model, x, str(out), dynamo=False, input_names=["frame"],
                      output_names=["logit"], opset_version=13,
                      dynamic_axes={"frame": {0: "n"}, "logit": {0: "n"}})
    with torch.no_grad():
        ref = model(torch.from_numpy(xin)).numpy()
    net = cv2.dnn.readNetFromONNX(str(out))
    net.setInput(xin)
    got = net.forward()
    agree = float(np.mean((got > 0) == (ref > 0)))
    print(f"exported {out} ({out.stat().st_size / 1e6:.2f} MB); cv2.dnn vs torch: max |logit "
          f"difference| {np.abs(got - ref).max():.2e}, sign agreement {agree:.6f}", flush=True)


if __name__ == "__main__":
    main()
