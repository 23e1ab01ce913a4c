"""Training of the Full CNN and post-training quantization of the Quantized one, on a D-Fire-layout set.

Reproducible from a seed: the initial weights come from ``seed``, and each epoch's shuffle and
augmentation from a generator seeded with (seed, epoch), so a run resumed from its checkpoint after
epoch k goes on exactly as the uninterrupted one would. A checkpoint is written after every epoch.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch import nn

from . import dfire
from .detector import to_tensor, weights_path
from .model import FireNet, ModelSpec, count_flops, count_params
from .quantize import quantize

CHECKPOINT = "last.pt"


@dataclass
class TrainOptions:
    data: Path
    weights_dir: Path
    work_dir: Path
    epochs: int = 14
    batch_size: int = 32
    learning_rate: float = 2e-4
    weight_decay: float = 1e-4
    seed: int = 0
    resume: bool = False
    val_share: float = 0.1
    calibration_frames: int = 512
    threads: int = 0
    stop_after: int = 0  # epochs to run in this call, then return with only the checkpoint (0: to the end)
    progress: bool = True
    spec: ModelSpec = field(default_factory=ModelSpec)


def _bar(iterable, enabled: bool, **kw):
    if not enabled:
        return iterable
    from tqdm import tqdm
    return tqdm(iterable, dynamic_ncols=True, **kw)


def _load_split(opts: TrainOptions, log: Callable[[str], None]):
    """Train and validation images: the set's own ``val/`` split if it has one, else a seeded share of
    ``train/`` (or of the root, for a set without split folders)."""
    root = Path(opts.data)
    train_split = "train" if (root / "train" / "images").is_dir() else None
    samples = dfire.list_samples(root, train_split)
    if not samples:
        raise ValueError(f"no images in {dfire.split_dir(root, train_split)}")
    w, h = opts.spec.input_width, opts.spec.input_height
    x, y = dfire.load_images(samples, w, h, _bar(samples, opts.progress, desc="load train", unit="img"))
    if (root / "val" / "images").is_dir():
        vs = dfire.list_samples(root, "val")
        xv, yv = dfire.load_images(vs, w, h, _bar(vs, opts.progress, desc="load val", unit="img"))
    else:
        order = np.random.default_rng(opts.seed).permutation(len(y))
        n_val = int(round(opts.val_share * len(y)))
        xv, yv, x, y = x[order[:n_val]], y[order[:n_val]], x[order[n_val:]], y[order[n_val:]]
    log(f"train: {len(y)} frames ({int(y.sum())} with fire), val: {len(yv)} frames ({int(yv.sum())} with fire)")
    return x, y, xv, yv


def _augment(batch: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """Horizontal flips and per-frame gain/offset on the 0..1 images (N, 3, H, W): the camera's exposure
    and white balance vary more between missions than a rendered set shows."""
    n = batch.shape[0]
    flip = torch.rand(n, generator=gen) < 0.5
    batch = torch.where(flip.view(n, 1, 1, 1), batch.flip(3), batch)
    gain = 0.75 + 0.5 * torch.rand(n, 1, 1, 1, generator=gen)
    tint = 1.0 + 0.08 * (torch.rand(n, 3, 1, 1, generator=gen) - 0.5)
    offset = 0.08 * (torch.rand(n, 1, 1, 1, generator=gen) - 0.5)
    return (batch * gain * tint + offset).clamp_(0.0, 1.0)


def _normalise(x01: torch.Tensor, spec: ModelSpec) -> torch.Tensor:
    return (x01 - torch.tensor(spec.mean).view(1, 3, 1, 1)) / torch.tensor(spec.std).view(1, 3, 1, 1)


def predict_array(net: nn.Module, x: np.ndarray, spec: ModelSpec, batch: int = 128) -> np.ndarray:
    """Probabilities for (N, H, W, 3) uint8 frames already at the input size."""
    net.eval()
    out = []
    with torch.inference_mode():
        for i in range(0, len(x), batch):
            out.append(torch.sigmoid(net(to_tensor(x[i:i + batch], spec))).numpy())
    return np.concatenate(out) if out else np.empty(0)


def train(opts: TrainOptions, log: Callable[[str], None] = print) -> dict:
    """Train, checkpoint every epoch, then write ``full.pt`` and ``quantized.pt`` to ``weights_dir``."""
    if opts.threads:
        torch.set_num_threads(opts.threads)
    spec = opts.spec
    work, wdir = Path(opts.work_dir), Path(opts.weights_dir)
    work.mkdir(parents=True, exist_ok=True)
    wdir.mkdir(parents=True, exist_ok=True)
    x, y, xv, yv = _load_split(opts, log)

    torch.manual_seed(opts.seed)
    net = FireNet(spec)
    opt = torch.optim.AdamW(net.parameters(), lr=opts.learning_rate, weight_decay=opts.weight_decay)
    steps_per_epoch = math.ceil(len(y) / opts.batch_size)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=opts.learning_rate, epochs=opts.epochs,
                                                steps_per_epoch=steps_per_epoch, pct_start=0.15)
    # Generated sets and D-Fire are both unbalanced, the other way round: weigh positives by the ratio.
    pos = max(int(y.sum()), 1)
    loss_fn = nn.BCEWithLogitsLoss(pos_weight=torch.tensor((len(y) - pos) / pos))
    history: list[dict] = []
    start = 0
    ckpt_path = work / CHECKPOINT
    if opts.resume and ckpt_path.is_file():
        ck = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        if ck["spec"] != spec.to_dict() or ck["seed"] != opts.seed or ck["epochs"] != opts.epochs:
            raise ValueError(f"{ckpt_path} was written with another spec, seed or epoch count; "
                             "start afresh without --resume or point --work elsewhere")
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        start, history = ck["epoch"] + 1, ck["history"]
        log(f"resumed from {ckpt_path} after epoch {start}/{opts.epochs}")

    x_t = torch.from_numpy(x).permute(0, 3, 1, 2)  # uint8, converted per batch to keep memory small
    y_t = torch.from_numpy(y).float()
    end = min(opts.epochs, start + opts.stop_after) if opts.stop_after else opts.epochs
    for epoch in range(start, end):
        gen = torch.Generator().manual_seed(opts.seed * 100_003 + epoch)
        order = torch.randperm(len(y), generator=gen)
        net.train()
        t0, seen, loss_sum = time.perf_counter(), 0, 0.0
        bar = _bar(range(steps_per_epoch), opts.progress, desc=f"epoch {epoch + 1}/{opts.epochs}", unit="batch")
        for b in bar:
            idx = order[b * opts.batch_size:(b + 1) * opts.batch_size]
            xb = _normalise(_augment(x_t[idx].float().div_(255.0), gen), spec)
            loss = loss_fn(net(xb), y_t[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            seen += len(idx)
            loss_sum += loss.item() * len(idx)
            if opts.progress and b % 5 == 0:
                bar.set_postfix(loss=f"{loss_sum / seen:.4f}")
        pv = predict_array(net, xv, spec)
        val_acc = float(((pv >= 0.5) == (yv == 1)).mean()) if len(yv) else float("nan")
        history.append({"epoch": epoch + 1, "loss": loss_sum / max(seen, 1), "val_accuracy": val_acc,
                        "seconds": time.perf_counter() - t0})
        log(f"epoch {epoch + 1}/{opts.epochs}: loss {loss_sum / max(seen, 1):.4f}, val accuracy {val_acc:.4f}, "
            f"{time.perf_counter() - t0:.0f} s")
        torch.save({"model": net.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                    "epoch": epoch, "history": history, "spec": spec.to_dict(), "seed": opts.seed,
                    "epochs": opts.epochs}, ckpt_path)

    if end < opts.epochs:
        log(f"stopped after epoch {end}/{opts.epochs}; go on with --resume")
        return {"stopped_after": end, "history": history}
    net.eval()
    meta = {"seed": opts.seed, "epochs": opts.epochs, "data": str(opts.data), "train_frames": len(y),
            "history": history, "params": count_params(net), "flops_per_frame": count_flops(net, spec)}
    torch.save({"spec": spec.to_dict(), "state_dict": net.state_dict(), "meta": meta},
               weights_path("full", wdir))
    # Calibrate on un-augmented training frames, spread over the whole set rather than its first files.
    n_cal = min(opts.calibration_frames, len(y))
    cal_idx = np.random.default_rng(opts.seed + 1).choice(len(y), n_cal, replace=False)
    cal = [to_tensor(x[cal_idx[i:i + 64]], spec) for i in range(0, n_cal, 64)]
    qnet = quantize(net, cal)
    torch.save({"spec": spec.to_dict(), "state_dict": qnet.state_dict(),
                "meta": {**meta, "calibration_frames": n_cal}}, weights_path("quantized", wdir))
    log(f"wrote {weights_path('full', wdir)} and {weights_path('quantized', wdir)}")
    return meta
