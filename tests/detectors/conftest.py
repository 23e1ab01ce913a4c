"""A tiny D-Fire-layout set the tests write themselves: nothing is downloaded, nothing is committed."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from detectors.dfire import FIRE, SMOKE, Box, write_sample


def forest(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """A green-brown textured BGR frame with a pale sky band: a stand-in for a rendered fire-free view."""
    img = np.empty((h, w, 3), np.uint8)
    img[:] = (40, 90, 50)
    img = (img + rng.normal(0, 18, (h, w, 3))).clip(0, 255).astype(np.uint8)
    img[: h // 4] = (225, 200, 170)
    return img


def with_fire(img: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, Box]:
    h, w = img.shape[:2]
    cx, cy = rng.uniform(0.3, 0.7) * w, rng.uniform(0.5, 0.8) * h
    ax, ay = w * 0.12, h * 0.18
    out = img.copy()
    cv2.ellipse(out, (int(cx), int(cy)), (int(ax), int(ay)), 0, 0, 360, (0, 110, 255), -1)
    cv2.ellipse(out, (int(cx), int(cy)), (int(ax / 2), int(ay / 2)), 0, 0, 360, (60, 230, 255), -1)
    return out, Box(FIRE, cx / w, cy / h, 2 * ax / w, 2 * ay / h)


def write_tiny_dfire(root: Path, per_split: dict[str, int], size=(120, 80), seed=0) -> Path:
    """Half positives, half negatives per split; the first negative has no label file at all and the
    first positive is smoke only, the two corner cases of D-Fire's labels."""
    rng = np.random.default_rng(seed)
    w, h = size
    for split, n in per_split.items():
        for i in range(n):
            img = forest(rng, h, w)
            boxes = []
            if i % 2:
                img, box = with_fire(img, rng)
                boxes = [Box(SMOKE, 0.5, 0.2, 0.4, 0.3)] if i == 1 else [box, Box(SMOKE, 0.5, 0.2, 0.4, 0.3)]
            path = write_sample(root, split, f"{split}_{i:04d}", img, boxes)
            if i == 0:
                (path.parent.parent / "labels" / f"{path.stem}.txt").unlink()
    return root


@pytest.fixture(scope="session")
def tiny_dfire(tmp_path_factory) -> Path:
    return write_tiny_dfire(tmp_path_factory.mktemp("dfire"), {"train": 24, "test": 12})
