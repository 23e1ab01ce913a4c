"""The forest: conifers as obstacles, each a trunk (vertical cylinder) under a crown (cone).

Trees are stored as arrays (structure of arrays) with a uniform grid index so that rays (LiDAR, lines
of sight, the camera's depth test) only meet the trees near them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .geometry import ray_samples


@dataclass(frozen=True)
class Tree:
    """One tree; heights are above its own ground point ``z``."""
    x: float
    y: float
    z: float
    height: float = 16.0
    crown_base: float = 4.0
    crown_radius: float = 3.5
    trunk_radius: float = 0.25


class Forest:
    CELL = 8.0  # grid cell (m); larger than any crown radius so a 3 x 3 neighbourhood finds every tree

    def __init__(self, x, y, z, height, crown_base, crown_radius, trunk_radius):
        self.x = np.asarray(x, np.float64).ravel()
        self.y = np.asarray(y, np.float64).ravel()
        self.z = np.asarray(z, np.float64).ravel()
        self.height = np.asarray(height, np.float64).ravel()
        self.crown_base = np.asarray(crown_base, np.float64).ravel()
        self.crown_radius = np.asarray(crown_radius, np.float64).ravel()
        self.trunk_radius = np.asarray(trunk_radius, np.float64).ravel()
        # Highest point of each tree: the crown's apex, or the trunk's top where it pokes into the crown.
        self._top = self.z + np.maximum(self.height, self.crown_base + 0.5)
        self.crown_max = float(self.crown_radius.max(initial=0.0))
        self._kernel_arrays: tuple | None = None
        if self.crown_max > self.CELL:
            raise ValueError(f"crown radius {self.crown_max:.1f} m exceeds the grid cell {self.CELL} m")
        self._build_index()

    @classmethod
    def from_trees(cls, trees) -> "Forest":
        trees = list(trees)
        cols = [[getattr(t, f) for t in trees] for f in
                ("x", "y", "z", "height", "crown_base", "crown_radius", "trunk_radius")]
        return cls(*cols)

    def __len__(self) -> int:
        return len(self.x)

    def tree(self, i: int) -> Tree:
        return Tree(float(self.x[i]), float(self.y[i]), float(self.z[i]), float(self.height[i]),
                    float(self.crown_base[i]), float(self.crown_radius[i]), float(self.trunk_radius[i]))

    def subset(self, keep: np.ndarray) -> "Forest":
        return Forest(self.x[keep], self.y[keep], self.z[keep], self.height[keep], self.crown_base[keep],
                      self.crown_radius[keep], self.trunk_radius[keep])

    # -- grid index ----------------------------------------------------------------------------------
    def _build_index(self) -> None:
        if len(self) == 0:
            self._gx0 = self._gy0 = 0.0
            self._nx = self._ny = 1
            self._order = np.zeros(0, np.int64)
            self._start = np.zeros(2, np.int64)
            return
        self._gx0 = float(self.x.min()) - self.CELL
        self._gy0 = float(self.y.min()) - self.CELL
        self._nx = int((self.x.max() - self._gx0) // self.CELL) + 2
        self._ny = int((self.y.max() - self._gy0) // self.CELL) + 2
        cell = self._cell_of(self.x, self.y)
        self._order = np.argsort(cell, kind="stable")
        self._start = np.searchsorted(cell[self._order], np.arange(self._nx * self._ny + 1))

    def kernel_arrays(self) -> tuple:
        """The trees and their grid index as ``kernels`` takes them (one tuple, built once)."""
        if self._kernel_arrays is None:
            self._kernel_arrays = (float(self._gx0), float(self._gy0), float(self.CELL), int(self._nx), int(self._ny),
                                   self._start.astype(np.int64), self._order.astype(np.int64), self.x, self.y,
                                   self.z, self.height, self.crown_base, self.crown_radius, self.trunk_radius)
        return self._kernel_arrays

    def _cell_of(self, x, y):
        ci = np.clip(((np.asarray(x) - self._gx0) // self.CELL).astype(np.int64), 0, self._nx - 1)
        cj = np.clip(((np.asarray(y) - self._gy0) // self.CELL).astype(np.int64), 0, self._ny - 1)
        return cj * self._nx + ci

    def near_segments(self, origins: np.ndarray, dirs: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        """Indices of the trees whose footprint may touch any of the horizontal segment projections."""
        if len(self) == 0:
            return np.zeros(0, np.int64)
        ray, _, s = ray_samples(np.minimum(np.asarray(lengths, np.float64), 4000.0), self.CELL * 0.5)
        p = origins[ray, :2] + s[:, None] * dirs[ray, :2]
        ci = np.floor((p[:, 0] - self._gx0) / self.CELL).astype(np.int64)
        cj = np.floor((p[:, 1] - self._gy0) / self.CELL).astype(np.int64)
        off = np.array([-1, 0, 1], np.int64)
        ii = (ci[:, None] + off[None, :])[:, None, :]
        jj = (cj[:, None] + off[None, :])[:, :, None]
        ok = (ii >= 0) & (ii < self._nx) & (jj >= 0) & (jj < self._ny)
        hit = np.zeros(self._nx * self._ny, bool)
        hit[(jj * self._nx + ii)[ok]] = True
        cells = np.flatnonzero(hit)
        # The trees of those cells: one run of ``_order`` per cell.
        lo, hi = self._start[cells], self._start[cells + 1]
        n = hi - lo
        pos = np.arange(int(n.sum())) + np.repeat(lo - (np.cumsum(n) - n), n)
        return self._order[pos]

    def near_point(self, x: float, y: float, radius: float) -> np.ndarray:
        """Indices of trees with their trunk within ``radius`` of (x, y)."""
        if len(self) == 0:
            return np.zeros(0, np.int64)
        r = int(math.ceil(radius / self.CELL)) + 1
        ci0 = int((x - self._gx0) // self.CELL)
        cj0 = int((y - self._gy0) // self.CELL)
        parts = []
        for cj in range(max(0, cj0 - r), min(self._ny, cj0 + r + 1)):
            lo = cj * self._nx + max(0, ci0 - r)
            hi = cj * self._nx + min(self._nx - 1, ci0 + r)
            parts.append(self._order[self._start[lo]:self._start[hi + 1]])
        idx = np.concatenate(parts) if parts else np.zeros(0, np.int64)
        return idx[np.hypot(self.x[idx] - x, self.y[idx] - y) <= radius]

    # -- straight down (a downward rangefinder) -------------------------------------------------------
    def top_below(self, x: float, y: float) -> float:
        """Height of the highest tree surface straight below or above (x, y), ``-inf`` where no tree
        stands: the crown cone at the point's distance from its axis, or the trunk's top (the same
        solids as :meth:`raycast`, read along a vertical line exactly)."""
        k = self.near_point(x, y, self.crown_max)
        if k.size == 0:
            return -math.inf
        rho = np.hypot(self.x[k] - x, self.y[k] - y)
        z0, H, cb, R = self.z[k], self.height[k], self.crown_base[k], self.crown_radius[k]
        crown = np.where(rho <= R, z0 + H - (H - cb) * rho / np.maximum(R, 1e-9), -np.inf)
        trunk = np.where(rho <= self.trunk_radius[k], z0 + cb + 0.5, -np.inf)
        return float(np.maximum(crown, trunk).max())

    # -- level sector scans (LiDAR) -----------------------------------------------------------------
    def sector_distances(self, x: float, y: float, z: float, headings_deg: np.ndarray, half_width_deg: float,
                         max_range: float, elevations_deg=(0.0,)) -> np.ndarray:
        """Horizontal distance from (x, y, z) to the nearest tree surface within each sector that the
        beam layers ``elevations_deg`` reach, ``inf`` if none within ``max_range`` of the beams: sector i
        spans NED headings ``headings_deg[i] +- half_width_deg``; a layer e degrees up or down is the
        cone of beams that far above or below the horizon (0: level). Horizontal, as PX4 projects a 3-D
        sensor's points onto its obstacle map: what the vehicle would fly into.

        Exact for a level layer, not sampled: each tree's cross-section at height z is a disc, and the
        nearest point of a disc within a sector is its nearest point overall if that lies in the sector,
        else where the sector's nearer edge meets it. A sampled scan (one ray per sector) misses a disc
        narrower than its ray spacing: a conifer's tip at the sensor's height, 0.2 m wide, was seen only
        once a ray swept into it inside the vehicle (a crash in the default mission). A tilted layer
        meets each tree at the cross-section at the height its beams reach there (the disc at the axis'
        distance, refined once at its near edge); each tree counts with the largest of its layers'
        discs, which is the nearest of them."""
        heads = np.radians(np.asarray(headings_deg, np.float64))
        out = np.full(len(heads), np.inf)
        k = self.near_point(x, y, max_range + self.crown_max + 1.0)
        if k.size:
            from .kernels import sector_scan   # numba on first use (terrain.Terrain.raycast says why)

            sector_scan(float(x), float(y), float(z), heads, math.radians(half_width_deg), float(max_range),
                        np.radians(np.asarray(elevations_deg, np.float64)), k, self.x, self.y, self.z,
                        self.height, self.crown_base, self.crown_radius, self.trunk_radius, out)
        return out

    # -- ray intersection ----------------------------------------------------------------------------
    def raycast(self, origins, dirs, max_t) -> np.ndarray:
        """Distance along each unit ray to the first trunk or crown, ``inf`` for none within ``max_t``."""
        o = np.asarray(origins, np.float64).reshape(-1, 3)
        d = np.asarray(dirs, np.float64).reshape(-1, 3)
        max_t = np.broadcast_to(np.asarray(max_t, np.float64), (len(o),))
        out = np.full(len(o), np.inf)
        idx = self.near_segments(o, d, max_t)
        if idx.size == 0:
            return out
        # Rays that stay above the highest tree top near any of them (LiDAR over the canopy) meet
        # nothing; the margin is far above the rounding of the hit heights.
        with np.errstate(invalid="ignore"):       # an endless level ray: inf * 0, not taken
            low = np.where(d[:, 2] < 0.0, o[:, 2] + max_t * d[:, 2], o[:, 2])
        live = np.nonzero(low <= self._top[idx].max() + 1.0)[0]
        if live.size == 0:
            return out
        o, d, max_t = o[live], d[live], max_t[live]
        # Rays x candidate trees; chunk the candidates so memory stays bounded for long sight lines.
        for s in range(0, idx.size, 4096):
            ray, tree = self._pairs(o, d, max_t, idx[s:s + 4096])
            t = self._intersect(o[ray], d[ray], tree)
            t[t > max_t[ray]] = np.inf
            np.minimum.at(out, live[ray], t)
        return out

    def _pairs(self, o, d, max_t, k):
        """(ray, tree) index pairs whose horizontal segment passes within the tree's footprint, the
        only ones that can hit: every surface of a tree lies within max(crown, trunk radius) of its
        axis. The margin is far above the rounding of the hit distances, so no hit is lost."""
        dx, dy = d[:, 0:1], d[:, 1:2]
        px, py = self.x[k][None] - o[:, 0:1], self.y[k][None] - o[:, 1:2]
        a = dx * dx + dy * dy
        u = np.clip((px * dx + py * dy) / np.where(a > 1e-12, a, np.inf), 0.0, max_t[:, None])
        ex, ey = px - u * dx, py - u * dy
        reach = np.maximum(self.crown_radius[k], self.trunk_radius[k])[None] + 1.0
        ray, j = np.nonzero(ex * ex + ey * ey <= reach * reach)
        return ray, k[j]

    def _intersect(self, o, d, k) -> np.ndarray:
        """First-hit distance of ray ``o[i], d[i]`` on tree ``k[i]`` for each i (inf where none)."""
        ox, oy, oz = o[:, 0], o[:, 1], o[:, 2]
        dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
        cx, cy, z0 = self.x[k], self.y[k], self.z[k]
        H, cb = self.height[k], self.crown_base[k]
        R, rt = self.crown_radius[k], self.trunk_radius[k]
        best = np.full(len(k), np.inf)

        def take(t, ok):
            nonlocal best
            best = np.where(ok & (t >= 0) & (t < best), t, best)

        with np.errstate(invalid="ignore", divide="ignore"):
            # Trunk: the vertical cylinder from slightly below ground (sloped ground) up into the crown.
            px, py = ox - cx, oy - cy
            a = dx * dx + dy * dy
            b = 2 * (px * dx + py * dy)
            c = px * px + py * py - rt * rt
            disc = b * b - 4 * a * c
            sq = np.sqrt(np.maximum(disc, 0))
            a_safe = np.where(a > 1e-12, a, 1.0)
            for t in ((-b - sq) / (2 * a_safe), (-b + sq) / (2 * a_safe)):
                zt = oz + t * dz
                take(t, (a > 1e-12) & (disc >= 0) & (zt >= z0 - 1.0) & (zt <= z0 + cb + 0.5))
            # Origin inside the trunk.
            take(np.zeros_like(best), (c <= 0) & (oz >= z0 - 1.0) & (oz <= z0 + cb))
            # Crown: cone with apex at the top, radius R at the crown base.
            k2 = (R / np.maximum(H - cb, 1e-6)) ** 2
            qz = oz - (z0 + H)
            a = dx * dx + dy * dy - k2 * dz * dz
            b = 2 * (px * dx + py * dy - k2 * qz * dz)
            c = px * px + py * py - k2 * qz * qz
            disc = b * b - 4 * a * c
            sq = np.sqrt(np.maximum(disc, 0))
            lin = np.abs(a) < 1e-12
            a_safe = np.where(lin, 1.0, a)
            roots = [(-b - sq) / (2 * a_safe), (-b + sq) / (2 * a_safe)]
            for t in roots:
                zt = oz + t * dz
                take(t, ~lin & (disc >= 0) & (zt >= z0 + cb) & (zt <= z0 + H))
            t_lin = -c / np.where(np.abs(b) > 1e-12, b, 1.0)
            zt = oz + t_lin * dz
            take(t_lin, lin & (np.abs(b) > 1e-12) & (zt >= z0 + cb) & (zt <= z0 + H))
            # Crown underside (a disc at the crown base), met by rays from below.
            t_disc = (z0 + cb - oz) / np.where(np.abs(dz) > 1e-12, dz, 1.0)
            hx, hy = px + t_disc * dx, py + t_disc * dy
            take(t_disc, (np.abs(dz) > 1e-12) & (hx * hx + hy * hy <= R * R))
            # Origin inside the crown.
            inside = (oz >= z0 + cb) & (oz <= z0 + H) & (px * px + py * py <= k2 * qz * qz)
            take(np.zeros_like(best), inside)
        return best


def generate_forest(terrain, seed: int, lo: tuple[float, float], hi: tuple[float, float],
                    spacing: float = 7.0, clearings=()) -> Forest:
    """A seeded conifer forest on ``terrain`` over the rectangle lo..hi.

    Jittered-grid placement; density falls on steep rock, near the summits and in meadows (a
    low-frequency noise), so that the forest has gaps and edges as a real one does. ``clearings`` are
    (x, y, radius) circles kept free of trees.
    """
    rng = np.random.default_rng([seed, 23])
    xs = np.arange(lo[0] + spacing / 2, hi[0], spacing)
    ys = np.arange(lo[1] + spacing / 2, hi[1], spacing)
    gx, gy = np.meshgrid(xs, ys)
    x = (gx + rng.uniform(-0.42, 0.42, gx.shape) * spacing).ravel()
    y = (gy + rng.uniform(-0.42, 0.42, gy.shape) * spacing).ravel()
    z = terrain.height(x, y)
    slope = np.hypot(terrain.height(x + 2, y) - terrain.height(x - 2, y),
                     terrain.height(x, y + 2) - terrain.height(x, y - 2)) / 4.0
    rel = (z - terrain.h_min) / max(terrain.h_max - terrain.h_min, 1e-6)
    # Meadows: a smooth noise sampled at the tree positions (lattice 90 m, bilinear).
    lat = rng.random((int((hi[1] - lo[1]) / 90) + 3, int((hi[0] - lo[0]) / 90) + 3))
    mi, mj = (x - lo[0]) / 90.0, (y - lo[1]) / 90.0
    i0, j0 = np.floor(mi).astype(int), np.floor(mj).astype(int)
    fx, fy = mi - i0, mj - j0
    fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    meadow = (lat[j0, i0] * (1 - fx) * (1 - fy) + lat[j0, i0 + 1] * fx * (1 - fy)
              + lat[j0 + 1, i0] * (1 - fx) * fy + lat[j0 + 1, i0 + 1] * fx * fy)
    p = 0.92 * np.clip((meadow - 0.22) / 0.18, 0, 1) * np.clip((1.25 - slope) / 0.6, 0, 1)
    p *= np.clip((0.97 - rel) / 0.15, 0, 1)
    keep = rng.random(p.shape) < p
    for cx, cy, r in clearings:
        keep &= np.hypot(x - cx, y - cy) > r
    n = int(keep.sum())
    x, y, z, rel = x[keep], y[keep], z[keep], rel[keep]
    height = rng.uniform(11.0, 22.0, n) * (1.0 - 0.35 * rel)
    crown_base = height * rng.uniform(0.12, 0.28, n)
    crown_radius = np.minimum((height - crown_base) * rng.uniform(0.24, 0.32, n), Forest.CELL - 0.5)
    trunk_radius = 0.08 + 0.013 * height
    return Forest(x, y, z, height, crown_base, crown_radius, trunk_radius)
