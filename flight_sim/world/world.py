"""The world: terrain, forest, base-station and fire sites, the fire, and the ground-truth queries.

One seeded definition shared by the physics (ground contact), the LiDAR, the camera and the mission's
ground truth. Coordinates are the ENU world frame of flight_sim/README.md.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ..sensors.lidar import SCAN_BINS, SCAN_STEP_DEG, scan_beams
from .fire import Fire
from .forest import Forest, Tree, generate_forest
from .geometry import CameraPose, project
from .sites import place_base_stations, place_fire_sites
from .terrain import MARCH_STEPS_MAX, Terrain

SCENERY_MARGIN = 260.0  # m of land generated around the world box, only ever seen by cameras
CLEARING_RADIUS_M = 14.0   # no trees this near a base-station site
# Smallest terrain ray-march steps for ranges and lines of sight (0.2 % of the distance, at least 3 cm).
RAY_STEPS = {"rel_step": 0.002, "abs_step": 0.03}


@dataclass(frozen=True)
class Bounds:
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def contains(self, p) -> bool:
        return all(lo <= v <= hi for v, lo, hi in zip(p, self.lo, self.hi))

    def check(self, p, what: str = "position") -> None:
        """Raise ValueError naming the axis and the valid range when ``p`` lies outside the box."""
        for axis, v, lo, hi in zip("xyz", p, self.lo, self.hi):
            if not (lo <= v <= hi) or not math.isfinite(v):
                raise ValueError(f"{what} {axis} = {v:g} m is outside the world: valid {axis} is "
                                 f"{lo:g}..{hi:g} m (world box x 0..{self.hi[0]:g}, y 0..{self.hi[1]:g}, "
                                 f"z 0..{self.hi[2]:g} m)")


@dataclass(frozen=True)
class FireView:
    """Ground truth of the fire for one camera pose.

    ``in_view``: part of the flame body projects into the image in front of the camera.
    ``visible_fraction``: share of the flame body's sample points that are in the image and in clear
    line of sight (terrain and trees). ``occluded``: in view, but under half of the in-view part is
    visible. ``pixel_share``: estimated share of the image's pixels the visible flames cover.
    ``bbox``: (u0, v0, u1, v1) of the projected flame body clipped to the image, or None.
    """
    in_view: bool
    visible_fraction: float
    occluded: bool
    pixel_share: float
    bbox: tuple[float, float, float, float] | None
    distance: float

    @property
    def visible(self) -> bool:
        return self.in_view and self.visible_fraction > 0



def _pick_site(key: str, index: int, count: int, seed: int, stream: int) -> int:
    """The scenario's site index, or one drawn from the mission seed (its own stream) when it is -1."""
    if index < 0:
        index = int(np.random.default_rng([seed, stream]).integers(count))
    if index >= count:
        raise ValueError(f"{key} = {index} is out of range: valid sites are 0..{count - 1} (or -1 to draw one)")
    return index

