"""The world queries' inner loops, compiled (numba): one ray, or one tree, at a time in plain floats.

- ``march``: the terrain ray marcher. ``Terrain.raycast`` sets the rays up (which can hit at all,
  where each starts) and hands the rest here; the algorithm is the one its docstring describes
  (sphere tracing on a height field with a per-block slope bound, dense samples for a ray that does
  not settle, bisection of a crossing).
- ``sector_scan``: the trees' part of a LiDAR scan, ``Forest.sector_distances``' geometry.

In numpy each step of these loops cost a dozen array operations on a few hundred elements, which for
the LiDAR (10 scans a second per vehicle) was almost all interpreter overhead. Compiled once per
checkout (numba's cache, next to this file), loaded in a fraction of a second after that.
"""

from __future__ import annotations

import math

import numba
import numpy as np

BISECT_STEPS = 10
SAFETY = 0.95          # of the safe step the slope bound allows
HIT_M = 0.02           # a ray this close above the ground (plus 0.0005 per metre out) has hit it
HIT_PER_M = 0.0005


@numba.njit(cache=True, nogil=True, inline="always")
def _bilinear(grid, channel, gx, gy):
    """``grid[:, :, channel]`` at float grid coordinates, the border held beyond the edges."""
    ny, nx = grid.shape[0], grid.shape[1]
    gx = min(max(gx, 0.0), nx - 1.0)
    gy = min(max(gy, 0.0), ny - 1.0)
    i = min(int(gx), nx - 2)
    j = min(int(gy), ny - 2)
    fx, fy = gx - i, gy - j
    top = grid[j, i, channel] * (1.0 - fx) + grid[j, i + 1, channel] * fx
    bot = grid[j + 1, i, channel] * (1.0 - fx) + grid[j + 1, i + 1, channel] * fx
    return top * (1.0 - fy) + bot * fy


@numba.njit(cache=True, nogil=True)
def march(height_slope, x0, y0, spacing, h_max, o, d, t_start, max_t, rays, abs_step, rel_step, max_iter,
          span, out):
    """For each ray index in ``rays``: the distance along unit ray ``o[r] + t d[r]`` (t from
    ``t_start[r]``) to the first crossing of the ground, written to ``out[r]`` (inf for none within
    ``max_t[r]``). ``height_slope[j, i]`` holds the ground height and the local slope bound at grid
    point (i, j); ``span`` is the longest step the slope bound holds for (metres)."""
    ny, nx = height_slope.shape[0], height_slope.shape[1]
    inv = 1.0 / spacing
    for r in rays:
        ox, oy, oz = o[r, 0], o[r, 1], o[r, 2]
        dx, dy, dz = d[r, 0], d[r, 1], d[r, 2]
        a = math.hypot(dx, dy)
        smax = span / max(a, 1e-3)
        tmax = max_t[r]
        t = t_start[r]
        t_prev = t
        found = math.inf
        crossed = False
        settled = False
        for _ in range(max_iter):
            px = (ox + t * dx - x0) * inv
            py = (oy + t * dy - y0) * inv
            h = _bilinear(height_slope, 0, px, py)
            c = oz + t * dz - h
            if c <= HIT_M + HIT_PER_M * t:
                found, crossed, settled = t, c < 0.0, True
                break
            if px < 0.0 or px > nx - 1 or py < 0.0 or py > ny - 1 or t > tmax or (dz >= 0.0 and oz + t * dz > h_max):
                settled = True
                break
            ra = _bilinear(height_slope, 1, px, py) * a - dz
            step = c / max(ra, 1e-9) * SAFETY
            step = max(min(step, smax), abs_step + rel_step * t)
            t_prev = t
            t += step
        if not settled:
            # Grazing a cliff: dense samples from where the marcher stopped.
            step = max(abs_step, 0.1)
            s = t
            while s <= tmax + step:
                if oz + s * dz - _bilinear(height_slope, 0, (ox + s * dx - x0) * inv, (oy + s * dy - y0) * inv) <= 0.0:
                    found, crossed = s, True
                    break
                t_prev = s
                s += step
        if crossed:
            lo, hi = t_prev, found
            for _ in range(BISECT_STEPS):
                mid = 0.5 * (lo + hi)
                g = _bilinear(height_slope, 0, (ox + mid * dx - x0) * inv, (oy + mid * dy - y0) * inv)
                if oz + mid * dz - g <= 0.0:
                    hi = mid
                else:
                    lo = mid
            found = hi
        out[r] = found if found <= tmax else math.inf


