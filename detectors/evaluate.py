"""Measuring both detectors on a held-out D-Fire-layout split: quality, latency, complexity, pictures."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import torch

from . import dfire
from .detector import KINDS, Detector, load

WINDOW = 33  # frames per sensing window: 11 FPS x 3 s


def roc_curve(scores: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """False- and true-positive rates at every distinct threshold, from (0, 0) to (1, 1)."""
    scores, labels = np.asarray(scores, float), np.asarray(labels).astype(bool)
    order = np.argsort(-scores, kind="mergesort")
    s, l = scores[order], labels[order]
    # One point per distinct score: tied frames move the curve together (a diagonal step).
    last_of_run = np.r_[np.flatnonzero(np.diff(s)), len(s) - 1]
    tp, fp = np.cumsum(l)[last_of_run], np.cumsum(~l)[last_of_run]
    p, n = max(l.sum(), 1), max((~l).sum(), 1)
    return np.r_[0.0, fp / n], np.r_[0.0, tp / p]


def auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve (trapezoids, so ties count half); NaN with one class only."""
    labels = np.asarray(labels).astype(bool)
    if labels.all() or not labels.any():
        return float("nan")
    fpr, tpr = roc_curve(scores, labels)
    return float(np.sum(np.diff(fpr) * (tpr[1:] + tpr[:-1]) / 2))


def quality(scores: np.ndarray, labels: np.ndarray, threshold: float = 0.5) -> dict:
    labels = np.asarray(labels).astype(bool)
    pred = np.asarray(scores) >= threshold
    tp, fp = int((pred & labels).sum()), int((pred & ~labels).sum())
    fn, tn = int((~pred & labels).sum()), int((~pred & ~labels).sum())
    return {"accuracy": (tp + tn) / max(len(labels), 1),
            "precision": tp / (tp + fp) if tp + fp else 0.0,
            "recall": tp / (tp + fn) if tp + fn else 0.0,
            "auc": auc(scores, labels), "tp": tp, "fp": fp, "tn": tn, "fn": fn}


def time_predict(det: Detector, frames, repeats: int) -> list[float]:
    """Wall milliseconds of each of ``repeats`` predict() calls on ``frames``, after 3 warm-up calls."""
    for _ in range(3):
        det.predict(frames)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        det.predict(frames)
        ts.append(1e3 * (time.perf_counter() - t0))
    return ts


def latency_ms(det: Detector, frames: np.ndarray, repeats: int = 15) -> tuple[float, float]:
    """Median wall time of predict() on one core: one frame, and one 33-frame window.

    One thread because the paper's time model charges a robot's CPU, not this machine's cores, and
    because one core is what is comparable across machines; the frames are real held-out ones at the
    camera's rendering size, so preprocessing is counted as the agent would pay it.
    """
    window = [frames[i % len(frames)] for i in range(WINDOW)]
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return tuple(float(np.median(time_predict(det, batch, repeats))) for batch in ([window[0]], window))
    finally:
        torch.set_num_threads(before)


def evaluate(data: str | Path, split: str | None = "test", weights_dir: str | Path | None = None,
             roc_png: str | Path | None = None, grid_png: str | Path | None = None,
             repeats: int = 15, progress: bool = False) -> dict:
    """Both detectors on one split: {"full": {...}, "quantized": {...}} with quality, latency and size."""
    samples = dfire.list_samples(data, split if split and (Path(data) / split / "images").is_dir() else None)
    if not samples:
        raise ValueError(f"no images in {data} ({split})")
    dets = {k: load(k, weights_dir) for k in KINDS}
    spec = dets["full"].spec
    x, y = dfire.load_images(samples, spec.input_width, spec.input_height)
    results, scores = {}, {}
    for kind, det in dets.items():
        s = np.concatenate([det.predict(x[i:i + WINDOW]) for i in range(0, len(x), WINDOW)])
        ms_frame, ms_window = latency_ms(det, x, repeats)
        q = quality(s, y)
        results[kind] = {"accuracy": q["accuracy"], "precision": q["precision"], "recall": q["recall"],
                         "auc": q["auc"], "ms_per_frame": ms_frame, "ms_per_window": ms_window,
                         "gflops": det.gflops, "params": det.params, "frames": int(len(y)),
                         "positives": int(y.sum()), "confusion": {k: q[k] for k in ("tp", "fp", "tn", "fn")}}
        scores[kind] = s
    if roc_png:
        draw_roc({k: roc_curve(scores[k], y) for k in KINDS},
                 {k: results[k]["auc"] for k in KINDS}, roc_png)
    if grid_png:
        draw_grid(x, y, scores, grid_png)
    return results


