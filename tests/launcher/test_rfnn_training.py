"""Training the two RFNNs on a warm-up dataset: a split by mission, networks that learn a reward that
depends on their inputs, the files the d3arc strategy loads, and ``eval`` finding the same split."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from d3arc.config import load as load_config
from d3arc.decision import rfnn
from d3arc.decision.dataset import Provenance, write_shard
from d3arc.decision.samples import Samples
from launcher.rfnn_training import learning_curve, split_by_mission, train, training_subsets

ROOT = Path(__file__).resolve().parents[2]


def _dataset(folder: Path, missions: int = 40, per_mission: int = 25) -> None:
    g = np.random.default_rng(7)
    for m in range(missions):
        rc = g.normal(size=(per_mission, 13))
        robot = rc[:, :11].copy()
        # Reward terms that the first inputs decide, as a mission's would be decided by its state.
        terms = np.column_stack([0.5 + 0.4 * np.tanh(rc[:, 0]), np.maximum(rc[:, 1], 0.0), 5.0 + 2.0 * rc[:, 2],
                                 g.random(per_mission)])
        write_shard(folder / "shards", f"m{m:03d}", Samples(rc, robot, terms),
                    Provenance(f"m{m:03d}", m, 2, "random", "test", "0"))


def test_the_split_keeps_each_mission_on_one_side():
    missions = np.repeat(np.array([f"m{i}" for i in range(200)]), 5)
    parts = split_by_mission(missions, (0.85, 0.10, 0.05))
    sides = [set(missions[v].tolist()) for v in parts.values()]
    assert sum(len(s) for s in sides) == 200 and not (sides[0] & sides[1] or sides[0] & sides[2] or sides[1] & sides[2])
    assert all(sides) and len(sides[0]) > 150 and len(sides[2]) < 25
    # A mission keeps its side when the dataset grows.
    more = np.concatenate([missions, np.repeat(np.array([f"n{i}" for i in range(40)]), 5)])
    grown = split_by_mission(more, (0.85, 0.10, 0.05))
    for name, rows in parts.items():
        assert set(missions[rows].tolist()) <= set(more[grown[name]].tolist())


def test_both_networks_learn_the_reward_and_eval_agrees(tmp_path):
    data, models = tmp_path / "data", tmp_path / "models"
    _dataset(data)
    config = load_config(None)
    report = train(config, data, models, lr=1e-3, epochs=50, progress=False)
    for kind in ("rc", "robot"):
        e = report["networks"][kind]["evaluation"]
        assert e["mae"] <= 0.7 * e["mae_mean_baseline"], (kind, e)
        assert (models / rfnn.FILE_NAMES[kind]).is_file()
    assert (models / rfnn.NORMALISER_FILE).is_file() and (models / "training-loss.png").stat().st_size > 1000
    assert json.loads((models / "training.json").read_text())["curves"]["rc"]["validation"]
    reference = json.loads((models / rfnn.LOOK_FORWARD_FILE).read_text())
    # MAE^max is a per-mission maximum, so at least the pooled evaluation MAE.
    for kind in ("rc", "robot"):
        assert reference["mae_max"][kind] >= report["networks"][kind]["evaluation"]["mae"] - 1e-12
        assert reference["missions"][kind] == report["split"]["evaluation"] // 25
    run = subprocess.run([sys.executable, "-m", "launcher.cli", "rfnn", "eval", "--json", "--models", str(models),
                          "--data", str(data)], cwd=ROOT, capture_output=True, text=True, env=os.environ, timeout=120)
    assert run.returncode == 0, run.stderr
    got = json.loads(run.stdout)
    assert got["samples"] == 40 * 25
    for kind in ("rc", "robot"):
        assert abs(got[kind]["mae"] - report["networks"][kind]["evaluation"]["mae"]) < 1e-6


def test_training_subsets_take_whole_missions_and_end_with_all():
    missions = np.repeat(np.array([f"m{i:02d}" for i in range(20)]), 10)
    train_rows = np.arange(150)            # the first 15 missions
    subsets = training_subsets(missions, train_rows, [30, 75, 1000])
    assert list(subsets) == [30, 75, 150]
    for n, rows in subsets.items():
        assert len(rows) >= n and len(rows) % 10 == 0 and set(rows) <= set(train_rows)
    assert set(subsets[30]) <= set(subsets[75])    # one seeded order: a larger share holds a smaller one


def test_learning_curve_writes_its_points_and_plot(tmp_path):
    data = tmp_path / "data"
    _dataset(data)
    result = learning_curve(load_config(None), data, tmp_path / "fig", [200, 400], lr=1e-3, epochs=20, progress=False)
    assert [p["samples"] for p in result["points"]][-1] == 34 * 25
    assert [p["samples"] for p in result["points"]][:2] == [200, 400]
    assert (tmp_path / "fig" / "learning-curve.png").stat().st_size > 1000
    assert json.loads((tmp_path / "fig" / "learning-curve.json").read_text())["points"][0]["rc"]["mae"] > 0
