"""The committed weights: they load offline, the two models agree where the answer is plain, and
``d3arc detector eval --json`` prints the documented line."""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import detectors

DATA = Path(__file__).parent / "data"
FIELDS = {"accuracy", "precision", "recall", "auc", "ms_per_frame", "ms_per_window", "gflops", "params"}


def test_shipped_weights_load_and_are_small():
    total = sum(detectors.weights_path(k).stat().st_size for k in detectors.KINDS)
    assert total <= 20 * 2 ** 20
    full, quant = detectors.load("full"), detectors.load("quantized")
    assert (full.spec.input_width, full.spec.input_height) == (160, 90)
    assert full.params == quant.params and full.flops_per_frame == quant.flops_per_frame > 0


def test_quantized_agrees_with_full_on_plain_frames():
    # Held-out generated frames (other worlds and fire sites than training), kept small in the repo:
    # clear fires and clear fire-free views.
    paths = sorted(DATA.glob("*.png"))
    assert len(paths) >= 6
    frames = [cv2.imread(str(p)) for p in paths]
    truth = np.array([p.name.startswith("fire") for p in paths])
    pf, pq = detectors.load("full").predict(frames), detectors.load("quantized").predict(frames)
    assert ((pf >= 0.5) == truth).all() and ((pq >= 0.5) == truth).all()
    assert np.abs(pf - pq).max() < 0.25


def test_eval_json_prints_one_line_with_both_models(tiny_dfire, tmp_path):
    roc, grid = tmp_path / "roc.png", tmp_path / "grid.png"
    run = subprocess.run([sys.executable, "-m", "launcher.cli", "detector", "eval", "--data", str(tiny_dfire),
                          "--json", "--repeats", "1", "--roc", str(roc), "--grid", str(grid)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.strip().splitlines()
    assert len(lines) == 1
    out = json.loads(lines[0])
    assert set(out) == {"full", "quantized"}
    for r in out.values():
        assert FIELDS <= set(r)
        assert all(isinstance(r[f], (int, float)) for f in FIELDS)
        assert 0 <= r["accuracy"] <= 1 and r["ms_per_window"] > 0 and r["params"] > 0
    assert cv2.imread(str(roc)) is not None and cv2.imread(str(grid)) is not None


@pytest.mark.parametrize("kind", detectors.KINDS)
def test_a_window_of_camera_sized_frames(kind):
    det = detectors.load(kind)
    window = np.random.default_rng(1).integers(0, 256, (33, 90, 160, 3), dtype=np.uint8)
    p = det.predict(window)
    assert p.shape == (33,) and 0 <= detectors.stable_confidence_score(p) <= 1