class World:
    def __init__(self, terrain: Terrain, forest: Forest, *, size=(530.0, 530.0, 165.0),
                 fire_sites=(), base_station_sites=((10.0, 10.0, 0.0),), base_station_site: int = 0,
                 fire: Fire | None = None, seed: int = 0):
        self.terrain = terrain
        self.forest = forest
        self.bounds = Bounds((0.0, 0.0, 0.0), tuple(float(s) for s in size))
        self.fire_sites = np.asarray(fire_sites, float).reshape(-1, 3)
        self.base_station_sites = np.asarray(base_station_sites, float).reshape(-1, 3)
        self.base_station_site = int(base_station_site)
        self.base_station = self.base_station_sites[self.base_station_site].copy()
        self.fire = fire
        self.seed = seed
        self._contact_buf = None   # body_contact's candidate trees, allocated once

    # -- construction --------------------------------------------------------------------------------
    @classmethod
    def from_config(cls, config) -> "World":
        """The world of a scenario: terrain and forest from ``world.seed``; fire site and base-station
        site from ``mission`` (-1 draws from ``mission.seed``); no fire if ``mission.fire_enabled`` is
        false."""
        w, m = config.world, config.mission
        terrain, forest, bs, sites = _static_world(w.seed, w.size_x_m, w.size_y_m, w.fire_sites,
                                                   w.base_station_sites, w.fire_height_m)
        fire_site = _pick_site("mission.fire_site", m.fire_site, len(sites), m.seed, 101)
        bs_site = _pick_site("mission.base_station_site", m.base_station_site, len(bs), m.seed, 102)
        fire = None
        if m.fire_enabled:
            fire = make_fire(sites, fire_site, w.fire_height_m, m.seed)
            # The burning patch has no standing crowns: the flames are those trees.
            forest = forest.subset(np.hypot(forest.x - fire.x, forest.y - fire.y) > fire.radius)
        return cls(terrain, forest, size=(w.size_x_m, w.size_y_m, w.size_z_m), fire_sites=sites,
                   base_station_sites=bs, base_station_site=bs_site, fire=fire, seed=w.seed)

    @classmethod
    def flat(cls, size=(100.0, 100.0, 60.0), ground: float = 0.0, trees=(), base_station=(10.0, 10.0),
             fire_at=None, fire_height: float = 46.0, heights=None) -> "World":
        """A small world for tests: flat ground (or the given ``heights`` grid at 1 m), the given trees
        (Tree objects; their z is taken from the ground), optionally a fire at (x, y)."""
        nx, ny = int(size[0]) + 1, int(size[1]) + 1
        h = np.full((ny, nx), ground, np.float32) if heights is None else np.asarray(heights, np.float32)
        terrain = Terrain(h, 1.0, (0.0, 0.0))
        trees = [Tree(t.x, t.y, float(terrain.height(t.x, t.y)), t.height, t.crown_base, t.crown_radius,
                      t.trunk_radius) for t in trees]
        forest = Forest.from_trees(trees)
        bs = np.array([[base_station[0], base_station[1], terrain.height(*base_station)]])
        sites = np.zeros((0, 3))
        fire = None
        if fire_at is not None:
            sites = np.array([[fire_at[0], fire_at[1], terrain.height(*fire_at)]])
            fire = make_fire(sites, 0, fire_height, 0)
        return cls(terrain, forest, size=size, fire_sites=sites, base_station_sites=bs, fire=fire)

    # -- ground truth queries ------------------------------------------------------------------------
    def terrain_height(self, x, y):
        """Ground height (m above the world floor) at (x, y); scalars give a float, arrays an array."""
        return self.terrain.height(x, y)

    def ray_distances(self, origins, directions, max_range) -> np.ndarray:
        """Vectorised :meth:`ray_distance` for (N, 3) origins and directions."""
        o = np.asarray(origins, float).reshape(-1, 3)
        d = np.asarray(directions, float).reshape(-1, 3)
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        max_range = np.broadcast_to(np.asarray(max_range, float), (len(o),))
        t = np.minimum(self.terrain.raycast(o, d, max_range, **RAY_STEPS), self.forest.raycast(o, d, max_range))
        return np.where(np.isfinite(t), np.minimum(t, max_range), max_range)

    def lidar_scans(self, origins, yaws_deg, max_range: float, elevations_deg=(0.0,)) -> np.ndarray:
        """LiDAR scans, (N, SCAN_BINS): for each origin (ENU) and body yaw, the horizontal distance to the
        nearest terrain or tree surface in each 10-degree bin (``sensors.lidar``) that the beam layers at
        ``elevations_deg`` (0: level) reach, ``max_range`` when nothing is within it. Trees as
        ``Forest.sector_distances`` (exact on the level layer); the terrain, smooth, ray-marched as
        ``Terrain.raycast`` along each bin's centre in each layer. One compiled call per origin
        (``kernels.lidar_scan``): what both would give, without their set-up on every scan."""
        o = np.asarray(origins, float).reshape(-1, 3)
        yaws = np.asarray(yaws_deg, float).reshape(-1)
        elevations = [float(e) for e in elevations_deg]
        cosines = np.array([math.cos(math.radians(e)) for e in elevations])
        elevations_rad = np.radians(np.asarray(elevations, np.float64))
        out = np.empty((len(o), SCAN_BINS))
        if not len(o):
            return out
        from .kernels import lidar_scan   # numba on first use (terrain.Terrain.raycast says why)

        terrain, forest = self.terrain.kernel_arrays(), self.forest.kernel_arrays()
        trees = np.empty(len(self.forest), np.int64)
        tree_radius = float(max_range) + self.forest.crown_max + 1.0
        for p, yw, row in zip(o, yaws, out):
            heads, dirs = scan_beams(float(yw), elevations)
            lidar_scan(terrain, forest, float(p[0]), float(p[1]), float(p[2]), dirs, cosines, heads,
                       math.radians(SCAN_STEP_DEG / 2.0), elevations_rad, float(max_range), tree_radius,
                       RAY_STEPS["abs_step"], RAY_STEPS["rel_step"], MARCH_STEPS_MAX, self.terrain.CLEAR_CHECK_M,
                       trees, row)
        return out

    def down_distances(self, origins, max_range: float) -> np.ndarray:
        """For each origin (ENU), the distance straight down to the terrain or a tree top, ``max_range``
        when nothing is within it (0 for an origin inside a crown): a downward rangefinder's reading,
        exact (a vertical line meets the terrain at its height there, a crown as ``Forest.top_below``)."""
        o = np.asarray(origins, float).reshape(-1, 3)
        out = np.empty(len(o))
        if not len(o):
            return out
        from .kernels import down_range

        terrain, forest = self.terrain.kernel_arrays(), self.forest.kernel_arrays()
        trees = np.empty(len(self.forest), np.int64)
        for k, p in enumerate(o):
            out[k] = down_range(terrain, forest, float(p[0]), float(p[1]), float(p[2]), float(max_range),
                                self.forest.crown_max, trees)
        return out

    def body_contact(self, x: float, y: float, z: float, radius: float, below: float) -> str:
        """What a vehicle's body at (x, y, z) meets, from the geometry alone: "terrain" when the ground
        under the rim of its disc (``radius``) rises above ``z``, "tree" when a trunk or crown comes
        within the disc anywhere from ``below`` m under ``z`` up to ``z``, "" when clear."""
        from .kernels import body_contact

        if self._contact_buf is None:
            self._contact_buf = np.empty(len(self.forest), np.int64)
        hit = body_contact(self.terrain.kernel_arrays(), self.forest.kernel_arrays(), float(x), float(y), float(z),
                           float(radius), float(below), self.forest.crown_max, self._contact_buf)
        return ("", "terrain", "tree")[hit]

    def ray_distance(self, origin_xyz, direction_xyz, max_range: float) -> float:
        """Distance from ``origin_xyz`` along ``direction_xyz`` (any length) to the nearest terrain or
        tree surface, ``max_range`` if nothing is hit within it."""
        return float(self.ray_distances([origin_xyz], [direction_xyz], max_range)[0])

    def clear_lines(self, p, targets, trees: bool = True) -> np.ndarray:
        """For each target point, whether the segment from ``p`` reaches it unobstructed."""
        q = np.asarray(targets, float).reshape(-1, 3)
        p = np.broadcast_to(np.asarray(p, float), q.shape)
        d = q - p
        L = np.linalg.norm(d, axis=1)
        ok = L > 1e-9
        dn = np.where(ok[:, None], d / np.where(ok, L, 1.0)[:, None], [0.0, 0.0, 1.0])
        t = self.terrain.raycast(p, dn, L, **RAY_STEPS)
        if trees:
            t = np.minimum(t, self.forest.raycast(p, dn, L))
        # Endpoints on a surface (a point on the ground, on a crown) count as reached.
        return ~ok | (t >= L - 0.05 - 0.001 * L)

    def line_of_sight(self, p, q, trees: bool = True) -> bool:
        """True when the straight segment p -> q meets neither terrain nor (with ``trees``) any tree."""
        return bool(self.clear_lines(p, [q], trees)[0])

    def spawn_points(self, n: int, spacing: float = 4.0) -> list[tuple[float, float, float]]:
        """``n`` ground points near the base station, ``spacing`` m apart and clear of trees."""
        bx, by = self.base_station[:2]
        cands = []
        for ring in range(1, 12):
            r = 2.0 + ring * spacing
            k = max(1, int(2 * math.pi * r / spacing))
            for j in range(k):
                a = 2 * math.pi * j / k + 0.5 * ring
                cands.append((bx + r * math.cos(a), by + r * math.sin(a)))
        out: list[tuple[float, float, float]] = []
        lo, hi = self.bounds.lo, self.bounds.hi
        for x, y in cands:
            if not (lo[0] + 1 <= x <= hi[0] - 1 and lo[1] + 1 <= y <= hi[1] - 1):
                continue
            near = self.forest.near_point(x, y, Forest.CELL + 1)
            if near.size and np.any(np.hypot(self.forest.x[near] - x, self.forest.y[near] - y)
                                    < self.forest.crown_radius[near] + 1.5):
                continue
            if any(math.hypot(x - a, y - b) < spacing - 1e-9 for a, b, _ in out):
                continue
            out.append((float(x), float(y), float(self.terrain_height(x, y))))
            if len(out) == n:
                return out
        raise ValueError(f"only {len(out)} spawn points fit near the base station, {n} requested")

    def site_distances(self) -> np.ndarray:
        """(fire sites, base-station sites) matrix of horizontal distances in metres."""
        f, b = self.fire_sites[:, None, :2], self.base_station_sites[None, :, :2]
        return np.linalg.norm(f - b, axis=2)

    def fire_visibility(self, pose: CameraPose, width: int = 1920, height: int = 1080,
                        hfov_deg: float = 90.0) -> FireView:
        """Whether and how much of the fire a camera at ``pose`` sees (geometry only, no rendering)."""
        if self.fire is None:
            return FireView(False, 0.0, False, 0.0, None, math.inf)
        pts = self.fire.sample_points()
        u, v, z = project(pts, pose, width, height, hfov_deg)
        inside = (z > 0.1) & (u >= 0) & (u < width) & (v >= 0) & (v < height)
        dist = float(np.linalg.norm(self.fire.position + [0, 0, self.fire.flame_height / 2] - pose.position))
        if not inside.any():
            return FireView(False, 0.0, False, 0.0, None, dist)
        clear = np.zeros(len(pts), bool)
        clear[inside] = self.clear_lines(pose.position, pts[inside])
        n_in = int(inside.sum())
        visible_fraction = float(clear.sum()) / len(pts)
        # Projected flame body: its footprint circle and top circle, hull area in pixels.
        ring = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        r = self.fire.radius * 0.8
        body = np.concatenate([np.stack([self.fire.x + r * np.cos(ring), self.fire.y + r * np.sin(ring),
                                         np.full(16, self.fire.z + h)], 1)
                               for h in (0.0, self.fire.flame_height * 0.85)])
        bu, bv, bz = project(body, pose, width, height, hfov_deg)
        front = bz > 0.1
        area = 0.0
        bbox = None
        if front.sum() >= 3:
            import cv2
            poly = np.stack([np.clip(bu[front], -width, 2 * width), np.clip(bv[front], -height, 2 * height)], 1)
            hull = cv2.convexHull(poly.astype(np.float32))
            clip_rect = np.array([[0, 0], [width, 0], [width, height], [0, height]], np.float32)
            inter, _ = cv2.intersectConvexConvex(hull, clip_rect)
            area = float(inter)
            bbox = (float(max(0, poly[:, 0].min())), float(max(0, poly[:, 1].min())),
                    float(min(width, poly[:, 0].max())), float(min(height, poly[:, 1].max())))
        share = area / (width * height) * (float(clear[inside].sum()) / n_in)
        occluded = float(clear[inside].sum()) / n_in < 0.5
        return FireView(True, visible_fraction, occluded, share, bbox, dist)


