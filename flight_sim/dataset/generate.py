"""Labelled frames from the project's own world and camera, written in the D-Fire layout.

Each frame is a camera pose drawn around a fire site (burning views) or anywhere in the world
(fire-free views, partly from worlds with no fire at all), rendered by ``flight_sim.camera`` at the
CNN's rendering size, then given image-space distractors, occluders and degradations (``augment``).
Its label comes from the world's ground truth, never from the pose that was aimed: a view aimed at a
fire behind a ridge is a negative, and a view that catches a fire it was not aimed at is a positive.

Held out: the test split uses world seeds and fire sites that train and val never use, so its
accuracy says how the detector does on terrain, forest and fire placements it has never seen.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from detectors.dfire import FIRE, SMOKE, Box, write_sample

from ..world.geometry import CameraPose
from ..world.world import World
from . import augment

# Ground truth thresholds. Flames under MIN_FLAME_PX pixels of the camera's flame mask while the
# world's geometry still sees MIN_VISIBLE of the flame body, or a smoke plume with a signal (see
# smoke_box) under MIN_SMOKE_SIGNAL, are too little to call either way: such frames are dropped rather
# than labelled, as a human labeller of D-Fire would skip them. Pixels are at the render resolution.
MIN_VISIBLE = 0.08
MIN_FLAME_PX = 3
MIN_SMOKE_SIGNAL = 60.0


@dataclass(frozen=True)
class SplitPlan:
    name: str
    frames: int
    world_seeds: tuple[int, ...]
    fire_sites: tuple[int, ...]


@dataclass
class DatasetOptions:
    out: Path
    train_frames: int = 3000
    val_frames: int = 300
    test_frames: int = 1000
    seed: int = 0
    positive_share: float = 0.5
    distractor_share: float = 0.5   # frames (of either label) that get fire-coloured distractors
    occluder_share: float = 0.15
    no_fire_world_share: float = 0.25  # runs of frames from a world with no fire at all
    degrade_share: float = 0.6
    # World seeds: the scenario's own world (the one missions fly in) is among the training worlds; the
    # test worlds are seeds no training frame comes from.
    train_world_offsets: tuple[int, ...] = (0, 1, 2)
    test_world_offsets: tuple[int, ...] = (1000, 1001)
    test_sites: tuple[int, ...] = (3, 7, 11, 13)
    progress: bool = True


def plan(config, opts: DatasetOptions) -> list[SplitPlan]:
    n_sites = config.world.fire_sites
    test_sites = tuple(s for s in opts.test_sites if s < n_sites)
    train_sites = tuple(s for s in range(n_sites) if s not in test_sites)
    if not train_sites or not test_sites:
        raise ValueError(f"{n_sites} fire sites cannot be split into training and held-out ones")
    base = config.world.seed
    train_seeds = tuple(base + o for o in opts.train_world_offsets)
    test_seeds = tuple(base + o for o in opts.test_world_offsets)
    if set(train_seeds) & set(test_seeds):
        raise ValueError("train and test world seeds overlap")
    return [SplitPlan("train", opts.train_frames, train_seeds, train_sites),
            SplitPlan("val", opts.val_frames, train_seeds, train_sites),
            SplitPlan("test", opts.test_frames, test_seeds, test_sites)]


def _world(config, world_seed: int, site: int | None, mission_seed: int) -> World:
    c = dataclasses.replace(
        config, world=dataclasses.replace(config.world, seed=world_seed),
        mission=dataclasses.replace(config.mission, fire_site=0 if site is None else site,
                                    fire_enabled=site is not None, seed=mission_seed))
    return World.from_config(c)


def _aimed_pose(world: World, rng, hfov: float, vfov: float) -> CameraPose:
    """A pose from which the fire may be seen: 12..300 m away (log-uniform), 3..120 m above the ground,
    the fire somewhere in the field of view or just outside it."""
    f = world.fire
    lo, hi = world.bounds.lo, world.bounds.hi
    for _ in range(50):
        d = math.exp(rng.uniform(math.log(12.0), math.log(300.0)))
        a = rng.uniform(0, 2 * math.pi)
        x, y = f.x + d * math.cos(a), f.y + d * math.sin(a)
        if not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1]):
            continue
        ground = float(world.terrain_height(x, y))
        z = ground + rng.uniform(3.0, 120.0)
        if z > hi[2] - 1:
            continue
        target_z = f.z + rng.uniform(0.1, 0.9) * f.height
        bearing = math.degrees(math.atan2(f.x - x, f.y - y))  # NED heading towards the fire
        yaw = bearing + rng.uniform(-0.55, 0.55) * hfov
        elev = math.degrees(math.atan2(z - target_z, d))
        tilt = float(np.clip(elev + rng.uniform(-0.45, 0.45) * vfov, 0.0, 90.0))
        return CameraPose(x, y, z, yaw % 360.0, tilt)
    raise RuntimeError("no aimed pose found inside the world box")


def _free_pose(world: World, rng) -> CameraPose:
    """Anywhere in the box, 3..140 m above the ground, any heading and tilt."""
    lo, hi = world.bounds.lo, world.bounds.hi
    x, y = rng.uniform(lo[0] + 2, hi[0] - 2), rng.uniform(lo[1] + 2, hi[1] - 2)
    ground = float(world.terrain_height(x, y))
    z = min(ground + rng.uniform(3.0, 140.0), hi[2] - 1)
    # Tilts near the horizon are the common mission view and the hardest (sky, haze, far ridges).
    tilt = float(rng.choice([rng.uniform(0, 25), rng.uniform(0, 90)]))
    return CameraPose(x, y, max(z, ground + 2), rng.uniform(0, 360), tilt)


def smoke_box(camera, pose: CameraPose, t: float):
    """Pixel box (output resolution) of the smoke the camera actually shows, and its signal.

    Each plume particle is weighed as the renderer draws it: its opacity, its occlusion against the
    background's depth buffer, and its contrast with the background colour behind it (grey smoke on a
    grey-blue sky barely shows). The signal is the sum over particles of area x opacity x contrast, in
    pixels of fully opaque, fully contrasting smoke.
    """
    bg = camera.background(pose)
    sm = camera.world.fire.smoke(t)
    hi, wi = bg.depth.shape
    ss = wi / camera.width
    rel = sm.centres - bg.pose.position
    cam = rel @ bg.pose.basis().T
    z = cam[:, 2]
    front = z > 0.5
    if not front.any():
        return None, 0.0
    zs = np.where(front, z, 1.0)
    fi = camera.f * ss
    u, v = wi / 2 + fi * cam[:, 0] / zs, hi / 2 + fi * cam[:, 1] / zs
    su, sv = fi * sm.sigma_h / zs, fi * sm.sigma_v / zs
    ui, vi = np.clip(u.astype(int), 0, wi - 1), np.clip(v.astype(int), 0, hi - 1)
    on = front & (u >= 0) & (u < wi) & (v >= 0) & (v < hi)
    dist = np.linalg.norm(rel, axis=1)
    occ = np.clip((bg.depth[vi, ui] - dist) / np.maximum(sm.sigma_h, 1.0) + 1.0, 0.0, 1.0)
    contrast = np.abs(sm.rgb - bg.colour[vi, ui]).mean(axis=1)
    weight = np.where(on, sm.strength * occ * contrast, 0.0)
    signal = float(np.sum(np.pi * su * sv * weight) / ss ** 2)
    k = weight > 0.04
    if not k.any():
        return None, signal
    x0, x1 = np.clip((u - su)[k].min(), 0, wi) / ss, np.clip((u + su)[k].max(), 0, wi) / ss
    y0, y1 = np.clip((v - sv)[k].min(), 0, hi) / ss, np.clip((v + sv)[k].max(), 0, hi) / ss
    return (float(x0), float(y0), float(x1), float(y1)), signal


def label(camera, pose: CameraPose, frame):
    """YOLO boxes from ground truth for ``frame`` rendered by ``camera`` at ``pose``, and whether the
    frame is clear enough to label at all.

    Flames: the camera's own flame mask (pixels at least FLAME_PIXEL flame), the truth of what was drawn;
    a flame body the world's geometry calls visible that left no such pixel is too faint to call.
    Smoke: see ``smoke_box``; a plume with a signal between 0 and MIN_SMOKE_SIGNAL is too faint to call.
    """
    world = camera.world
    if world.fire is None:
        return [], True
    w, h = camera.width, camera.height
    boxes: list[Box] = []
    ambiguous = False
    mask = frame.fire_mask
    if mask is not None and mask.sum() >= MIN_FLAME_PX:
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        u0, u1, v0, v1 = cols[0], cols[-1] + 1, rows[0], rows[-1] + 1
        boxes.append(Box(FIRE, (u0 + u1) / 2 / w, (v0 + v1) / 2 / h, (u1 - u0) / w, (v1 - v0) / h))
    else:
        view = world.fire_visibility(pose, w, h, camera.hfov_deg)
        ambiguous = (mask is not None and mask.any()) or view.visible_fraction >= MIN_VISIBLE
    sbox, signal = smoke_box(camera, pose, frame.t)
    if sbox is not None and signal >= MIN_SMOKE_SIGNAL:
        u0, v0, u1, v1 = sbox
        boxes.append(Box(SMOKE, (u0 + u1) / 2 / w, (v0 + v1) / 2 / h, (u1 - u0) / w, (v1 - v0) / h))
    elif signal > MIN_SMOKE_SIGNAL / 8:
        ambiguous = True
    return boxes, bool(boxes) or not ambiguous


def _protect(boxes: list[Box], w: int, h: int):
    fire = [b for b in boxes if b.cls == FIRE] or boxes
    if not fire:
        return None
    b = fire[0]
    return (int((b.cx - b.w / 2) * w), int((b.cy - b.h / 2) * h), int(math.ceil((b.cx + b.w / 2) * w)),
            int(math.ceil((b.cy + b.h / 2) * h)))


CHUNK = 16


class _Worlds:
    """The few most recent worlds, with the camera scenes built on them."""

    def __init__(self, config, keep: int = 6):
        self.config, self.keep, self.cache = config, keep, {}

    def get(self, world_seed: int, site: int | None) -> World:
        key = (world_seed, site)
        if key not in self.cache:
            if len(self.cache) >= self.keep:
                self.cache.pop(next(iter(self.cache)))
            # The mission seed sets the fire's wind; one per (world, site) is variety enough, as the
            # flames and the plume change with t far more than with the wind.
            self.cache[key] = _world(self.config, world_seed, site, world_seed * 31 + (site or 0))
        else:
            self.cache[key] = self.cache.pop(key)
        return self.cache[key]


def generate(config, opts: DatasetOptions) -> dict:
    """Render every split into ``opts.out``; returns (and writes as ``summary.json``) what was made."""
    from ..camera import Camera  # the renderer; imported late so that the plan above is importable alone

    w, h = config.sensing.render_width_px, config.sensing.render_height_px
    hfov = config.sensing.camera_hfov_deg
    vfov = math.degrees(2 * math.atan(math.tan(math.radians(hfov) / 2) * h / w))
    out = Path(opts.out)
    worlds = _Worlds(config)
    summary: dict = {"size": [w, h], "hfov_deg": hfov, "seed": opts.seed, "splits": {}}
    for si, sp in enumerate(plan(config, opts)):
        rng = np.random.default_rng([opts.seed, si, 7919])
        counts = {"frames": 0, "positives": 0, "ambiguous": 0, "over_quota": 0, "fire_boxes": 0, "smoke_boxes": 0,
                  "distractors": 0, "occluders": 0, "no_fire_world": 0}
        bar = _bar(sp.frames, opts.progress, f"render {sp.name}")
        n_pos_wanted = int(round(opts.positive_share * sp.frames))
        n_pos = n_neg = 0
        while n_pos + n_neg < sp.frames:
            # Frames come in runs of CHUNK from one world: building a world's camera scene costs far more
            # than rendering a frame from it.
            world_seed = int(rng.choice(sp.world_seeds))
            site = None if rng.random() < opts.no_fire_world_share else int(rng.choice(sp.fire_sites))
            world = worlds.get(world_seed, site)
            camera = Camera(world, w, h, hfov)
            for _ in range(CHUNK):
                if n_pos + n_neg >= sp.frames:
                    break
                want_pos = world.fire is not None and n_pos < n_pos_wanted and rng.random() < 0.75
                t = float(rng.uniform(0, 180))
                pose = _aimed_pose(world, rng, hfov, vfov) if want_pos else _free_pose(world, rng)
                rendered = camera.render(pose, t, seed=int(rng.integers(1 << 30)))
                boxes, clear = label(camera, pose, rendered)
                positive = bool(boxes)
                full = n_pos >= n_pos_wanted if positive else n_neg >= sp.frames - n_pos_wanted
                if not clear or full:
                    counts["ambiguous" if not clear else "over_quota"] += 1
                    continue
                frame = cv2.cvtColor(rendered.image, cv2.COLOR_RGB2BGR)  # the camera renders RGB
                protect = _protect(boxes, w, h)
                if rng.random() < opts.distractor_share:
                    frame = augment.distract(frame, rng, protect)
                    counts["distractors"] += 1
                if rng.random() < opts.occluder_share:
                    frame = augment.branches(frame, rng, protect)
                    counts["occluders"] += 1
                if rng.random() < opts.degrade_share:
                    frame = augment.degrade(frame, rng)
                tag = f"s{world.fire.site}" if world.fire else "nofire"
                write_sample(out, sp.name, f"{sp.name}_{counts['frames']:05d}_w{world_seed}_{tag}", frame, boxes)
                counts["frames"] += 1
                counts["positives"] += int(positive)
                counts["fire_boxes"] += sum(b.cls == FIRE for b in boxes)
                counts["smoke_boxes"] += sum(b.cls == SMOKE for b in boxes)
                counts["no_fire_world"] += int(world.fire is None)
                n_pos += int(positive)
                n_neg += int(not positive)
                if bar is not None:
                    bar.update(1)
        if bar is not None:
            bar.close()
        summary["splits"][sp.name] = {**counts, "world_seeds": list(sp.world_seeds),
                                      "fire_sites": list(sp.fire_sites)}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def _bar(total: int, enabled: bool, desc: str):
    if not enabled:
        return None
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="frame", dynamic_ncols=True)
