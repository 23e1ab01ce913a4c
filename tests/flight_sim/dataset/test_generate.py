"""The dataset generator: D-Fire layout, labels from ground truth, held-out worlds and sites."""

import json

import numpy as np
import pytest

from d3arc.config import Config
from detectors import dfire

pytest.importorskip("flight_sim.camera")

from flight_sim.camera import Camera  # noqa: E402
from flight_sim.dataset import DatasetOptions, generate, label, plan  # noqa: E402
from flight_sim.dataset import augment  # noqa: E402
from flight_sim.world.geometry import CameraPose  # noqa: E402
from flight_sim.world.world import World  # noqa: E402


def test_held_out_split_shares_no_world_or_site_with_training():
    splits = {p.name: p for p in plan(Config(), DatasetOptions(out="unused"))}
    train, val, test = splits["train"], splits["val"], splits["test"]
    assert Config().world.seed in train.world_seeds  # the world missions fly in is a training world
    assert not set(test.world_seeds) & set(train.world_seeds + val.world_seeds)
    assert not set(test.fire_sites) & set(train.fire_sites + val.fire_sites)
    assert sorted(test.fire_sites + train.fire_sites) == list(range(Config().world.fire_sites))


def test_labels_come_from_what_the_camera_sees():
    world = World.flat(size=(200.0, 200.0, 80.0), fire_at=(100.0, 100.0))
    cam = Camera(world, 160, 90, 90.0)
    facing = CameraPose(100.0, 40.0, 15.0, yaw_deg=0.0, tilt_deg=5.0)  # 60 m south, looking north
    away = CameraPose(100.0, 40.0, 15.0, yaw_deg=180.0, tilt_deg=5.0)
    boxes, clear = label(cam, facing, cam.render(facing, 5.0, seed=1))
    assert clear and {b.cls for b in boxes} == {dfire.FIRE, dfire.SMOKE}
    fire = next(b for b in boxes if b.cls == dfire.FIRE)
    assert abs(fire.cx - 0.5) < 0.1 and 0 < fire.w < 0.5  # straight ahead, a fraction of the view
    assert label(cam, away, cam.render(away, 5.0, seed=1)) == ([], True)


def test_augmentations_keep_shape_and_spare_the_fire():
    rng = np.random.default_rng(0)
    img = np.full((90, 160, 3), 60, np.uint8)
    box = (70, 40, 90, 60)
    img[40:60, 70:90] = (40, 180, 255)
    for fn in augment.DISTRACTORS + (augment.branches,):
        for _ in range(5):
            out = fn(img, rng, box)
            assert out.shape == img.shape and out.dtype == np.uint8
            assert (out[40:60, 70:90] == img[40:60, 70:90]).all(axis=2).mean() > 0.3 or fn in (
                augment.sun_glare, augment.sunset_sky, augment.low_cloud)  # whole-frame tints
    assert augment.degrade(img, rng).shape == img.shape


def test_generator_writes_a_loadable_d_fire_set(tmp_path):
    opts = DatasetOptions(out=tmp_path, train_frames=6, val_frames=2, test_frames=4, seed=3, progress=False)
    summary = generate(Config(), opts)
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    for split, n in (("train", 6), ("val", 2), ("test", 4)):
        samples = dfire.list_samples(tmp_path, split)
        assert len(samples) == n == summary["splits"][split]["frames"]
        assert sum(s.positive for s in samples) == summary["splits"][split]["positives"] == n // 2
        x, y = dfire.load_images(samples, 160, 90)
        assert x.shape == (n, 90, 160, 3)
        for s in samples:
            for b in s.boxes:
                assert 0 <= b.cx <= 1 and 0 <= b.cy <= 1 and 0 < b.w <= 1 and 0 < b.h <= 1
    test_worlds = {int(s.image.stem.split("_w")[1].split("_")[0]) for s in dfire.list_samples(tmp_path, "test")}
    assert test_worlds <= set(summary["splits"]["test"]["world_seeds"])