def make_fire(sites: np.ndarray, site: int, height: float, seed: int) -> Fire:
    rng = np.random.default_rng([seed, site, 61])
    x, y, z = sites[site]
    return Fire(site=site, x=float(x), y=float(y), z=float(z), height=height, seed=int(seed),
                wind_heading_deg=float(rng.uniform(0, 360)), wind_speed=float(rng.uniform(1.0, 2.2)))


@functools.lru_cache(maxsize=4)
def _static_world(seed: int, size_x: float, size_y: float, n_fire: int, n_bs: int, fire_height: float):
    """Terrain, forest and sites: a function of the world seed alone, shared by every mission."""
    terrain = Terrain.generate(seed, size_x, size_y, SCENERY_MARGIN)
    bs = place_base_stations(terrain, seed, size_x, size_y, n_bs)
    sites = place_fire_sites(terrain, seed, size_x, size_y, bs, n_fire, fire_mid_height=0.25 * fire_height)
    clearings = [(b[0], b[1], CLEARING_RADIUS_M) for b in bs]
    forest = generate_forest(terrain, seed, (-SCENERY_MARGIN, -SCENERY_MARGIN),
                             (size_x + SCENERY_MARGIN, size_y + SCENERY_MARGIN), clearings=clearings)
    return terrain, forest, bs, sites