_COLOURS = {"full": (200, 90, 20), "quantized": (30, 120, 230)}  # BGR


def draw_roc(curves: dict, aucs: dict, path: str | Path, size: int = 480) -> None:
    """A ROC plot drawn with OpenCV (no plotting library is a dependency)."""
    m = 50
    img = np.full((size, size, 3), 255, np.uint8)
    x0, y0, span = m, size - m, size - 2 * m

    def pt(fx, fy):
        return int(round(x0 + fx * span)), int(round(y0 - fy * span))

    for g in np.linspace(0, 1, 6):
        cv2.line(img, pt(g, 0), pt(g, 1), (230, 230, 230), 1)
        cv2.line(img, pt(0, g), pt(1, g), (230, 230, 230), 1)
        cv2.putText(img, f"{g:.1f}", (pt(g, 0)[0] - 10, y0 + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
        cv2.putText(img, f"{g:.1f}", (x0 - 32, pt(0, g)[1] + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
    cv2.rectangle(img, pt(0, 1), pt(1, 0), (0, 0, 0), 1)
    cv2.line(img, pt(0, 0), pt(1, 1), (160, 160, 160), 1, cv2.LINE_AA)
    for i, (kind, (fpr, tpr)) in enumerate(curves.items()):
        poly = np.array([pt(a, b) for a, b in zip(fpr, tpr)], np.int32)
        cv2.polylines(img, [poly], False, _COLOURS[kind], 2, cv2.LINE_AA)
        cv2.putText(img, f"{kind}: AUC {aucs[kind]:.4f}", (x0 + span // 3, y0 - 20 - 18 * i),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.5, _COLOURS[kind], 1, cv2.LINE_AA)
    cv2.putText(img, "ROC, held-out split", (x0, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "false-positive rate", (size // 2 - 70, size - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "TPR", (6, size // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    _write(path, img)


def draw_grid(x: np.ndarray, y: np.ndarray, scores: dict, path: str | Path, cols: int = 5,
              rows: int = 4, scale: int = 2) -> None:
    """Example frames with ground truth and both scores: the most confident hits and the worst misses
    of the Full model side by side, so that the picture shows its failures as well as its successes."""
    s = scores["full"]
    pos, neg = np.flatnonzero(y == 1), np.flatnonzero(y == 0)
    per = cols * rows // 4
    pick = np.r_[pos[np.argsort(-s[pos])][:per], pos[np.argsort(s[pos])][:per],
                 neg[np.argsort(s[neg])][:per], neg[np.argsort(-s[neg])][:per]].astype(int)
    h, w = x.shape[1] * scale, x.shape[2] * scale
    bar = 34
    grid = np.full((rows * (h + bar) + 20, cols * w, 3), 255, np.uint8)
    for k, i in enumerate(pick[:cols * rows]):
        r, c = divmod(k, cols)
        tile = cv2.resize(x[i], (w, h), interpolation=cv2.INTER_NEAREST)
        top = r * (h + bar)
        grid[top:top + h, c * w:(c + 1) * w] = tile
        ok = (s[i] >= 0.5) == bool(y[i])
        colour = (0, 140, 0) if ok else (0, 0, 220)
        cv2.rectangle(grid, (c * w, top), ((c + 1) * w - 1, top + h - 1), colour, 2)
        truth = "fire" if y[i] else "no fire"
        cv2.putText(grid, f"{truth}  F {s[i]:.2f}  Q {scores['quantized'][i]:.2f}", (c * w + 4, top + h + 14),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.42, colour, 1, cv2.LINE_AA)
    cv2.putText(grid, "rows: surest fires | hardest fires | surest clear | hardest clear (F full, Q quantized; red = wrong)",
                (4, rows * (h + bar) + 12), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (60, 60, 60), 1, cv2.LINE_AA)
    _write(path, grid)


def _write(path: str | Path, img: np.ndarray) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")
