"""The camera: ground truth agrees with the pixels, determinism, windows, degradations, errors."""

import math

import numpy as np
import pytest

from flight_sim.camera import Camera, CameraPose, Degradation
from flight_sim.world import Tree, World


def fire_pixels(img: np.ndarray) -> np.ndarray:
    """Flame-coloured pixels: bright, red over green over blue (no terrain, tree or sky colour is)."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return (r > 180) & (g > 60) & (b < 130) & (r > g + 25) & (g > b + 10)


def looking_at(x, y, z, tx, ty, tz):
    yaw = math.degrees(math.atan2(tx - x, ty - y))
    tilt = math.degrees(math.atan2(z - tz, math.hypot(tx - x, ty - y)))
    return CameraPose(x, y, z, yaw, max(0.0, tilt))


@pytest.fixture(scope="module")
def open_world():
    return World.flat(size=(200, 200, 100), fire_at=(100, 130))


def test_fire_in_view_shows_where_the_projection_says(open_world):
    cam = Camera(open_world, 320, 180, 90)
    pose = looking_at(100, 60, 20, 100, 130, 10)
    frame = cam.render(pose, 1.0)
    hot = fire_pixels(frame.image)
    assert frame.fire_in_view and not frame.fire_occluded
    assert hot.sum() > 100 and frame.fire_share > 0.005
    gt = open_world.fire_visibility(pose, 320, 180, 90)
    u0, v0, u1, v1 = gt.bbox
    ys, xs = np.nonzero(hot)
    # Flames sit inside the projected flame body (a few pixels of flicker, lean and jitter allowed).
    assert np.mean((xs >= u0 - 6) & (xs <= u1 + 6) & (ys >= v0 - 12) & (ys <= v1 + 6)) > 0.97
    assert u0 - 6 <= xs.mean() <= u1 + 6
    # The ground-truth mask covers the hot pixels.
    assert (frame.fire_mask & hot).sum() >= 0.8 * hot.sum()


def test_fire_out_of_view_and_no_fire_world(open_world):
    cam = Camera(open_world, 160, 90, 90)
    away = looking_at(100, 60, 20, 100, 0, 10)
    frame = cam.render(away, 1.0)
    assert not frame.fire_in_view and frame.fire_share == 0 and fire_pixels(frame.image).sum() == 0
    quiet = World.flat(size=(200, 200, 100))
    frame = Camera(quiet, 160, 90, 90).render(looking_at(100, 60, 20, 100, 130, 10), 1.0)
    assert quiet.fire is None and frame.fire_share == 0 and fire_pixels(frame.image).sum() == 0


def test_fire_behind_a_ridge_shows_no_flames():
    h = np.zeros((201, 201), np.float32)
    h[95:100, :] = 45.0  # a ridge along x at y = 95..99
    world = World.flat(size=(200, 200, 100), heights=h, fire_at=(100, 130))
    pose = looking_at(100, 40, 20, 100, 130, 8)
    frame = Camera(world, 320, 180, 90).render(pose, 1.0)
    assert frame.fire_in_view and frame.fire_occluded
    assert frame.fire_share == 0 and fire_pixels(frame.image).sum() == 0
    assert not world.line_of_sight(pose.position, world.fire.position + [0, 0, 10])


def test_trees_occlude_the_fire():
    trees = [Tree(x, 90, 0, height=26, crown_base=3, crown_radius=3.2) for x in np.arange(60, 141, 2.2)]
    forest = World.flat(size=(200, 200, 100), fire_at=(100, 130), trees=trees)
    pose = looking_at(100, 60, 12, 100, 130, 8)
    hidden = Camera(forest, 320, 180, 90).render(pose, 1.0)
    seen = Camera(World.flat(size=(200, 200, 100), fire_at=(100, 130)), 320, 180, 90).render(pose, 1.0)
    assert fire_pixels(seen.image).sum() > 100
    assert fire_pixels(hidden.image).sum() < 0.05 * fire_pixels(seen.image).sum()
    assert hidden.fire_share < 0.1 * seen.fire_share and hidden.fire_occluded
    assert not forest.line_of_sight(pose.position, forest.fire.position + [0, 0, 8])


def test_same_seed_same_frame_and_frames_change(open_world):
    pose = looking_at(100, 60, 20, 100, 130, 10)
    a = Camera(open_world, 160, 90, 90, seed=3).render(pose, 2.0)
    b = Camera(open_world, 160, 90, 90, seed=3).render(pose, 2.0)
    assert np.array_equal(a.image, b.image) and a.fire_share == b.fire_share
    c = Camera(open_world, 160, 90, 90, seed=4).render(pose, 2.0)
    assert not np.array_equal(a.image, c.image)
    d = Camera(open_world, 160, 90, 90, seed=3).render(pose, 2.0 + 1 / 11)
    # Consecutive frames differ in the flames (flicker) as well as the noise.
    diff = np.abs(a.image.astype(int) - d.image.astype(int)).sum(axis=2)
    assert diff[a.fire_mask | d.fire_mask].mean() > 2 * diff[~(a.fire_mask | d.fire_mask)].mean()


def test_window_of_frames(open_world):
    cam = Camera(open_world, 160, 90, 90, fps=11)
    pose = looking_at(100, 60, 20, 100, 130, 10)
    frames = cam.render_window(pose, 5.0)
    assert len(frames) == 33
    assert [f.index for f in frames] == list(range(33))
    assert np.allclose([f.t for f in frames], 5.0 + np.arange(33) / 11)
    for f in frames:
        assert f.image.shape == (90, 160, 3) and f.image.dtype == np.uint8
        assert f.gimbal_tilt_deg == pytest.approx(pose.tilt_deg) and f.yaw_deg == pytest.approx(pose.yaw_deg)
        assert abs((f.pose.yaw_deg - pose.yaw_deg + 180) % 360 - 180) < 1.0
        assert abs(f.pose.tilt_deg - pose.tilt_deg) < 1.0
        assert f.fire_share > 0 and f.fire_in_view
    assert len({f.image.tobytes() for f in frames}) == 33


def test_degraded_cameras(open_world):
    pose = looking_at(100, 60, 20, 100, 130, 10)
    clear = Camera(open_world, 320, 180, 90, seed=1).render(pose, 1.0).image.astype(float)
    quiet = Degradation(noise=0.0)
    sharp = Camera(open_world, 320, 180, 90, seed=1, degradation=quiet).render(pose, 1.0)
    blur = Camera(open_world, 320, 180, 90, seed=1, degradation=Degradation(blur_px=12, noise=0.0)).render(pose, 1.0)
    bright = Camera(open_world, 320, 180, 90, seed=1, degradation=Degradation(exposure_ev=2)).render(pose, 1.0)
    glare = Camera(open_world, 320, 180, 90, seed=1, degradation=Degradation(glare=0.7)).render(pose, 1.0)

    def sharpness(img):
        g = np.asarray(img, float).mean(axis=2)
        return np.abs(np.diff(g, axis=1)).mean()
    assert sharpness(blur.image) < 0.6 * sharpness(sharp.image)
    assert bright.image.mean() > 1.5 * clear.mean()
    # Veiling glare lifts the blacks and flattens the contrast.
    assert np.percentile(glare.image, 5) > np.percentile(clear, 5) + 40
    assert sharpness(glare.image) / glare.image.mean() < 0.8 * sharpness(clear) / clear.mean()
    kinds = {tuple(sorted(k for k, v in vars(Degradation.draw(s)).items() if v not in (0.0, 1.0)))
             for s in range(12)}
    assert len(kinds) == 3


def test_bad_pose_errors_state_the_valid_range(open_world):
    cam = Camera(open_world, 160, 90, 90)
    with pytest.raises(ValueError, match=r"valid tilt is 0\.\.90 deg"):
        cam.render(CameraPose(50, 50, 20, 0, 95), 0.0)
    with pytest.raises(ValueError, match=r"valid x is 0\.\.200 m"):
        cam.render(CameraPose(250, 50, 20, 0, 30), 0.0)
    with pytest.raises(ValueError, match=r"valid z there is"):
        cam.render(CameraPose(50, 50, 0.1, 0, 30), 0.0)
    with pytest.raises(ValueError, match=r"valid is 16\.\.8192"):
        Camera(open_world, 8, 90)


def test_the_scenario_views_the_issue_asks_for():
    """In the default world, at the CNN's 160 x 90: the fire is plain from 50 m, small but visible from
    250 m on a clear line of sight, and gone behind a ridge (the docs/img pictures, smaller)."""
    from d3arc.config import load

    def view(site, distance, altitude, bearing):
        world = World.from_config(load(overrides=[f"mission.fire_site={site}"]))
        f = world.fire
        x = f.x - distance * math.sin(math.radians(bearing))
        y = f.y - distance * math.cos(math.radians(bearing))
        z = world.terrain_height(x, y) + altitude
        pose = looking_at(x, y, z, f.x, f.y, f.z + 0.4 * f.flame_height)
        return Camera(world, 160, 90, 90).render(pose, 4.0)

    near, far, ridge = view(0, 50, 30, 15), view(2, 250, 45, 285), view(12, 160, 40, 50)
    assert near.fire_share > 0.01 and fire_pixels(near.image).sum() > 50
    assert 0 < far.fire_share < 0.01 and not far.fire_occluded and fire_pixels(far.image).sum() >= 3
    assert ridge.fire_in_view and ridge.fire_occluded and ridge.fire_share == 0
    assert fire_pixels(ridge.image).sum() == 0
