"""The terrain: a seeded height field over the world box plus a scenery margin, and ray casting on it.

Heights are metres above the world floor (z = 0) on a regular grid in the ENU world frame. The grid
covers the world box and a margin around it so that a camera near the edge sees land, not a cliff
into nothing; physics and the mission only use the box itself.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

MARCH_STEPS_MAX = 200   # march steps a ray may take before dense samples finish it (Terrain.raycast)


def _smooth_noise(rng: np.random.Generator, n: int, cell: int) -> np.ndarray:
    """Value noise in [0, 1] with features about ``cell`` grid steps wide (bicubic-upsampled lattice)."""
    k = int(math.ceil(n / cell)) + 3
    lattice = rng.random((k, k), dtype=np.float32)
    up = cv2.resize(lattice, (k * cell, k * cell), interpolation=cv2.INTER_CUBIC)
    # Offset by one cell: the first lattice cell is distorted by the resize border.
    return up[cell:cell + n, cell:cell + n]


def remap_points(img: np.ndarray, mx: np.ndarray, my: np.ndarray, border=cv2.BORDER_REPLICATE) -> np.ndarray:
    """Bilinear samples of ``img`` at float pixel coordinates (any shape) via OpenCV remap, which is
    several times faster than numpy gathers; returns shape ``mx.shape + img.shape[2:]``."""
    shape = np.shape(mx)
    mx = np.asarray(mx, np.float32).ravel()
    my = np.asarray(my, np.float32).ravel()
    n = mx.size
    cols = 16384  # remap limits each side of its maps to SHRT_MAX
    rows = max(1, -(-n // cols))
    if rows > 1:
        bx = np.zeros(rows * cols, np.float32)
        by = np.zeros(rows * cols, np.float32)
        bx[:n], by[:n] = mx, my
        mx, my = bx.reshape(rows, cols), by.reshape(rows, cols)
    else:
        mx, my = mx.reshape(1, -1), my.reshape(1, -1)
    out = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=border)
    out = out.reshape((rows * mx.shape[1],) + img.shape[2:])[:n]
    return out.reshape(shape + img.shape[2:])


def mountain_heights(seed: int, n: int, spacing: float, low: float, high: float) -> np.ndarray:
    """A mountainous height field: ridged large-scale noise (sharp ridges, V valleys) plus detail."""
    rng = np.random.default_rng([seed, 11])
    cells = lambda metres: max(2, int(round(metres / spacing)))  # noqa: E731 - feature size in grid steps
    h = np.zeros((n, n), np.float32)
    for metres, amp in ((300.0, 1.0), (150.0, 0.55)):
        g = np.clip(_smooth_noise(rng, n, cells(metres)), 0.0, 1.0)
        h += amp * (1.0 - np.abs(2.0 * g - 1.0)) ** 1.6
    for metres, amp in ((70.0, 0.22), (32.0, 0.09), (14.0, 0.035), (6.0, 0.012), (3.0, 0.005)):
        h += amp * (_smooth_noise(rng, n, cells(metres)) - 0.5)
    # Valley floors are clipped flat (alluvial bottoms); the peaks are not (clipped peaks read as mesas).
    lo, hi = np.percentile(h, 0.5), float(h.max())
    h = np.clip((h - lo) / (hi - lo), 0.0, 1.0)
    h = h ** 1.25
    return (low + (high - low) * h).astype(np.float32)


class Terrain:
    """A height field ``heights[j, i]`` at ``x = x0 + i * spacing``, ``y = y0 + j * spacing``."""

    def __init__(self, heights: np.ndarray, spacing: float = 1.0, origin: tuple[float, float] = (0.0, 0.0)):
        self.heights = np.ascontiguousarray(heights, dtype=np.float32)
        self.spacing = float(spacing)
        self.x0, self.y0 = float(origin[0]), float(origin[1])
        ny, nx = self.heights.shape
        self.x1 = self.x0 + (nx - 1) * self.spacing
        self.y1 = self.y0 + (ny - 1) * self.spacing
        self.h_min = float(self.heights.min())
        self.h_max = float(self.heights.max())
        gx = np.abs(np.diff(self.heights, axis=1)).max(initial=0.0) / self.spacing
        gy = np.abs(np.diff(self.heights, axis=0)).max(initial=0.0) / self.spacing
        # Bound on |grad h| of the bilinear surface: the safe step of the ray marcher relies on it.
        self.lipschitz = float(math.hypot(gx, gy)) + 1e-3
        self._build_slope_blocks()
        self._kernel_arrays: tuple | None = None

    BLOCK = 8  # grid steps per block of the local slope bound

    def _build_slope_blocks(self) -> None:
        """Per-block bound on |grad h| over the block and its 8 neighbours (so a step of at most one
        block from anywhere in a block stays where the bound holds)."""
        h = self.heights
        gx = np.abs(np.diff(h, axis=1)) / self.spacing
        gy = np.abs(np.diff(h, axis=0)) / self.spacing
        ny, nx = h.shape
        cx = np.zeros((ny, nx), np.float32)
        cy = np.zeros((ny, nx), np.float32)
        cx[:, :-1] = gx
        cx[:, 1:] = np.maximum(cx[:, 1:], gx)
        cy[:-1, :] = gy
        cy[1:, :] = np.maximum(cy[1:, :], gy)
        B = self.BLOCK
        by, bx = -(-ny // B), -(-nx // B)
        pad = lambda a: np.pad(a, ((0, by * B - ny), (0, bx * B - nx)), mode="edge")  # noqa: E731
        mx = pad(cx).reshape(by, B, bx, B).max(axis=(1, 3))
        my = pad(cy).reshape(by, B, bx, B).max(axis=(1, 3))
        g = np.hypot(mx, my).astype(np.float32) + 1e-3
        # 5 x 5: the bound of a block then also covers the 3 x 3 neighbourhood of each adjacent block,
        # so the bilinear blend of neighbouring bounds the marcher samples stays an upper bound.
        self._slope_blocks = cv2.dilate(g, np.ones((5, 5), np.uint8), borderType=cv2.BORDER_REPLICATE)
        self._block_m = B * self.spacing
        # Highest ground of each block and its 8 neighbours: an upper bound near any point of the block.
        top = pad(h).reshape(by, B, bx, B).max(axis=(1, 3))
        self._block_top = cv2.dilate(top, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
        up = np.repeat(np.repeat(self._slope_blocks, B, axis=0), B, axis=1)[:ny, :nx]
        self._height_slope = np.ascontiguousarray(np.dstack([self.heights, up]).astype(np.float32))

    def local_slope(self, x, y):
        bx = np.clip(((x - self.x0) / self._block_m).astype(np.int64), 0, self._slope_blocks.shape[1] - 1)
        by = np.clip(((y - self.y0) / self._block_m).astype(np.int64), 0, self._slope_blocks.shape[0] - 1)
        return self._slope_blocks[by, bx]

    @classmethod
    def generate(cls, seed: int, size_x: float, size_y: float, margin: float, spacing: float = 1.0,
                 low: float = 4.0, high: float = 108.0) -> "Terrain":
        side = max(size_x, size_y) + 2 * margin
        n = int(round(side / spacing)) + 1
        return cls(mountain_heights(seed, n, spacing, low, high), spacing, (-margin, -margin))

    # -- queries -------------------------------------------------------------------------------------
    def _grid(self, x, y):
        return (np.asarray(x, np.float64) - self.x0) / self.spacing, (np.asarray(y, np.float64) - self.y0) / self.spacing

    def height(self, x, y):
        """Bilinear height at world (x, y); beyond the grid the border height is held."""
        if type(x) is float and type(y) is float and math.isfinite(x + y):
            return self._height_at(x, y)
        gx, gy = self._grid(x, y)
        ny, nx = self.heights.shape
        gx = np.clip(gx, 0.0, nx - 1.000001)
        gy = np.clip(gy, 0.0, ny - 1.000001)
        i = gx.astype(np.int64)
        j = gy.astype(np.int64)
        fx, fy = gx - i, gy - j
        h = self.heights
        top = h[j, i] * (1 - fx) + h[j, i + 1] * fx
        bot = h[j + 1, i] * (1 - fx) + h[j + 1, i + 1] * fx
        out = top * (1 - fy) + bot * fy
        return float(out) if out.ndim == 0 else out

    def _height_at(self, x: float, y: float) -> float:
        """``height`` of one point in plain floats, the same arithmetic without numpy's per-call cost
        (the physics asks for the ground under each vehicle every frame)."""
        ny, nx = self.heights.shape
        gx = min(max((x - self.x0) / self.spacing, 0.0), nx - 1.000001)
        gy = min(max((y - self.y0) / self.spacing, 0.0), ny - 1.000001)
        i, j = int(gx), int(gy)
        fx, fy = gx - i, gy - j
        h = self.heights.item
        top = h(j, i) * (1 - fx) + h(j, i + 1) * fx
        bot = h(j + 1, i) * (1 - fx) + h(j + 1, i + 1) * fx
        return top * (1 - fy) + bot * fy

    def normal(self, x, y):
        """Unit upward normal(s) of the surface at (x, y), shape (..., 3)."""
        e = self.spacing
        dx = (self.height(np.asarray(x) + e, y) - self.height(np.asarray(x) - e, y)) / (2 * e)
        dy = (self.height(x, np.asarray(y) + e) - self.height(x, np.asarray(y) - e)) / (2 * e)
        n = np.stack([-np.asarray(dx), -np.asarray(dy), np.ones_like(np.asarray(dx, float))], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def inside(self, x, y):
        return (x >= self.x0) & (x <= self.x1) & (y >= self.y0) & (y <= self.y1)

    # -- ray casting ---------------------------------------------------------------------------------
    def raycast(self, origins: np.ndarray, dirs: np.ndarray, max_t, *, rel_step: float = 0.01,
                abs_step: float = 0.05, max_iter: int = MARCH_STEPS_MAX, t_start=None) -> np.ndarray:
        """Distance along each unit ray to the first terrain hit, ``inf`` for none within ``max_t``.

        Sphere tracing for height fields: with clearance c above the ground and |grad h| <= L nearby,
        the ray (horizontal speed a, vertical speed dz) cannot reach the ground before c / (L a - dz),
        so that step is safe; a ray with L a <= dz everywhere never hits. L comes from a per-block
        bound, valid for steps of up to two blocks. ``rel_step`` and ``abs_step`` set the smallest step
        (precision falls off with distance, which is what a camera needs); a crossing found by a
        minimum step is refined by bisection. ``t_start`` lets a caller that knows the ray is clear up
        to some distance (a coarser pass) begin there.
        """
        o = np.ascontiguousarray(np.asarray(origins, np.float64).reshape(-1, 3))
        d = np.ascontiguousarray(np.asarray(dirs, np.float64).reshape(-1, 3))
        n = len(o)
        max_t = np.broadcast_to(np.asarray(max_t, np.float64), (n,)).copy()
        start = np.full(n, -np.inf) if t_start is None else np.broadcast_to(np.asarray(t_start, np.float64), (n,)).copy()
        result = np.empty(n)
        if n:
            # Imported here, not with the module: numba's import (0.3-0.5 s, ~90 MiB) is for processes
            # that cast rays, not for every one that builds a world (d3arc run, for the base station).
            from .kernels import cast

            cast(self.kernel_arrays(), o, d, max_t, start, float(abs_step), float(rel_step), int(max_iter),
                 self.CLEAR_CHECK_M, result)
        return result

    # Rays up to this long (LiDAR beams) are first checked for clearing all ground near them (every half
    # block, each sample bounded by the highest ground of its block's 3 x 3 neighbourhood, a metre
    # under the segment): the level beams over the canopy skip the marcher. Longer ones (camera sight
    # lines) seldom clear and would cost more to check than to march.
    CLEAR_CHECK_M = 200.0

    def kernel_arrays(self) -> tuple:
        """The grid as ``kernels`` takes it (one tuple, built once)."""
        if self._kernel_arrays is None:
            self._kernel_arrays = (self.heights, self._height_slope, self._block_top, float(self.x0), float(self.y0),
                                   float(self.spacing), float(self.h_max), float(self.lipschitz),
                                   float(self._block_m))
        return self._kernel_arrays
