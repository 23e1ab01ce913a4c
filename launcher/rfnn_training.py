"""Training and evaluating the two forward-looking networks on the warm-up dataset.

Both networks estimate the mutual reward the executed action led to: rr = mu1 * eta - mu2 * P_constr -
mu3 * P_T, from the raw terms through the dataset's reward normaliser. The area-prioritization term is
left out of the target because D3ARC subtracts mu4 * AP of each candidate outside the network
(docs/design.md#rewards-and-their-normalisation), and D3AR has none.

The split is by mission (85/10/5 of the missions, ``rfnn.split``, each mission's side drawn from a
hash of its id), so that no mission has samples on both sides, a mission keeps its side as the
dataset grows, and ``d3arc rfnn eval`` finds the same evaluation split the networks were tested on.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from d3arc.decision import rfnn
from d3arc.decision.dataset import DATASET_NORMALISER, Loaded, load
from d3arc.decision.reward import TERMS, Normaliser

SPLIT_SEED = 20_240_613
NAMES = ("train", "validation", "evaluation")


def targets(terms: np.ndarray, normaliser: Normaliser, mu) -> np.ndarray:
    """rr without the area-prioritization term, for raw term rows (eta, constr, time_s, ap)."""
    t = {name: np.asarray(normaliser.scale(name, terms[:, j]), dtype=np.float64) for j, name in enumerate(TERMS)}
    return mu[0] * t["eta"] - mu[1] * t["constr"] - mu[2] * t["time"]


def split_by_mission(missions: np.ndarray, shares, seed: int = SPLIT_SEED) -> dict[str, np.ndarray]:
    """Row indices of each split; whole missions go to one side, each by a hash of its id, so that a
    mission keeps its side as the dataset grows (the evaluation split of a larger dataset holds the
    smaller one's) and ``d3arc rfnn eval`` finds the split the networks were tested on."""
    ids = sorted(set(missions.tolist()))
    edges = np.cumsum(shares)[:2]
    u = {m: int.from_bytes(hashlib.sha256(f"{seed}:{m}".encode()).digest()[:8], "big") / 2.0 ** 64 for m in ids}
    side = {m: NAMES[int(np.searchsorted(edges, v, side="right"))] for m, v in u.items()}
    # A small dataset may draw no mission for a small split: it then takes the train missions whose
    # draws lie nearest its share (at most one each), which a grown dataset no longer needs.
    for name, edge in (("evaluation", 1.0), ("validation", edges[1])):
        train = [m for m in ids if side[m] == "train"]
        if name not in side.values() and len(train) > 1:
            side[max(train, key=lambda m: u[m] - edge if u[m] <= edge else -1.0)] = name
    return {name: np.flatnonzero(np.isin(missions, [m for m in ids if side[m] == name])) for name in NAMES}


def figures(y: np.ndarray, pred: np.ndarray, baseline: float) -> dict[str, float]:
    err = pred - y
    ss_tot = float(((y - y.mean()) ** 2).sum()) if len(y) else 0.0
    return {"mae": float(np.abs(err).mean()), "rmse": float(math.sqrt((err ** 2).mean())),
            "r2": 1.0 - float((err ** 2).sum()) / ss_tot if ss_tot > 0 else float("nan"),
            "mae_mean_baseline": float(np.abs(baseline - y).mean()), "samples": int(len(y))}


def per_mission_mae(y: np.ndarray, pred: np.ndarray, missions: np.ndarray) -> dict[str, float]:
    """Each mission's MAE (its robots pooled: the dataset keeps no robot index)."""
    err = np.abs(pred - y)
    return {str(m): float(err[missions == m].mean()) for m in sorted(set(missions.tolist()))}


def look_forward_reference(maes: dict[str, dict[str, float]]) -> dict:
    """MAE^max of the paper's LFA for each network: the largest per-mission MAE over the evaluation
    split's missions, which the RC puts in each mission's record so one mission's LFA can be computed."""
    return {"mae_max": {kind: max(per.values()) for kind, per in maes.items()},
            "missions": {kind: len(per) for kind, per in maes.items()},
            "from": "the largest per-mission MAE on the warm-up dataset's evaluation split (robots pooled)"}


@dataclass
class Trained:
    model: object
    curve: dict[str, list[float]]
    epochs: int
    best_epoch: int
    wall_s: float


def train_one(config, kind: str, x: dict[str, np.ndarray], y: dict[str, np.ndarray], *, lr: float, epochs: int,
              seed: int = 0, progress: bool = True, out: TextIO | None = None) -> Trained:
    """Adam on MSE, batch ``rfnn.batch_size``, early stopping on the validation loss with the
    configured patience; the best epoch's weights are the ones returned."""
    import torch
    from tqdm import tqdm

    # One thread: these networks are too small for intra-op parallelism to pay, and on a loaded
    # two-core machine a second thread makes training several times slower.
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    model = rfnn.build_for(config, kind)
    rfnn.set_input_scaling(model, x["train"])
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    xt, yt = (torch.as_tensor(x["train"], dtype=torch.float32), torch.as_tensor(y["train"], dtype=torch.float32))
    xv, yv = (torch.as_tensor(x["validation"], dtype=torch.float32),
              torch.as_tensor(y["validation"], dtype=torch.float32))
    batch, patience = config.rfnn.batch_size, config.rfnn.early_stopping_patience
    gen = torch.Generator().manual_seed(seed)
    curve = {"train": [], "validation": []}
    best, best_epoch, best_state, waited = math.inf, 0, None, 0
    t0 = time.monotonic()
    bar = tqdm(range(epochs), desc=f"{kind} RFNN", unit="epoch", disable=not progress, file=out, dynamic_ncols=True)
    for epoch in bar:
        model.train()
        perm = torch.randperm(len(xt), generator=gen)
        total = 0.0
        for i in range(0, len(xt), batch):
            idx = perm[i:i + batch]
            opt.zero_grad()
            loss = torch.nn.functional.mse_loss(model(xt[idx]), yt[idx])
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        model.eval()
        with torch.no_grad():
            val = float(torch.nn.functional.mse_loss(model(xv), yv)) if len(xv) else math.nan
        curve["train"].append(total / max(1, len(xt)))
        curve["validation"].append(val)
        bar.set_postfix_str(f"train {curve['train'][-1]:.4g}, validation {val:.4g}")
        if val < best - 1e-12:
            best, best_epoch, waited = val, epoch, 0
            best_state = {k: v.clone() for k, v in model.state_dict().items()}
        else:
            waited += 1
            if waited >= patience:
                break
    bar.close()
    if best_state is not None:
        model.load_state_dict(best_state)
    model.eval()
    return Trained(model, curve, len(curve["train"]), best_epoch, time.monotonic() - t0)


def prepare(config, data_dir: Path, out: TextIO | None = None):
    """The dataset, its reward normaliser (the one stored beside it, else fitted), every row's target
    and the split: what training, the learning curve and the learning-rate sweep all start from.
    Unreadable shards are named on ``out``; too few samples or an empty split is a ValueError."""
    data = load(data_dir)
    for path, why in data.bad:
        print(f"[rfnn] {path}: unreadable, left out ({why})", file=out)
    if len(data.samples) < 10:
        raise ValueError(f"{data_dir} holds {len(data.samples)} samples; run d3arc warmup first")
    norm_path = Path(data_dir) / DATASET_NORMALISER
    normaliser = Normaliser.load(norm_path) if norm_path.exists() else Normaliser.fit(data.samples.terms)
    y_all = targets(data.samples.terms, normaliser, config.d3arc.reward_mu)
    parts = split_by_mission(data.missions, config.rfnn.split)
    empty = [k for k, v in parts.items() if len(v) == 0]
    if empty:
        raise ValueError(f"{data_dir}: {report_missions(data)} missions leave no mission for the {', '.join(empty)} "
                         f"split ({config.rfnn.split}); collect more with d3arc warmup")
    return data, normaliser, y_all, parts


def report_missions(data: Loaded) -> int:
    return len(set(data.missions.tolist()))


def features(data: Loaded, kind: str) -> np.ndarray:
    return data.samples.rc if kind == "rc" else data.samples.robot


def plot_curves(curves: dict[str, dict[str, list[float]]], path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(curves), figsize=(5 * len(curves), 3.6), squeeze=False)
    for ax, (kind, curve) in zip(axes[0], curves.items()):
        for name, values in curve.items():
            ax.plot(range(1, len(values) + 1), values, label=name)
        ax.set_yscale("log")
        ax.set_xlabel("epoch")
        ax.set_ylabel("MSE of rr")
        ax.set_title(f"{kind} RFNN")
        ax.legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def train(config, data_dir: Path, out_dir: Path, *, lr: float | None = None, epochs: int | None = None,
          progress: bool = True, out: TextIO | None = None) -> dict:
    """Both networks trained on ``data_dir``'s samples, saved with the normaliser into ``out_dir``
    (the files the d3arc and d3ar strategies load), with ``training.json`` and ``training-loss.png``."""
    data, normaliser, y_all, parts = prepare(config, data_dir, out)
    lr = config.rfnn.learning_rate if lr is None else lr
    epochs = config.rfnn.epochs if epochs is None else epochs
    out_dir.mkdir(parents=True, exist_ok=True)
    report = {"samples": int(len(data.samples)), "missions": int(len(set(data.missions.tolist()))),
              "split": {k: int(len(v)) for k, v in parts.items()}, "learning_rate": lr, "max_epochs": epochs,
              "split_seed": SPLIT_SEED, "data": str(data_dir), "networks": {}}
    curves, maes = {}, {}
    for kind in ("rc", "robot"):
        x_all = features(data, kind)
        x = {k: x_all[v] for k, v in parts.items()}
        y = {k: y_all[v] for k, v in parts.items()}
        t = train_one(config, kind, x, y, lr=lr, epochs=epochs, progress=progress, out=out)
        rfnn.save(t.model, out_dir / rfnn.FILE_NAMES[kind], kind)
        pred = rfnn.Estimator(t.model)(x["evaluation"])
        report["networks"][kind] = {"epochs": t.epochs, "best_epoch": t.best_epoch + 1, "wall_s": round(t.wall_s, 1),
                                    "evaluation": figures(y["evaluation"], pred, float(y["train"].mean()))}
        curves[kind] = t.curve
        maes[kind] = per_mission_mae(y["evaluation"], pred, data.missions[parts["evaluation"]])
    normaliser.save(out_dir / rfnn.NORMALISER_FILE)
    reference = look_forward_reference(maes)
    (out_dir / rfnn.LOOK_FORWARD_FILE).write_text(json.dumps(reference, indent=1) + "\n", encoding="utf-8")
    report["look_forward"] = reference
    (out_dir / "training.json").write_text(json.dumps({**report, "curves": curves}, indent=1) + "\n",
                                           encoding="utf-8")
    plot_curves(curves, out_dir / "training-loss.png",
                f"{report['samples']} samples, {report['missions']} missions, lr {lr:g}")
    return report


def training_subsets(missions: np.ndarray, train_rows: np.ndarray, sizes, seed: int = SPLIT_SEED):
    """For each size n, the training rows of whole training missions, taken in a seeded order until at
    least n samples; sizes the training split cannot fill are left out, and all of it always comes last."""
    ids = np.array(sorted(set(missions[train_rows].tolist())))
    order = ids[np.random.default_rng(seed + 1).permutation(len(ids))]
    counts = {m: int(c) for m, c in zip(*np.unique(missions[train_rows], return_counts=True))}
    cumulative = np.cumsum([counts[m] for m in order])
    out = {}
    for n in sorted(set(int(v) for v in sizes)):
        if n >= len(train_rows):
            continue
        chosen = order[:int(np.searchsorted(cumulative, n)) + 1]
        out[n] = train_rows[np.isin(missions[train_rows], chosen)]
    out[len(train_rows)] = train_rows
    return out


def learning_curve(config, data_dir: Path, out_dir: Path, sizes=(5000, 10000, 20000), *, lr: float | None = None,
                   epochs: int | None = None, progress: bool = True, out: TextIO | None = None) -> dict:
    """Evaluation MAE of both networks trained on growing shares of the training split (the validation and
    evaluation splits stay those of ``train``), as ``learning-curve.json`` and ``learning-curve.png``."""
    data, _, y_all, parts = prepare(config, data_dir, out)
    lr = config.rfnn.learning_rate if lr is None else lr
    epochs = config.rfnn.epochs if epochs is None else epochs
    points = []
    for n, rows in training_subsets(data.missions, parts["train"], sizes).items():
        point = {"samples": int(len(rows)), "missions": int(len(set(data.missions[rows].tolist())))}
        for kind in ("rc", "robot"):
            x_all = features(data, kind)
            x = {"train": x_all[rows], "validation": x_all[parts["validation"]]}
            y = {"train": y_all[rows], "validation": y_all[parts["validation"]]}
            t = train_one(config, kind, x, y, lr=lr, epochs=epochs, progress=progress, out=out)
            ev = parts["evaluation"]
            point[kind] = {**figures(y_all[ev], rfnn.Estimator(t.model)(x_all[ev]), float(y["train"].mean())),
                           "epochs": t.epochs, "wall_s": round(t.wall_s, 1)}
        points.append(point)
        print(f"[rfnn] {point['samples']} training samples: evaluation MAE rc {point['rc']['mae']:.4f} "
              f"(mean {point['rc']['mae_mean_baseline']:.4f}), robot {point['robot']['mae']:.4f} "
              f"(mean {point['robot']['mae_mean_baseline']:.4f})", file=out)
    out_dir.mkdir(parents=True, exist_ok=True)
    result = {"data": str(data_dir), "learning_rate": lr, "max_epochs": epochs, "evaluation_samples":
              int(len(parts["evaluation"])), "points": points}
    (out_dir / "learning-curve.json").write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    plot_learning_curve(result, out_dir / "learning-curve.png")
    return result


def plot_learning_curve(result: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    n = [p["samples"] for p in result["points"]]
    for ax, kind in zip(axes, ("rc", "robot")):
        ax.plot(n, [p[kind]["mae"] for p in result["points"]], "o-", label=f"{kind} RFNN")
        ax.plot(n, [p[kind]["mae_mean_baseline"] for p in result["points"]], "s--", color="grey",
                label="predicting the training mean")
        ax.plot(n, [0.7 * p[kind]["mae_mean_baseline"] for p in result["points"]], ":", color="grey",
                label="0.7 x the mean's MAE")
        ax.set_xlabel("training samples")
        ax.set_ylabel("evaluation MAE of rr")
        ax.set_title(f"{kind} RFNN, {result['evaluation_samples']} evaluation samples")
        ax.set_ylim(bottom=0)
        ax.legend()
    fig.suptitle(f"learning curve, lr {result['learning_rate']:g}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def evaluate(config, models_dir: Path, data_dir: Path) -> dict:
    """The shipped networks' figures on the dataset's evaluation split (the split training used)."""
    data = load(data_dir)
    normaliser = Normaliser.load(Path(models_dir) / rfnn.NORMALISER_FILE)
    y_all = targets(data.samples.terms, normaliser, config.d3arc.reward_mu)
    parts = split_by_mission(data.missions, config.rfnn.split)
    result = {"samples": int(len(data.samples))}
    for kind in ("rc", "robot"):
        est = rfnn.Estimator(rfnn.load(Path(models_dir) / rfnn.FILE_NAMES[kind], kind))
        x = features(data, kind)
        ev = parts["evaluation"]
        result[kind] = figures(y_all[ev], est(x[ev]), float(y_all[parts["train"]].mean()))
    return result
