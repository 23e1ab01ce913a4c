"""The world queries' inner loops, compiled (numba): one ray, or one tree, at a time in plain floats.

- ``cast``: the terrain ray caster behind ``Terrain.raycast``, whose docstring gives the algorithm:
  which rays can hit at all (clear of every block top near them, or rising faster than any slope),
  where each starts, then the march (sphere tracing on a height field with a per-block slope bound,
  dense samples for a ray that does not settle, bisection of a crossing).
- ``sector_scan``: the trees' part of a LiDAR scan, ``Forest.sector_distances``' geometry.
- ``lidar_scan`` / ``down_range``: one vehicle's whole LiDAR scan (terrain and trees) and its
  downward reading, ``World.lidar_scans`` and ``World.down_distances`` for one origin, in one call
  each (the physics casts them every LiDAR period per vehicle, and the numpy around the loops
  cost more than the loops).

The world's arrays travel as two tuples: ``terrain_arrays`` (``Terrain.kernel_arrays``) and
``forest_arrays`` (``Forest.kernel_arrays``). Every function does the arithmetic of the numpy code it
replaced in the same order and the same precision: when it replaced it, every scan, downward reading
and ray of a 3000-origin sample came out the same to the last bit. The tests hold the composition to
that (``lidar_scan`` against ``Terrain.raycast`` and ``Forest.sector_distances`` asked separately,
tests/flight_sim/sensors/test_lidar_sectors.py) and the march to the exact surface (tests/flight_sim/world/test_terrain_march.py).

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


@numba.njit(cache=True, nogil=True, inline="always")
def _march_ray(height_slope, x0, y0, spacing, h_max, ox, oy, oz, dx, dy, dz, t, tmax, abs_step, rel_step,
               max_iter, span):
    """The distance along unit ray ``o + t d`` (from ``t``) to its first crossing of the ground, inf for
    none within ``tmax``. ``height_slope[j, i]`` holds the ground height and the local slope bound at
    grid point (i, j); ``span`` is the longest step the slope bound holds for (metres)."""
    ny, nx = height_slope.shape[0], height_slope.shape[1]
    inv = 1.0 / spacing
    a = math.hypot(dx, dy)
    smax = span / max(a, 1e-3)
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
    return found if found <= tmax else math.inf


@numba.njit(cache=True, nogil=True, inline="always")
def _height(heights, x0, y0, spacing, x, y):
    """``Terrain.height`` of one point: bilinear on the float32 grid, the border held beyond it."""
    ny, nx = heights.shape[0], heights.shape[1]
    gx = min(max((x - x0) / spacing, 0.0), nx - 1.000001)
    gy = min(max((y - y0) / spacing, 0.0), ny - 1.000001)
    i, j = int(gx), int(gy)
    fx, fy = gx - i, gy - j
    top = heights[j, i] * (1 - fx) + heights[j, i + 1] * fx
    bot = heights[j + 1, i] * (1 - fx) + heights[j + 1, i + 1] * fx
    return top * (1 - fy) + bot * fy


@numba.njit(cache=True, nogil=True, inline="always")
def _clear_above(block_top, x0, y0, block_m, ox, oy, oz, dx, dy, dz, length):
    """Whether the segment stays a metre or more above the highest ground near it (``Terrain.CLEAR_CHECK_M``
    says why): samples every half block, each bounded by the highest ground of its block's 3 x 3
    neighbourhood."""
    nby, nbx = block_top.shape[0], block_top.shape[1]
    step = 0.5 * block_m
    k = int(length // step) + 2
    inc = length / (k - 1)
    top = block_top[0, 0]
    for i in range(k):
        s = length if i == k - 1 else i * inc
        bx = int(min(max((ox + s * dx - x0) // block_m, 0.0), nbx - 1.0))
        by = int(min(max((oy + s * dy - y0) // block_m, 0.0), nby - 1.0))
        v = block_top[by, bx]
        if i == 0 or v > top:
            top = v
    # The bound in the grid's float32, as numpy adds 1.0 to a float32 array.
    return min(oz, oz + length * dz) > top + np.float32(1.0)


@numba.njit(cache=True, nogil=True, inline="always")
def _cast_ray(terrain_arrays, ox, oy, oz, dx, dy, dz, tmax, t_start, abs_step, rel_step, max_iter, clear_check_m):
    heights, height_slope, block_top, x0, y0, spacing, h_max, lipschitz, block_m = terrain_arrays
    if tmax <= clear_check_m and _clear_above(block_top, x0, y0, block_m, ox, oy, oz, dx, dy, dz, tmax):
        return math.inf
    above = oz > h_max
    down = dz < -1e-12
    # Start where the ray enters the slab below the highest peak.
    t0 = (oz - h_max) / -dz if above and down else 0.0
    t0 = max(t0, t_start)
    never = (above and not down) or (lipschitz * math.hypot(dx, dy) - dz <= 0
                                     and oz > _height(heights, x0, y0, spacing, ox, oy))
    if never or not t0 <= tmax:
        return math.inf
    return _march_ray(height_slope, x0, y0, spacing, h_max, ox, oy, oz, dx, dy, dz, t0, tmax, abs_step, rel_step,
                      max_iter, 2.0 * block_m)


@numba.njit(cache=True, nogil=True)
def cast(terrain_arrays, o, d, max_t, t_start, abs_step, rel_step, max_iter, clear_check_m, out):
    """``out[r]``: the distance along unit ray ``o[r] + t d[r]`` (t from ``t_start[r]``) to the first
    crossing of the ground, inf for none within ``max_t[r]``; rays up to ``clear_check_m`` long are
    first checked for clearing all ground near them."""
    for r in range(o.shape[0]):
        out[r] = _cast_ray(terrain_arrays, o[r, 0], o[r, 1], o[r, 2], d[r, 0], d[r, 1], d[r, 2], max_t[r],
                           t_start[r], abs_step, rel_step, max_iter, clear_check_m)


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
                # d3arc.angles.wrap_rad inlined: numba cannot call a plain Python function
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


@numba.njit(cache=True, nogil=True, inline="always")
def _near_trees(forest_arrays, x, y, radius, buf):
    """``Forest.near_point``: the trees with their trunk within ``radius`` of (x, y), into ``buf``;
    returns how many."""
    gx0, gy0, cell, nx, ny, start, order, tx, ty = forest_arrays[:9]
    r = int(math.ceil(radius / cell)) + 1
    ci0 = int((x - gx0) // cell)
    cj0 = int((y - gy0) // cell)
    n = 0
    if ci0 - r > nx - 1 or ci0 + r < 0:
        return n
    for cj in range(max(0, cj0 - r), min(ny, cj0 + r + 1)):
        lo = cj * nx + max(0, ci0 - r)
        hi = cj * nx + min(nx - 1, ci0 + r)
        for q in range(start[lo], start[hi + 1]):
            k = order[q]
            if math.hypot(tx[k] - x, ty[k] - y) <= radius:
                buf[n] = k
                n += 1
    return n


@numba.njit(cache=True, nogil=True)
def lidar_scan(terrain_arrays, forest_arrays, ox, oy, oz, dirs, cosines, heads_rad, half_width_rad, elevations_rad,
               max_range, tree_radius, abs_step, rel_step, max_iter, clear_check_m, trees_buf, out):
    """One scan from (ox, oy, oz): ``out[b]`` the horizontal distance to the nearest terrain or tree in
    bin b over the beam layers, ``max_range`` when nothing is within it. ``dirs`` holds the beams (layer
    by layer, ``heads_rad.shape[0]`` bins each), ``cosines`` each layer's cosine; the trees within
    ``tree_radius`` are the candidates (``World.lidar_scans`` for one origin)."""
    n_bins = heads_rad.shape[0]
    ground = np.full(n_bins, math.inf)
    for e in range(cosines.shape[0]):
        for b in range(n_bins):
            r = e * n_bins + b
            v = _cast_ray(terrain_arrays, ox, oy, oz, dirs[r, 0], dirs[r, 1], dirs[r, 2], max_range, 0.0, abs_step,
                          rel_step, max_iter, clear_check_m) * cosines[e]
            if v < ground[b]:
                ground[b] = v
    n = _near_trees(forest_arrays, ox, oy, tree_radius, trees_buf)
    tz, height, crown_base, crown_radius, trunk_radius = forest_arrays[9:]
    sector_scan(ox, oy, oz, heads_rad, half_width_rad, max_range, elevations_rad, trees_buf[:n], forest_arrays[7],
                forest_arrays[8], tz, height, crown_base, crown_radius, trunk_radius, out)
    for b in range(n_bins):
        t = min(ground[b], out[b])
        out[b] = min(t, max_range) if math.isfinite(t) else max_range


@numba.njit(cache=True, nogil=True)
def down_range(terrain_arrays, forest_arrays, ox, oy, oz, max_range, crown_max, trees_buf):
    """The distance straight down from (ox, oy, oz) to the terrain or a tree top, ``max_range`` at most,
    0 inside a crown (``World.down_distances`` for one origin)."""
    heights, x0, y0, spacing = terrain_arrays[0], terrain_arrays[3], terrain_arrays[4], terrain_arrays[5]
    ground = _height(heights, x0, y0, spacing, ox, oy)
    tx, ty, tz, height, crown_base, crown_radius, trunk_radius = forest_arrays[7:]
    top = -math.inf
    n = _near_trees(forest_arrays, ox, oy, crown_max, trees_buf)
    for q in range(n):
        k = trees_buf[q]
        rho = math.hypot(tx[k] - ox, ty[k] - oy)
        z0, H, cb, R = tz[k], height[k], crown_base[k], crown_radius[k]
        if rho <= R:
            top = max(top, z0 + H - (H - cb) * rho / max(R, 1e-9))
        if rho <= trunk_radius[k]:
            top = max(top, z0 + cb + 0.5)
    return min(max(oz - max(ground, top), 0.0), max_range)


@numba.njit(cache=True, nogil=True)
def body_contact(terrain_arrays, forest_arrays, x, y, z, radius, below, crown_max, trees_buf):
    """Whether a vehicle's body meets the world: a disc of ``radius`` around (x, y) that spans ``below``
    m under the height ``z`` up to ``z``. 1: terrain above ``z`` under its rim (a slope or a cliff it
    flies into; what lies under the feet is the gear's), 2: a tree's trunk or crown within the disc
    anywhere over that span, 0: clear (``World.body_contact`` for one vehicle)."""
    heights, x0, y0, spacing = terrain_arrays[0], terrain_arrays[3], terrain_arrays[4], terrain_arrays[5]
    for q in range(8):
        a = q * (math.pi / 4.0)
        if _height(heights, x0, y0, spacing, x + radius * math.cos(a), y + radius * math.sin(a)) > z:
            return 1
    tx, ty, tz, height, crown_base, crown_radius, trunk_radius = forest_arrays[7:]
    n = _near_trees(forest_arrays, x, y, crown_max + radius, trees_buf)
    z_lo = z - below
    for i in range(n):
        k = trees_buf[i]
        z0, H, cb = tz[k], height[k], crown_base[k]
        # The widest cross-section over [z_lo, z]: the trunk's where the span meets it, the cone's
        # at the lowest height of the span inside the crown (the cone narrows upwards).
        widest = 0.0
        if z_lo <= z0 + cb + 0.5 and z >= z0 - 1.0:
            widest = trunk_radius[k]
        if z_lo <= z0 + H and z >= z0 + cb:
            zz = max(z_lo, z0 + cb)
            widest = max(widest, crown_radius[k] * (z0 + H - zz) / max(H - cb, 1e-6))
        if widest > 0.0 and math.hypot(tx[k] - x, ty[k] - y) < widest + radius:
            return 2
    return 0


def compile_all() -> None:
    """Compile (or load from the cache) every kernel: ``scripts/bootstrap.sh`` calls it once at install, so
    that the first mission does not spend its start-up on it."""
    grid = np.zeros((4, 4), np.float32)
    terrain = (grid, np.zeros((4, 4, 2), np.float32), grid, 0.0, 0.0, 1.0, 1.0, 1.0, 2.0)
    one, ray = np.zeros(1), np.array([[1.0, 0.0, 0.0]])
    cast(terrain, np.zeros((1, 3)), ray, np.ones(1), one, 0.03, 0.002, 4, 200.0, np.full(1, np.inf))
    index = np.zeros(2, np.int64)
    forest = (0.0, 0.0, 8.0, 1, 1, index, index[:1], one, one, one, one, one, one, one)
    buf = np.zeros(1, np.int64)
    lidar_scan(terrain, forest, 0.0, 0.0, 1.0, np.repeat(ray, 36, axis=0), np.ones(1), np.zeros(36), 0.1, one, 40.0,
               49.0, 0.03, 0.002, 4, 200.0, buf, np.full(36, np.inf))
    down_range(terrain, forest, 0.0, 0.0, 1.0, 40.0, 1.0, buf)
    body_contact(terrain, forest, 0.0, 0.0, 1.0, 0.35, 0.12, 1.0, buf)
    tree = np.ones(1)
    sector_scan(0.0, 0.0, 1.0, np.zeros(36), 0.1, 40.0, np.zeros(1), np.zeros(1, np.int64), tree, tree, one, tree,
                one, tree, tree, np.full(36, np.inf))
