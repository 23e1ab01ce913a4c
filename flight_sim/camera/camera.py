"""The gimballed pinhole camera: renders the world from a pose at a simulated time.

Rendering is split by what changes. The vehicle hovers while it senses, so everything static (terrain,
trees, sky, haze, the depth buffer) is rendered once per pose (``background``, cached) and each frame
only redraws the fire and smoke (depth-tested against that buffer) and the per-frame camera effects:
hover jitter, exposure, sensor noise and any degradation of a limited-detection robot.

Images are RGB uint8, H x W x 3.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from flight_sim.world.geometry import CameraPose, focal_px, pixel_rays
from flight_sim.world.terrain import remap_points
from .scene import (HAZE, HAZE_DISTANCE_M, SKY_HORIZON, SKY_ZENITH, TEXEL_M, scene_of, sun_vector)

FAR_M = 3000.0
LUT_W = 4096  # width of the tree look-up image (cv2.remap needs sides below SHRT_MAX)
FLAME_PIXEL = 0.35  # a pixel counts as fire when flames make at least this share of its colour


try:
    _set_madvise_hugepage = np._core.multiarray._set_madvise_hugepage
except AttributeError:  # numpy < 2
    _set_madvise_hugepage = getattr(np.core.multiarray, "_set_madvise_hugepage", None)


@contextmanager
def _small_pages():
    """Allocate without numpy's transparent-huge-page hint. A new pose's background is ~60 MB of new
    memory while the pose cache fills; with the hint the kernel compacts memory to back it with huge
    pages on first touch, which cost 150..200 ms of system time per full-HD pose (more than the
    rendering); plain pages cost ~25 ms."""
    if _set_madvise_hugepage is None:
        yield
        return
    old = _set_madvise_hugepage(False)
    try:
        yield
    finally:
        _set_madvise_hugepage(old)


def _small_matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b in row blocks small enough that OpenBLAS stays on one thread: on a loaded machine its
    thread pool costs 20x the arithmetic of these (~10 MFLOP) products."""
    rows = max(1, 200_000 // max(1, a.shape[1] * b.shape[1]))
    if rows >= a.shape[0]:
        return a @ b
    out = np.empty((a.shape[0], b.shape[1]), np.result_type(a, b))
    for i in range(0, a.shape[0], rows):
        np.matmul(a[i:i + rows], b, out=out[i:i + rows])
    return out


@dataclass(frozen=True)
class Degradation:
    """Physical reasons a limited-detection robot sees worse. Blur sizes are pixels at the nominal
    1920-pixel width (scaled to the render width); ``glare`` 0..1 is veiling glare from the sun side;
    ``exposure_ev`` shifts exposure by stops (+ washes the fire out, - sinks it in noise); ``noise``
    multiplies the sensor noise."""
    blur_px: float = 0.0
    motion_blur_px: float = 0.0
    glare: float = 0.0
    exposure_ev: float = 0.0
    noise: float = 1.0

    @classmethod
    def draw(cls, seed: int) -> "Degradation":
        """A random degradation for a limited-detection robot (one of blur, glare, exposure)."""
        rng = np.random.default_rng([seed, 91])
        kind = int(rng.integers(3))
        if kind == 0:
            return cls(blur_px=float(rng.uniform(6, 14)), motion_blur_px=float(rng.uniform(0, 12)))
        if kind == 1:
            return cls(glare=float(rng.uniform(0.35, 0.7)))
        return cls(exposure_ev=float(rng.choice([-1.0, 1.0]) * rng.uniform(1.2, 2.0)), noise=1.8)

    @property
    def none(self) -> bool:
        return self == Degradation()


@dataclass
class Frame:
    """One camera frame with its ground truth."""
    image: np.ndarray            # H x W x 3 uint8 RGB
    t: float                     # simulated timestamp (s)
    index: int                   # position within its sensing window
    pose: CameraPose             # camera pose including hover jitter
    gimbal_tilt_deg: float       # commanded gimbal tilt below the horizon
    yaw_deg: float               # commanded body yaw (NED heading)
    fire_share: float            # share of the image's pixels showing flames (see FLAME_PIXEL)
    fire_in_view: bool           # the flame body projects into the image (geometry)
    fire_occluded: bool          # in view but mostly hidden by terrain or trees (geometry)
    fire_mask: np.ndarray = field(repr=False, default=None)  # H x W bool, pixels counted in fire_share

    @property
    def fire_visible(self) -> bool:
        return self.fire_share > 0


@dataclass
class Background:
    colour: np.ndarray   # Hi x Wi x 3 float32 RGB 0..1 (internal resolution)
    depth: np.ndarray    # Hi x Wi float32 distance (m) to the nearest surface, FAR_M for sky
    pose: CameraPose
    trees_drawn: int
    sigma: np.ndarray | None = None       # per-pixel sensor noise level (output resolution)
    out_colour: np.ndarray | None = None  # the background at the output resolution
    out_depth: np.ndarray | None = None


class Camera:
    def __init__(self, world, width: int = 160, height: int = 90, hfov_deg: float = 90.0, fps: float = 11.0,
                 degradation: Degradation | None = None, seed: int = 0, supersample: int | None = None,
                 jitter_deg: float = 0.15, tree_range_m: float = 400.0):
        if not (16 <= width <= 8192 and 16 <= height <= 8192):
            raise ValueError(f"camera resolution {width}x{height} is out of range: valid is 16..8192 px per side")
        if not 1.0 <= hfov_deg <= 170.0:
            raise ValueError(f"camera hfov {hfov_deg} deg is out of range: valid is 1..170 deg")
        self.world = world
        self.width, self.height = int(width), int(height)
        self.hfov_deg = float(hfov_deg)
        self.fps = float(fps)
        self.degradation = degradation or Degradation()
        self.seed = int(seed)
        self.jitter_deg = float(jitter_deg)
        self.tree_range_m = float(tree_range_m)
        # Small images are rendered at 2x and averaged down: anti-aliasing for thin trees and far fire.
        self.ss = supersample or (2 if width * height <= 640 * 360 else 1)
        self.wi, self.hi = self.width * self.ss, self.height * self.ss
        self.f = focal_px(self.width, self.hfov_deg)
        self.fi = self.f * self.ss
        self.cast_step = self.ss * max(1, int(round(self.width / 320)))
        self._bg_cache: OrderedDict = OrderedDict()
        self._gt_cache: OrderedDict = OrderedDict()
        self._noise_bank = None
        yy, xx = np.mgrid[0:self.height, 0:self.width].astype(np.float32)
        r2 = ((xx - self.width / 2) ** 2 + (yy - self.height / 2) ** 2) / (self.width / 2) ** 2
        self._vignette = (1.0 - 0.12 * r2).astype(np.float32)[..., None]
        yy, xx = np.mgrid[0:self.hi, 0:self.wi].astype(np.float32)
        r2 = ((xx - self.wi / 2) ** 2 + (yy - self.hi / 2) ** 2) / (self.wi / 2) ** 2
        self._vignette_i = (1.0 - 0.12 * r2).astype(np.float32)[..., None]
        jr = np.random.default_rng([self.seed, 81])
        self._jitter_f = jr.uniform(0.25, 1.8, (2, 3))
        self._jitter_p = jr.uniform(0, 2 * np.pi, (2, 3))

    @classmethod
    def from_config(cls, world, config, *, nominal: bool = False, degradation: Degradation | None = None,
                    seed: int | None = None) -> "Camera":
        """The scenario's camera: the CNN input resolution, or the nominal 1920x1080 with ``nominal``.
        ``seed`` (default ``mission.seed``) sets noise and hover jitter: give each robot its own."""
        s = config.sensing
        w, h = (s.camera_width_px, s.camera_height_px) if nominal else (s.render_width_px, s.render_height_px)
        return cls(world, w, h, s.camera_hfov_deg, s.camera_fps, degradation,
                   config.mission.seed if seed is None else seed)

    # -- validation ----------------------------------------------------------------------------------
    def check_pose(self, pose: CameraPose) -> CameraPose:
        self.world.bounds.check((pose.x, pose.y, pose.z), "camera position")
        if not (0.0 <= pose.tilt_deg <= 90.0):
            raise ValueError(f"gimbal tilt {pose.tilt_deg:g} deg is out of range: valid tilt is 0..90 deg "
                             f"below the horizon (0 = horizon, 90 = straight down)")
        if not math.isfinite(pose.yaw_deg):
            raise ValueError(f"yaw {pose.yaw_deg} is not a number: valid yaw is any heading in degrees")
        g = self.world.terrain_height(pose.x, pose.y)
        if pose.z < g + 0.2:
            raise ValueError(f"camera z = {pose.z:g} m is below the ground at ({pose.x:g}, {pose.y:g}): "
                             f"valid z there is {g + 0.2:.1f}..{self.world.bounds.hi[2]:g} m")
        return replace(pose, yaw_deg=float(pose.yaw_deg) % 360.0)

    # -- static layer --------------------------------------------------------------------------------
    def background(self, pose: CameraPose) -> Background:
        key = (pose.x, pose.y, pose.z, pose.yaw_deg, pose.tilt_deg)
        bg = self._bg_cache.get(key)
        if bg is None:
            with _small_pages():
                bg = self._render_background(self.check_pose(pose))
            self._bg_cache[key] = bg
            if len(self._bg_cache) > 4:
                self._bg_cache.popitem(last=False)
        else:
            self._bg_cache.move_to_end(key)
        return bg

    def _cast(self, pose: CameraPose, dirs: np.ndarray) -> np.ndarray:
        """Terrain distance per ray of the (rows, cols, 3) grid, inf for sky; the smallest march step is
        about a cast pixel's footprint."""
        hc, wc = dirs.shape[:2]
        o = np.broadcast_to(pose.position, (hc * wc, 3))
        return self.world.terrain.raycast(o, dirs.reshape(-1, 3), FAR_M, rel_step=0.6 * self.cast_step / self.fi,
                                          abs_step=0.05).reshape(hc, wc)

    def _render_background(self, pose: CameraPose) -> Background:
        sc = scene_of(self.world)
        wi, hi, s = self.wi, self.hi, self.cast_step
        o = pose.position
        dirs = pixel_rays(pose, wi, hi, self.hfov_deg, step=s)
        hc, wc = dirs.shape[:2]
        t = self._cast(pose, dirs)
        sky = ~np.isfinite(t)
        tf = np.where(sky, FAR_M, t)
        if s > 1:
            # Scaling up across a silhouette would blend near and far depths into a bright seam of
            # haze; pull the far side of each depth edge between surfaces to the near depth instead (the
            # near surface grows by at most one cast cell, which the scaling-up then softens). Edges
            # against the sky are left to the sky's own soft alpha.
            tmin = cv2.erode(tf.astype(np.float32), np.ones((3, 3), np.uint8)).astype(np.float64)
            edge = ~sky & (tf > 1.25 * tmin)
            tf = np.where(edge, tmin, tf)
        a = sky.astype(np.float64)
        if s > 1:
            a, tf = self._antialias_sky(pose, sky, tf, a)
        hit = o[None, None, :] + tf[..., None] * dirs
        # Per-pixel terms that vary smoothly are computed here on the cast grid, then scaled up:
        # final ground colour = texture x K + B (haze, sky, vignette folded in), with a detail pattern
        # of strength KD close up.
        e = np.sqrt(np.clip(dirs[..., 2], 0.0, 1.0))[..., None]
        skyc = SKY_HORIZON * (1 - e) + SKY_ZENITH * e
        glow = np.clip(dirs.reshape(-1, 3) @ sun_vector(), 0, 1).reshape(hc, wc, 1) ** 24
        skyc = skyc + glow * np.array([0.25, 0.22, 0.15])
        haze = 1.0 - np.exp(-tf / HAZE_DISTANCE_M)
        vig = self._vignette_cast(hc, wc)
        K = (1.0 - haze) * (1.0 - a) * vig
        B = (HAZE[None, None, :] * (haze * (1.0 - a))[..., None] + skyc * a[..., None]) * vig[..., None]
        KD = K * np.clip(1.0 - tf * (4.0 / self.fi), 0.0, 1.0)
        # The ground texture is uint8: fold its 1/255 into the gains, K in three channels (same-shape
        # arithmetic beats numpy broadcasting several-fold). Texel coordinates as one two-channel
        # map, which cv2.remap takes as is (splitting a four-channel full-size image costs more than
        # scaling it up).
        large = hi * wi > 400_000
        gm = np.dstack([(hit[..., 0] - sc.x0) / TEXEL_M, (hit[..., 1] - sc.y0) / TEXEL_M]).astype(np.float32)
        gt = (tf if large else np.dstack([tf, KD / 255.0])).astype(np.float32)
        g2 = np.dstack([K / 255.0] * 3).astype(np.float32)
        g3 = B.astype(np.float32)
        if s > 1:
            size = (wc * s, hc * s)
            gm, gt, g2, g3 = (np.ascontiguousarray(cv2.resize(g, size, interpolation=cv2.INTER_LINEAR)[:hi, :wi])
                              for g in (gm, gt, g2, g3))
        T, KD = (gt, None) if large else cv2.split(gt)
        K3, B = g2, g3

        ground = self._sample_ground(sc, gm, T)
        # Detail pattern close up (grain of the ground, needles of the crowns). It is fixed to the
        # image, not the world: the camera hovers while it senses, and a world-space lookup would cost
        # as much as the ground texture itself.
        # Large images leave the ground without it: two full-size passes for detail their 0.5 m
        # texture already has at the distances a full-HD view mostly shows.
        detail, detail3 = self._detail_screen(sc)
        if not large:
            KD *= detail - np.float32(1.0)
            K3 += cv2.merge([KD, KD, KD])
        depth = T
        ids, lut, n_drawn = self._draw_trees(pose, sc, T)
        if not n_drawn:
            colour = cv2.multiply(ground, K3, dtype=cv2.CV_32F)
            colour += B
        else:
            # lut entry 0 is "no tree"; entries are (r, g, b, depth), tree colours carry their own haze.
            # A tree pixel wins where it is nearer than the terrain. Colours are quantised to 8 bits as
            # the sprites always were (the detail pattern then varies them per pixel).
            rows = lut.shape[0] // LUT_W
            td = cv2.remap(np.ascontiguousarray(lut[:, 3].reshape(rows, LUT_W)), ids, None, cv2.INTER_NEAREST)
            front = cv2.compare(td, T, cv2.CMP_LT)
            # Gathered as 8-bit RGBA, the fastest remap (a quarter of the memory traffic of floats).
            rgba = np.zeros((lut.shape[0], 4), np.uint8)
            rgba[:, :3] = np.clip(lut[:, :3] * 255.0 + 0.5, 0, 255)
            c8 = cv2.cvtColor(cv2.remap(rgba.reshape(rows, LUT_W, 4), ids, None, cv2.INTER_NEAREST),
                              cv2.COLOR_RGBA2RGB)
            # Trees go into the texture and gain images, so that one full-size product makes both
            # ground and tree colours: a tree pixel is its colour x detail3, with no haze term added.
            cv2.copyTo(c8 if ground.dtype == np.uint8 else c8.astype(ground.dtype), front, ground)
            cv2.copyTo(detail3, front, K3)
            colour = cv2.multiply(ground, K3, dtype=cv2.CV_32F)
            cv2.add(colour, B, dst=colour, mask=cv2.bitwise_not(front))
            depth = cv2.min(T, td)
        return Background(colour, depth, pose, n_drawn)

    def _detail_screen(self, sc):
        """The detail pattern over the internal image, and a 3-channel copy with the vignette (and the
        1/255 of 8-bit tree colours) in it."""
        if getattr(self, "_detail", None) is None:
            reps = (-(-self.hi // 256), -(-self.wi // 256))
            d = np.ascontiguousarray(np.tile(sc.detail, reps)[:self.hi, :self.wi])
            dv = d * self._vignette_i[..., 0] * np.float32(1.0 / 255.0)
            self._detail = (d, cv2.merge([dv, dv, dv]))
        return self._detail

    def _antialias_sky(self, pose, sky, tf, a, n: int = 2):
        """Sky coverage of the cast cells on the skyline from n x n rays per cell, so that a skyline
        scaled up from the coarse grid is smooth instead of a staircase of cells."""
        hc, wc = sky.shape
        skyu = sky.astype(np.uint8)
        mixed = (cv2.dilate(skyu, np.ones((3, 3), np.uint8)) != cv2.erode(skyu, np.ones((3, 3), np.uint8)))
        cj, ci = np.nonzero(mixed)
        if cj.size == 0:
            return a, tf
        s = self.cast_step
        off = (np.arange(n) + 0.5) * (s / n)
        ou, ov = np.meshgrid(off, off)
        u = (ci[:, None] * s + ou.ravel()[None, :]) - self.wi / 2
        v = (cj[:, None] * s + ov.ravel()[None, :]) - self.hi / 2
        b = pose.basis()
        d = (u[..., None] * b[0] + v[..., None] * b[1]) / self.fi + b[2]
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        t = self.world.terrain.raycast(np.broadcast_to(pose.position, (d.size // 3, 3)), d.reshape(-1, 3), FAR_M,
                                       rel_step=0.6 / self.fi, abs_step=0.05).reshape(cj.size, n * n)
        hit = np.isfinite(t)
        cover = hit.mean(axis=1)
        a = a.copy()
        tf = tf.copy()
        a[cj, ci] = 1.0 - cover
        some = cover > 0
        tsum = np.where(hit, t, 0.0).sum(axis=1)
        tf[cj[some], ci[some]] = tsum[some] / hit.sum(axis=1)[some]
        return a, tf

    def _vignette_cast(self, hc, wc) -> np.ndarray:
        s = self.cast_step
        u = (np.arange(wc) + 0.5) * s - self.wi / 2
        v = (np.arange(hc) + 0.5) * s - self.hi / 2
        r2 = (u[None, :] ** 2 + v[:, None] ** 2) / (self.wi / 2) ** 2
        return 1.0 - 0.12 * r2

    def _sample_ground(self, sc, MXY, T) -> np.ndarray:
        """Ground colour (0..255, uint8 or float) at texel coordinates (a two-channel map, scaled in
        place); mip level by pixel footprint (distance / focal length), blended between the two
        nearest levels per pixel on small images, one level for the whole view on large ones."""
        n_lv = len(sc.levels)

        def level_of(t):
            return np.clip(np.log2(np.maximum(t / self.fi, 1e-6) * (1.0 / TEXEL_M)), 0, n_lv - 1.001)
        if T.size > 400_000:
            # Large images: the footprint of the view's nearer part; the far part is hazed and the
            # texture's noise there reads as forest.
            level = int(np.clip(np.floor(np.percentile(level_of(T[::8, ::8]), 30) + 0.5), 0, n_lv - 1))
            if level:
                scale = np.float32(1.0 / (2 ** level))
                MXY *= scale
                MXY += 0.5 * scale - 0.5
            # Four-channel texture: OpenCV's remap has a vector path for it, twice as fast as three.
            g = cv2.remap(sc.rgba_level(level), MXY, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            return cv2.cvtColor(g, cv2.COLOR_RGBA2RGB)
        MX, MY = MXY[..., 0], MXY[..., 1]
        lv = level_of(T)
        lo = lv.astype(np.int32)
        frac = (lv - lo)[..., None]
        out = np.empty(MX.shape + (3,), np.float32)
        for level in np.unique(lo):
            m = lo == level
            mx, my = MX[m], MY[m]
            a = self._remap_level(sc, level, mx, my)
            b = self._remap_level(sc, min(level + 1, n_lv - 1), mx, my)
            out[m] = a + (b - a) * frac[m]
        return out

    @staticmethod
    def _remap_level(sc, level, mx, my) -> np.ndarray:
        scale = 1.0 / (2 ** level)
        # pyrDown halves about the texel centre grid: x_l = (x_0 + 0.5) / 2 - 0.5.
        mxl = (mx + 0.5) * scale - 0.5
        myl = (my + 0.5) * scale - 0.5
        return remap_points(sc.levels[level], mxl, myl).astype(np.float32)

    TIERS = 4

    def _draw_trees(self, pose: CameraPose, sc, T):
        """Tree sprites in painter's order into an id image (3 ids per tree: crown, lit side, trunk);
        returns ids, colour and depth look-up tables (index 0 = no tree) and how many were drawn."""
        f = self.world.forest
        hi, wi = T.shape
        # Ids as (x, y) into a look-up image, int16 pairs: cv2.remap then gathers colours and depths in
        # one pass each (numpy's take converts every index to int64 first). 0 is "no tree".
        ids = np.zeros((hi, wi, 2), np.int16)
        none = (ids, None, 0)
        if len(f) == 0:
            return none
        b = pose.basis()
        o = pose.position
        mid = np.stack([f.x, f.y, f.z + 0.5 * f.height], 1) - o
        cz = mid @ b[2]
        dist = np.linalg.norm(mid, axis=1)
        cx, cy = mid @ b[0], mid @ b[1]
        ext = np.maximum(f.crown_radius, 0.5 * f.height)
        size_px = self.fi * f.crown_radius / np.maximum(dist, 1e-3)
        cand = ((cz > 0.5) & (np.abs(cx) < cz * (wi / 2 / self.fi) + ext)
                & (np.abs(cy) < cz * (hi / 2 / self.fi) + ext)
                & (dist < self.tree_range_m) & (size_px > 0.7) & (dist > 1.5))
        k = np.nonzero(cand)[0]
        if k.size == 0:
            return none
        n = k.size
        K, NT = 12, self.TIERS
        ang = 2 * np.pi * np.arange(K) / K
        # Horizontal frame per tree: e_f away from the camera, e_r to its right.
        hx, hy = f.x[k] - o[0], f.y[k] - o[1]
        hn = np.maximum(np.hypot(hx, hy), 1e-6)
        ef = np.stack([hx / hn, hy / hn], 1)
        er = np.stack([ef[:, 1], -ef[:, 0]], 1)
        R = f.crown_radius[k]
        zb = f.z[k] + f.crown_base[k]
        za = f.z[k] + f.height[k]
        cxy = np.stack([f.x[k], f.y[k]], 1)
        ring_dir = (np.cos(ang)[None, :, None] * er[:, None, :] + np.sin(ang)[None, :, None] * ef[:, None, :])
        ring = np.concatenate([cxy[:, None, :] + R[:, None, None] * ring_dir,
                               np.broadcast_to(zb[:, None, None], (n, K, 1))], 2)
        # Tiers of branches on the silhouette: outer tips on the cone line, inner notches below them.
        s_out = np.arange(1, NT) / NT
        side_s = np.stack([s_out, s_out + 0.35 / NT], 1).ravel()            # (2 (NT - 1),)
        side_r = np.stack([s_out, (s_out - 0.45 / NT)], 1).ravel()
        side_z = za[:, None] - side_s[None, :] * (za - zb)[:, None]
        right = np.concatenate([cxy[:, None, :] + (R[:, None] * side_r[None, :])[..., None] * er[:, None, :],
                                side_z[..., None]], 2)
        left = np.concatenate([cxy[:, None, :] - (R[:, None] * side_r[None, :])[..., None] * er[:, None, :],
                               side_z[..., None]], 2)
        apex = np.stack([f.x[k], f.y[k], za], 1)
        ground = np.stack([f.x[k], f.y[k], f.z[k] - 0.3], 1)
        base = np.stack([f.x[k], f.y[k], zb], 1)
        m = 2 * (NT - 1)
        pts = np.concatenate([ring, right, left, apex[:, None], ground[:, None], base[:, None]], 1)
        cam = (pts - o) @ b.T
        zc = np.maximum(cam[..., 2], 0.05)
        uv = np.stack([wi / 2 + self.fi * cam[..., 0] / zc, hi / 2 + self.fi * cam[..., 1] / zc], -1)
        bad = (cam[..., 2] <= 0.05).any(1)
        ring_uv = uv[:, :K]
        right_uv = uv[:, K:K + m]
        left_uv = uv[:, K + m:K + 2 * m]
        apex_uv, ground_uv, base_uv = uv[:, K + 2 * m], uv[:, K + 2 * m + 1], uv[:, K + 2 * m + 2]
        # Occlusion culling against the terrain depth: skip trees whose apex, base and front are hidden.
        front_d = dist[k] - R

        def terrain_at(p):
            u = np.clip(p[:, 0].astype(np.int64), 0, wi - 1)
            v = np.clip(p[:, 1].astype(np.int64), 0, hi - 1)
            return T[v, u]
        on_img = (apex_uv[:, 0] >= 0) & (apex_uv[:, 0] < wi) & (apex_uv[:, 1] >= 0) & (base_uv[:, 1] < hi)
        hidden = on_img & (terrain_at(apex_uv) < front_d) & (terrain_at(base_uv) < front_d)
        hidden &= terrain_at(ring_uv[:, 9]) < front_d
        keep = ~bad & ~hidden
        s = sun_vector()
        lit = (ring_dir @ s[:2]) > 0.1
        elev = np.degrees(np.arctan2(o[2] - zb, hn))
        overhead = elev > 90.0 - np.degrees(np.arctan2(R, za - zb))
        camera_above = o[2] > zb
        near_arc = np.array([0, 11, 10, 9, 8, 7, 6])
        far_arc = np.array([0, 1, 2, 3, 4, 5, 6])
        SH = 4.0  # cv2 sub-pixel bits = 2
        arc_near = ring_uv[:, near_arc]
        arc_far = ring_uv[:, far_arc]
        # Silhouette: apex, right tiers down, rim arc, left tiers up (the left list runs apex -> base).
        side_near = np.concatenate([apex_uv[:, None], right_uv, arc_near, left_uv[:, ::-1]], 1)
        side_far = np.concatenate([apex_uv[:, None], right_uv, arc_far, left_uv[:, ::-1]], 1)
        sil = np.where(camera_above[:, None, None], side_near, side_far)
        sil = (sil * SH).astype(np.int32)
        top = (ring_uv * SH).astype(np.int32)
        # Lit side: the sun-facing run of the near rim, a fan from the apex (padded by repeats).
        lit_near = lit[:, near_arc]
        first = np.argmax(lit_near, 1)
        last = 6 - np.argmax(lit_near[:, ::-1], 1)
        run = np.clip(first[:, None] + np.arange(7)[None], 0, None)
        run = np.minimum(run, last[:, None])
        lit_poly = np.concatenate([apex_uv[:, None], np.take_along_axis(arc_near, run[..., None], 1)], 1)
        lit_poly = (lit_poly * SH).astype(np.int32)
        has_lit = lit_near.sum(1) >= 2
        top_lit = np.concatenate([ring_uv[:, :1] * 0 + apex_uv[:, None],
                                  np.where(lit[..., None], ring_uv, apex_uv[:, None])], 1)
        top_lit = (top_lit * SH).astype(np.int32)
        thick = np.maximum(1, np.round(2 * self.fi * f.trunk_radius[k] / dist[k])).astype(int).tolist()
        trunk = (size_px[k] > 1.5) & ~overhead
        g0 = (ground_uv * SH).astype(np.int64).tolist()
        g1 = (base_uv * SH).astype(np.int64).tolist()
        code = [(i % LUT_W, i // LUT_W) for i in range(1, 3 * n + 1)]
        for j in np.argsort(-dist[k]).tolist():
            if not keep[j]:
                continue
            tid = 3 * j
            if trunk[j]:
                cv2.line(ids, g0[j], g1[j], code[tid + 2], thick[j], cv2.LINE_8, 2)
            if overhead[j]:
                cv2.fillPoly(ids, [top[j]], code[tid], cv2.LINE_8, 2)
                cv2.fillPoly(ids, [top_lit[j]], code[tid + 1], cv2.LINE_8, 2)
            else:
                cv2.fillPoly(ids, [sil[j]], code[tid], cv2.LINE_8, 2)
                if has_lit[j]:
                    cv2.fillPoly(ids, [lit_poly[j]], code[tid + 1], cv2.LINE_8, 2)
        haze = (1.0 - np.exp(-(dist[k] - 0.5 * R) / HAZE_DISTANCE_M))[:, None]
        rgb = sc.tree_rgb[k]
        lut = np.zeros((-(-(3 * n + 1) // LUT_W) * LUT_W, 4), np.float32)
        lut[0, 3] = np.inf
        e = 3 * n + 1
        lut[1:e:3, :3] = rgb * 0.75
        lut[2:e:3, :3] = rgb * 1.6
        lut[3:e:3, :3] = np.array([0.19, 0.13, 0.08], np.float32)
        for i in (1, 2, 3):
            lut[i:e:3, :3] = lut[i:e:3, :3] * (1.0 - haze) + HAZE * haze
        lut[1:e, 3] = np.repeat(dist[k] - 0.5 * R, 3)
        return ids, lut, int(keep.sum())

    # -- per frame -----------------------------------------------------------------------------------
    def fire_truth(self, pose: CameraPose):
        key = (pose.x, pose.y, pose.z, pose.yaw_deg, pose.tilt_deg)
        v = self._gt_cache.get(key)
        if v is None:
            v = self.world.fire_visibility(pose, self.width, self.height, self.hfov_deg)
            self._gt_cache[key] = v
            if len(self._gt_cache) > 16:
                self._gt_cache.popitem(last=False)
        return v

    def render(self, pose: CameraPose, t: float, seed: int | None = None, index: int = 0) -> Frame:
        """One frame from ``pose`` at simulated time ``t``; ``seed`` (default the camera's) drives the
        sensor noise, so the same (pose, t, seed) gives the same image."""
        with _small_pages():  # the first frame of a pose allocates its output layer and noise levels
            return self._render(pose, t, seed, index)

    def _render(self, pose: CameraPose, t: float, seed: int | None, index: int) -> Frame:
        bg = self.background(pose)
        seed = self.seed if seed is None else seed
        if bg.out_colour is None:
            self._make_output_layer(bg)
        fire = self._draw_fire(bg, t) if self.world.fire is not None else None
        if not self.degradation.none:
            img = bg.out_colour
            mask = np.zeros((self.height, self.width), bool)
            if fire is not None:
                (v0, v1, u0, u1), region, fl = fire
                img = img.copy()
                img[v0:v1, u0:u1] = region
                mask[v0:v1, u0:u1] = fl >= FLAME_PIXEL
            share = float(mask.mean())
            img = self._effects(img, t, share, seed)
        else:
            img, mask, share = self._fast_frame(bg, fire, t, seed)
        # Hover jitter: the small attitude wobble of a hovering vehicle, as a sub-pixel image shift.
        dyaw, dtilt = self._jitter(t)
        if self.jitter_deg > 0:
            du, dv = -self.f * math.radians(dyaw), self.f * math.radians(dtilt)
            M = np.float32([[1, 0, du], [0, 1, dv]])
            img = cv2.warpAffine(img, M, (self.width, self.height), flags=cv2.INTER_LINEAR,
                                 borderMode=cv2.BORDER_REPLICATE)
            if share > 0:
                mask = cv2.warpAffine(mask.astype(np.uint8), M, (self.width, self.height),
                                      flags=cv2.INTER_NEAREST) > 0
                share = float(mask.mean())
        gt = self.fire_truth(bg.pose)
        jp = replace(bg.pose, yaw_deg=(bg.pose.yaw_deg + dyaw) % 360.0,
                     tilt_deg=min(90.0, max(0.0, bg.pose.tilt_deg + dtilt)))
        return Frame(img, float(t), index, jp, float(pose.tilt_deg), float(pose.yaw_deg), share, gt.in_view,
                     gt.occluded, mask)

    def _make_output_layer(self, bg: Background) -> None:
        """The background at the output resolution, where each frame's fire and effects are drawn:
        colours averaged, depth min-pooled (a tree in front hides what is behind in the whole pixel)."""
        if self.ss == 1:
            bg.out_colour, bg.out_depth = bg.colour, bg.depth
            return
        s = self.ss
        bg.out_colour = cv2.resize(bg.colour, (self.width, self.height), interpolation=cv2.INTER_AREA)
        bg.out_depth = np.ascontiguousarray(bg.depth.reshape(self.height, s, self.width, s).min(axis=(1, 3)))

    def _fast_frame(self, bg: Background, fire, t: float, seed: int):
        """Full-resolution frames without degradation: noise and fire written straight into the
        output, no full-size copies of the background."""
        rng = self._frame_rng(seed, t)
        mask = np.zeros((self.height, self.width), bool)
        share = 0.0
        if fire is not None:
            (v0, v1, u0, u1), region, fl = fire
            mask[v0:v1, u0:u1] = fl >= FLAME_PIXEL
            share = float(mask.mean())
        gain = self._gain(t, share)
        noise, sign = self._noise(rng, signed=False)
        if bg.sigma is None:
            bg.sigma = self._sigma(bg.out_colour, self.degradation.noise)
        out = cv2.multiply(noise, bg.sigma, scale=sign)
        out += bg.out_colour
        if fire is not None:
            # The fire's pixels get the background's noise level: cheaper than a second noise model,
            # and shot noise is small against flames this bright.
            region -= bg.out_colour[v0:v1, u0:u1]
            out[v0:v1, u0:u1] += region
        return cv2.convertScaleAbs(out, alpha=255.0 * gain), mask, share

    def render_window(self, pose: CameraPose, t0: float, n: int = 33, seed: int | None = None) -> list[Frame]:
        """The ``n`` frames of one sensing window starting at ``t0``, ``1 / fps`` apart."""
        if n < 1:
            raise ValueError(f"a window needs at least 1 frame, got {n}")
        return [self.render(pose, t0 + i / self.fps, seed, i) for i in range(n)]

    def _jitter(self, t: float) -> tuple[float, float]:
        a = self.jitter_deg / 1.6
        w = np.sin(2 * np.pi * self._jitter_f * t + self._jitter_p).sum(axis=1) * a
        return float(w[0]), float(w[1])

    def _project_particles(self, parts, pose):
        b = pose.basis()
        rel = parts.centres - pose.position
        cam = rel @ b.T
        z = cam[:, 2]
        ok = z > 0.5
        zs = np.where(ok, z, 1.0)
        u = self.width / 2 + self.f * cam[:, 0] / zs
        v = self.height / 2 + self.f * cam[:, 1] / zs
        return (u[ok], v[ok], self.f * parts.sigma_h[ok] / zs[ok], self.f * parts.sigma_v[ok] / zs[ok],
                np.linalg.norm(rel, axis=1)[ok], parts.rgb[ok], parts.strength[ok])

    def _draw_fire(self, bg: Background, t: float):
        """Flames then smoke over the background, inside the fire's bounding box.

        Returns ((v0, v1, u0, u1), composited region, flame share of each pixel's colour) at the
        internal resolution, or None when no part of the fire is in front of the camera.

        Each layer is emission-absorption: optical depth tau = sum of the particles' Gaussian densities,
        alpha = 1 - exp(-tau), colour = density-weighted particle colour, depth = density-weighted
        particle distance. Separable Gaussians make every sum one matrix product on a grid of at most
        ~128 cells over the box, depth-tested there against the min-pooled depth buffer (so a tree in
        front hides the fire behind it), then scaled up to the box as (transmittance, added colour).
        """
        fire = self.world.fire
        hi, wi = bg.out_depth.shape
        layers = []
        for parts, is_flame in ((fire.flames(t), True), (fire.smoke(t), False)):
            p = self._project_particles(parts, bg.pose)
            if p[0].size:
                layers.append((p, is_flame))
        if not layers:
            return None
        boxes = []
        for p, _ in layers:
            boxes.append((max(0, int(np.min(p[0] - 3 * p[2]))), min(wi, int(np.max(p[0] + 3 * p[2])) + 1),
                          max(0, int(np.min(p[1] - 3 * p[3]))), min(hi, int(np.max(p[1] + 3 * p[3])) + 1)))
        boxes = [bx if bx[0] < bx[1] and bx[2] < bx[3] else None for bx in boxes]
        # The smoke grid's cell is a power of two aligned to the image, so that its depth test can use
        # a min-pooled depth buffer made once per pose and cell size.
        qs = [None] * len(boxes)
        for i, ((_, is_flame), bx) in enumerate(zip(layers, boxes)):
            if bx is None:
                continue
            q = max(1, int(math.ceil(max(bx[1] - bx[0], bx[3] - bx[2]) / 128)))
            if not is_flame:
                q = 1 << (q - 1).bit_length()
                bx = ((bx[0] // q) * q, bx[1], (bx[2] // q) * q, bx[3])
                boxes[i] = bx
            qs[i] = q
        live = [bx for bx in boxes if bx is not None]
        if not live:
            return None
        u0, u1 = min(bx[0] for bx in live), max(bx[1] for bx in live)
        v0, v1 = min(bx[2] for bx in live), max(bx[3] for bx in live)
        region = bg.out_colour[v0:v1, u0:u1].copy()
        flame = np.zeros((v1 - v0, u1 - u0), np.float32)
        for ((u, v, su, sv, dist, rgb, strength), is_flame), box, q in zip(layers, boxes, qs):
            if box is None:
                continue
            lu0, lu1, lv0, lv1 = box
            bw, bh = lu1 - lu0, lv1 - lv0
            # Each layer on its own grid of at most ~128 cells over its box (flames stay sharp when
            # the plume is large), never finer than an output pixel.
            lw, lh = -(-bw // q), -(-bh // q)
            xs = lu0 + (np.arange(lw) + 0.5) * q
            ys = lv0 + (np.arange(lh) + 0.5) * q
            sub = (slice(lv0 - v0, lv1 - v0), slice(lu0 - u0, lu1 - u0))
            vig = cv2.resize(np.ascontiguousarray(self._vignette[lv0:lv1:q, lu0:lu1:q, 0]), (lw, lh))
            # Widen sub-cell blobs to the cell so that they are sampled, not missed.
            su = np.sqrt(su ** 2 + 0.25 * q * q)
            sv = np.sqrt(sv ** 2 + 0.25 * q * q)
            gx = np.exp(-0.5 * ((xs[None, :] - u[:, None]) / su[:, None]) ** 2).astype(np.float32)
            gy = np.exp(-0.5 * ((ys[None, :] - v[:, None]) / sv[:, None]) ** 2).astype(np.float32)
            dens = (strength * (1.0 if is_flame else 1.0)).astype(np.float32)
            # One product for the five maps: r, g, b (density-weighted), density, density x distance.
            wts = np.concatenate([rgb, np.ones((len(u), 1)), dist[:, None]], 1).astype(np.float32) * dens[:, None]
            wy = (wts[:, :, None] * gy[:, None, :]).reshape(len(u), 5 * lh)
            stack = _small_matmul(wy.T, gx).reshape(5, lh, lw)
            tau = stack[3]
            inv = 1.0 / np.maximum(tau, 1e-6)
            d = stack[4] * inv
            alpha = 1.0 - np.exp(-tau)
            col = np.moveaxis(stack[:3], 0, -1) * (inv * alpha)[..., None] * vig[..., None]
            if is_flame:
                # Flames: occlusion per pixel at full resolution, so trees cut them sharply.
                col *= 1.6  # emission: brighter than any lit surface, saturating to yellow-white
                grid = np.dstack([col, alpha, d])
                if q > 1:
                    grid = cv2.resize(grid, (lw * q, lh * q), interpolation=cv2.INTER_LINEAR)
                grid = grid[:bh, :bw]
                occ = bg.out_depth[lv0:lv1, lu0:lu1] - grid[..., 4]
                occ *= 1.0 / 3.0
                occ += 1.0
                np.clip(occ, 0.0, 1.0, out=occ)
                a = grid[..., 3] * occ
                r = region[sub]
                ta = 1.0 - a
                r *= cv2.merge([ta, ta, ta])
                r += grid[..., :3] * cv2.merge([occ, occ, occ])
                flame[sub] = a
            else:
                # Smoke: soft, occluded per grid cell against the min-pooled depth buffer.
                depth = self._pooled_depth(bg, q)[lv0 // q:lv0 // q + lh, lu0 // q:lu0 // q + lw]
                occ = np.clip((depth - d) * (1.0 / 6.0) + 1.0, 0.0, 1.0)
                grid = np.dstack([col * occ[..., None], 1.0 - alpha * occ])
                if q > 1:
                    grid = cv2.resize(grid, (lw * q, lh * q), interpolation=cv2.INTER_LINEAR)
                grid = grid[:bh, :bw]
                r = region[sub]
                tr = np.ascontiguousarray(grid[..., 3])
                r *= cv2.merge([tr, tr, tr])
                r += grid[..., :3]
                flame[sub] *= tr
        return (v0, v1, u0, u1), region, flame

    def _pooled_depth(self, bg: Background, q: int) -> np.ndarray:
        pooled = bg.__dict__.setdefault("pooled", {})
        if q not in pooled:
            d = bg.out_depth
            h, w = d.shape
            ph, pw = -(-h // q), -(-w // q)
            # Rows first, then columns, as q element-wise minima of strided views: numpy's min over
            # the block axes of a reshape runs element by element (10..20x slower at full HD). Only
            # the partial last block is padded, not a full-size copy.
            rows = np.full((ph, pw * q), FAR_M, np.float32)
            for i in range(q):
                r = d[i::q]
                np.minimum(rows[:len(r), :w], r, out=rows[:len(r), :w])
            out = rows[:, 0::q].copy()
            for i in range(1, q):
                np.minimum(out, rows[:, i::q], out=out)
            pooled[q] = out
        return pooled[q]

    def _frame_rng(self, seed: int, t: float) -> np.random.Generator:
        return np.random.default_rng([seed, int(round(t * 1e6)) & 0x7FFFFFFF, 17])

    def _gain(self, t: float, share: float) -> float:
        # Auto exposure drifts a little and pulls down when the bright fire fills the view.
        gain = (1.0 + 0.035 * math.sin(2 * math.pi * 0.21 * t + self.seed)) / (1.0 + 0.6 * share)
        return gain * 2.0 ** self.degradation.exposure_ev

    def _effects(self, img: np.ndarray, t: float, share: float, seed: int) -> np.ndarray:
        deg = self.degradation
        rng = self._frame_rng(seed, t)
        gain = self._gain(t, share)
        scale = self.width / 1920.0
        if deg.blur_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), max(0.3, deg.blur_px * scale))
        if deg.motion_blur_px > 0:
            L = max(2, int(round(deg.motion_blur_px * scale)))
            k = np.zeros((L, L), np.float32)
            k[L // 2, :] = 1.0 / L
            img = cv2.filter2D(img, -1, k)
        if deg.glare > 0:
            yy, xx = np.mgrid[0:self.height, 0:self.width].astype(np.float32)
            r = np.hypot(xx - self.width * 0.82, yy + self.height * 0.1) / self.width
            veil = (deg.glare * (0.35 + 0.9 * np.exp(-r * 3.0)))[..., None]
            img = img * (1.0 - 0.55 * veil) + veil * np.array([1.0, 0.97, 0.9], np.float32)
        # Sensor noise: read noise plus shot noise that grows with the signal.
        noise = self._noise(rng)
        sigma = self._sigma(img, deg.noise / max(gain, 1e-3))
        noisy = noise * sigma
        noisy += img
        # convertScaleAbs saturates to 0..255; the abs only folds noise below black.
        return cv2.convertScaleAbs(noisy, alpha=255.0 * gain)

    def _sigma(self, img: np.ndarray, k: float = 1.0) -> np.ndarray:
        """Sensor noise level per pixel and channel, times k: read noise plus shot noise ~ sqrt(signal)."""
        sq = cv2.max(np.asarray(img, np.float32), 0.0)
        cv2.sqrt(sq, dst=sq)
        sq *= np.float32(0.018 * k)
        sq += np.float32(0.006 * k)
        return sq

    def _noise(self, rng, signed: bool = True):
        # Crops of a fixed bank of noise at a random offset and sign: drawing 6M normals per frame
        # would cost more than the rest of a full-HD frame.
        if self._noise_bank is None:
            bank_rng = np.random.default_rng([self.seed, 19])
            self._noise_bank = bank_rng.standard_normal((self.height + 32, self.width + 32, 3), dtype=np.float32)
        dx, dy = rng.integers(0, 32, 2)
        n = self._noise_bank[dy:dy + self.height, dx:dx + self.width]
        sign = 1.0 if rng.random() < 0.5 else -1.0
        if not signed:  # the caller folds the sign into its product: no negated full-size copy
            return n, sign
        return n if sign > 0 else -n