@numba.njit(cache=True, nogil=True, inline="always")
def _slice_radius(z, z0, height, crown_base, crown_radius, trunk_radius):
    """Radius of one tree's horizontal cross-section at height ``z`` (0 where the plane misses it): the
    trunk up to half a metre into the crown, and the crown cone from its base to the top."""
    trunk = trunk_radius if z0 - 1.0 <= z <= z0 + crown_base + 0.5 else 0.0
    crown = 0.0
    if z0 + crown_base <= z <= z0 + height:
        crown = crown_radius * (z0 + height - z) / max(height - crown_base, 1e-6)
    return max(trunk, crown)


@numba.njit(cache=True, nogil=True)
def sector_scan(x, y, z, headings_rad, half_width_rad, max_range, elevations_rad, trees, tx, ty, tz, height,
                crown_base, crown_radius, trunk_radius, out):
    """``out[s]``: the horizontal distance from (x, y, z) to the nearest surface of the trees ``trees``
    within sector s (NED heading ``headings_rad[s]`` +- ``half_width_rad``) that the beam layers
    ``elevations_rad`` reach, inf where none is within ``max_range``."""
    n_sectors = headings_rad.shape[0]
    for s in range(n_sectors):
        out[s] = math.inf
    for k in trees:
        dx, dy = tx[k] - x, ty[k] - y
        D = math.hypot(dx, dy)
        r = 0.0
        for e in elevations_rad:
            if e == 0.0:
                layer = _slice_radius(z, tz[k], height[k], crown_base[k], crown_radius[k], trunk_radius[k])
            else:
                # The cross-section where the layer's beams reach the axis, refined once at its near edge.
                rise = math.tan(e)
                layer = _slice_radius(z + rise * D, tz[k], height[k], crown_base[k], crown_radius[k], trunk_radius[k])
                layer = _slice_radius(z + rise * max(D - layer, 0.0), tz[k], height[k], crown_base[k],
                                      crown_radius[k], trunk_radius[k])
            if D - layer > max_range * math.cos(e):
                layer = 0.0          # beyond the beams' reach
            r = max(r, layer)
        if r <= 0.0:
            continue
        theta = math.atan2(dx, dy)   # NED heading of the disc's centre
        for s in range(n_sectors):
            if D <= r:
                dist = 0.0           # the sensor is inside the disc
            else:
                delta = abs((theta - headings_rad[s] + math.pi) % (2.0 * math.pi) - math.pi)
                if delta <= half_width_rad:
                    dist = D - r
                else:
                    # Off-centre: where the sector's nearer edge meets the disc, if it does.
                    off = delta - half_width_rad
                    proj = D * math.cos(off)
                    perp2 = (D * math.sin(off)) ** 2
                    dist = proj - math.sqrt(r * r - perp2) if perp2 <= r * r and proj > 0.0 else math.inf
            if dist < out[s]:
                out[s] = dist
    for s in range(n_sectors):
        if out[s] > max_range:
            out[s] = math.inf


def compile_all() -> None:
    """Compile (or load from the cache) every kernel: ``scripts/bootstrap.sh`` calls it once at install, so
    that the first mission does not spend its start-up on it."""
    grid = np.zeros((4, 4, 2), np.float32)
    one = np.zeros(1)
    march(grid, 0.0, 0.0, 1.0, 1.0, np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0]]), one, np.ones(1),
          np.zeros(1, np.int64), 0.03, 0.002, 4, 16.0, np.full(1, np.inf))
    tree = np.ones(1)
    sector_scan(0.0, 0.0, 1.0, np.zeros(36), 0.1, 40.0, np.zeros(1), np.zeros(1, np.int64), tree, tree, one, tree,
                one, tree, tree, np.full(36, np.inf))
