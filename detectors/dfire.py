"""The D-Fire dataset layout, read and written: one format for the real dataset and for generated frames.

D-Fire (github.com/gaiasd/DFireDataset) ships ``train/`` and ``test/``, each with ``images/`` (JPEG) and
``labels/`` (one YOLO text file per image: ``class cx cy w h`` per box, normalised to 0..1, class 0 =
smoke, 1 = fire; an empty or missing file = no fire, no smoke). A frame is positive when it has at
least one box of either class. A root with ``images/`` and ``labels/`` directly, and no split folders,
is read as one split.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import cv2
import numpy as np

SMOKE, FIRE = 0, 1
CLASS_NAMES = {SMOKE: "smoke", FIRE: "fire"}
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")


@dataclass(frozen=True)
class Box:
    """One YOLO box: class id and centre/size normalised to the image (0..1)."""
    cls: int
    cx: float
    cy: float
    w: float
    h: float

    def line(self) -> str:
        return f"{self.cls} {self.cx:.6f} {self.cy:.6f} {self.w:.6f} {self.h:.6f}"


@dataclass(frozen=True)
class Sample:
    image: Path
    boxes: tuple[Box, ...]

    @property
    def positive(self) -> bool:
        return len(self.boxes) > 0


def parse_label(path: Path) -> tuple[Box, ...]:
    """Boxes of one label file; a missing file means a negative frame, as D-Fire's empty ones do."""
    if not path.is_file():
        return ()
    boxes = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 5:
            raise ValueError(f"{path}:{n}: expected 'class cx cy w h', got {line!r}")
        cls = int(float(parts[0]))
        if cls not in CLASS_NAMES:
            raise ValueError(f"{path}:{n}: class {cls} is neither smoke (0) nor fire (1)")
        boxes.append(Box(cls, *map(float, parts[1:])))
    return tuple(boxes)


def split_dir(root: str | Path, split: str | None) -> Path:
    """The folder holding ``images/`` and ``labels/`` for ``split`` (None: the root itself)."""
    root = Path(root)
    d = root / split if split else root
    if not (d / "images").is_dir():
        have = sorted(p.name for p in root.iterdir() if (p / "images").is_dir()) if root.is_dir() else []
        hint = f" (splits here: {', '.join(have)})" if have else ""
        raise FileNotFoundError(f"no images/ folder in {d}{hint}")
    return d


def list_samples(root: str | Path, split: str | None = None) -> list[Sample]:
    """Every image of a split with its boxes, sorted by file name so that the order is reproducible."""
    d = split_dir(root, split)
    images = sorted(p for p in (d / "images").iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    return [Sample(p, parse_label(d / "labels" / f"{p.stem}.txt")) for p in images]


def load_images(samples: Sequence[Sample], width: int, height: int,
                progress: Iterable | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Images resized to width x height as (N, H, W, 3) uint8 BGR, and labels (N,) of 0/1."""
    x = np.empty((len(samples), height, width, 3), dtype=np.uint8)
    y = np.empty(len(samples), dtype=np.int64)
    it = progress if progress is not None else samples
    for i, s in enumerate(it):
        img = cv2.imread(str(s.image), cv2.IMREAD_COLOR)
        if img is None:
            raise ValueError(f"{s.image}: not a readable image")
        if img.shape[:2] != (height, width):
            img = cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)
        x[i], y[i] = img, int(s.positive)
    return x, y


def write_sample(root: str | Path, split: str | None, name: str, image: np.ndarray,
                 boxes: Sequence[Box], quality: int = 92) -> Path:
    """Write one frame and its label file in the D-Fire layout; returns the image path."""
    d = Path(root) / split if split else Path(root)
    (d / "images").mkdir(parents=True, exist_ok=True)
    (d / "labels").mkdir(parents=True, exist_ok=True)
    path = d / "images" / f"{name}.jpg"
    if not cv2.imwrite(str(path), image, [cv2.IMWRITE_JPEG_QUALITY, quality]):
        raise OSError(f"could not write {path}")
    (d / "labels" / f"{name}.txt").write_text("".join(b.line() + "\n" for b in boxes))
    return path
