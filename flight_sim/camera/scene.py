"""What the camera precomputes once per world: the top-down ground texture with baked sun shading and
canopy, the per-tree colours, the sky and haze colours.

The ground texture is a mip pyramid so that distant ground is sampled at a texel size near the pixel
footprint (no shimmering). Built lazily and cached on the world object, shared by every camera.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

TEXEL_M = 0.5                       # ground texture resolution at level 0
SUN_AZIMUTH_DEG = 135.0             # NED heading of the sun (south-east): terrain relief reads well
SUN_ELEVATION_DEG = 42.0
SKY_ZENITH = np.array([0.30, 0.47, 0.78], np.float32)
SKY_HORIZON = np.array([0.74, 0.80, 0.86], np.float32)
HAZE = np.array([0.70, 0.75, 0.80], np.float32)
HAZE_DISTANCE_M = 700.0             # e-folding distance of the aerial perspective


def sun_vector() -> np.ndarray:
    az, el = math.radians(SUN_AZIMUTH_DEG), math.radians(SUN_ELEVATION_DEG)
    return np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])


class Scene:
    def __init__(self, world):
        self.world = world
        t = world.terrain
        self.x0, self.y0 = t.x0, t.y0
        nx = int(round((t.x1 - t.x0) / TEXEL_M)) + 1
        ny = int(round((t.y1 - t.y0) / TEXEL_M)) + 1
        rng = np.random.default_rng([world.seed, 71])
        self.tree_rgb = self._tree_colours(rng)
        planes, shade = self._ground(rng, nx, ny)
        # Shadows darken the ground they fall on; crowns are drawn over them; the sun shading then
        # covers everything, so that the forest on a shaded slope is shaded too.
        k = self._shadow_factor(nx, ny)
        base = cv2.merge([np.clip(pl * k * 255.0, 0, 255).astype(np.uint8) for pl in planes])
        del planes, k
        self._bake_canopy(base)
        base = cv2.merge([np.clip(pl * shade, 0, 255).astype(np.uint8) for pl in cv2.split(base)])
        del shade
        self.levels = [base]
        while min(self.levels[-1].shape[:2]) > 64 and len(self.levels) < 6:
            self.levels.append(cv2.pyrDown(self.levels[-1]))
        self.detail = self._detail_tile(rng)
        del self.world  # shared between equal worlds: keep no reference to one of them

    # -- ground --------------------------------------------------------------------------------------
    def _ground(self, rng, nx, ny) -> np.ndarray:
        t = self.world.terrain
        # Heights and normals at the texel grid (bilinear upsampling of the terrain grid).
        mx, my = np.meshgrid(np.arange(nx, dtype=np.float32) * (TEXEL_M / t.spacing),
                             np.arange(ny, dtype=np.float32) * (TEXEL_M / t.spacing))
        h = cv2.remap(t.heights, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        del mx, my
        gx = cv2.Sobel(h, cv2.CV_32F, 1, 0, ksize=3) / (8 * TEXEL_M)
        gy = cv2.Sobel(h, cv2.CV_32F, 0, 1, ksize=3) / (8 * TEXEL_M)
        sv = sun_vector().astype(np.float32)
        slope = cv2.magnitude(gx, gy)
        # Lambert term of the unit normal (-gx, -gy, 1) / |.| against the sun.
        lambert = np.clip((sv[2] - gx * sv[0] - gy * sv[1]) / np.sqrt(slope * slope + 1.0), 0, 1)
        del gx, gy
        rel = (h - t.h_min) / max(t.h_max - t.h_min, 1e-6)
        # Hollows are darker (sky occlusion): height below its 40 m neighbourhood average.
        k = int(40 / TEXEL_M) | 1
        small = cv2.resize(h, (nx // 8, ny // 8), interpolation=cv2.INTER_AREA)
        avg = cv2.resize(cv2.blur(small, (k // 8 | 1, k // 8 | 1)), (nx, ny), interpolation=cv2.INTER_LINEAR)
        shade = np.clip(1.0 + (h - avg) / 40.0, 0.75, 1.08) * (0.42 + 0.85 * lambert)
        del avg, lambert

        def noise(cell_m, amp):
            c = max(2, int(cell_m / TEXEL_M))
            kx, ky = nx // c + 3, ny // c + 3
            g = rng.random((ky, kx), dtype=np.float32)
            return amp * (cv2.resize(g, (kx * c, ky * c), interpolation=cv2.INTER_CUBIC)[c:c + ny, c:c + nx] - 0.5)

        mottling = 1.0 + noise(40, 0.5) + noise(12, 0.35) + noise(4, 0.25) + noise(1.5, 0.2)
        # Forest floor under the canopy, grass in meadows, rock and scree on steep slopes and summits.
        d = self._canopy_density(nx, ny)
        floor = (0.17, 0.20, 0.10)
        grass = (0.40, 0.45, 0.20)
        dry = (0.52, 0.47, 0.30)
        rock = (0.47, 0.45, 0.42)
        w_rock = np.clip((slope - 0.75) / 0.5, 0, 1) + np.clip((rel - 0.9) / 0.08, 0, 1) * 0.7
        w_rock = np.clip(w_rock + 0.3 * noise(25, 1.0), 0, 1)
        w_dry = np.clip(0.5 + noise(60, 1.6) + 0.4 * rel - 0.4, 0, 1)
        del slope, rel
        planes = []
        for c in range(3):
            open_ground = grass[c] + (dry[c] - grass[c]) * w_dry
            albedo = open_ground + (floor[c] - open_ground) * d
            albedo += (rock[c] - albedo) * w_rock
            albedo *= mottling
            planes.append(albedo.astype(np.float32))
        return planes, shade.astype(np.float32)

    def _shadow_factor(self, nx, ny) -> np.ndarray:
        """1 in the sun, 0.5 in a tree's shadow (cast away from the sun, softened)."""
        f = self.world.forest
        s = sun_vector()
        sh = -s[:2] / math.tan(math.radians(SUN_ELEVATION_DEG))
        sub = 4  # sub-texel precision of cv2 drawing (shift bits = 2)
        mask = np.zeros((ny, nx), np.uint8)
        H = f.height * 0.55 / TEXEL_M
        cx = ((f.x - self.x0) / TEXEL_M + sh[0] * H) * sub
        cy = ((f.y - self.y0) / TEXEL_M + sh[1] * H) * sub
        r = f.crown_radius / TEXEL_M * 0.95 * sub
        for x, y, rr in zip(cx.astype(int).tolist(), cy.astype(int).tolist(), r.astype(int).tolist()):
            cv2.circle(mask, (x, y), rr, 255, -1, cv2.LINE_AA, 2)
        return 1.0 - 0.5 * cv2.GaussianBlur(mask, (0, 0), 1.5).astype(np.float32) / 255.0

    def _canopy_density(self, nx, ny) -> np.ndarray:
        """Smoothed tree cover (0..1) on the texel grid: the forest floor under and between crowns."""
        f = self.world.forest
        c = 8
        dens = np.zeros((ny // c + 1, nx // c + 1), np.float32)
        i = ((f.x - self.x0) / (TEXEL_M * c)).astype(int)
        j = ((f.y - self.y0) / (TEXEL_M * c)).astype(int)
        ok = (i >= 0) & (i < dens.shape[1]) & (j >= 0) & (j < dens.shape[0])
        np.add.at(dens, (j[ok], i[ok]), 1.0)
        dens = cv2.GaussianBlur(dens, (0, 0), 2.0) * 4.0
        return np.clip(cv2.resize(dens, (nx, ny), interpolation=cv2.INTER_LINEAR), 0, 1)

    def _tree_colours(self, rng) -> np.ndarray:
        n = len(self.world.forest)
        base = np.array([0.10, 0.20, 0.09], np.float32)
        var = rng.normal(0, 1, (n, 3)).astype(np.float32) * np.array([0.018, 0.03, 0.015], np.float32)
        tone = rng.uniform(0.8, 1.25, (n, 1)).astype(np.float32)
        return np.clip(base * tone + var, 0.02, 0.6)

    def _bake_canopy(self, img: np.ndarray) -> None:
        """Crowns seen from above, for the trees too far to draw as sprites. Dark crowns with a small
        highlight: from afar they read as canopy, and under a tree sprite as the shade at its foot."""
        f = self.world.forest
        s = sun_vector()
        sub = 4  # sub-texel precision of cv2 drawing (shift bits = 2)
        cx = (f.x - self.x0) / TEXEL_M
        cy = (f.y - self.y0) / TEXEL_M
        r = f.crown_radius / TEXEL_M
        dark = np.clip(self.tree_rgb * 255 * 0.7, 0, 255).astype(int).tolist()
        lit = np.clip(self.tree_rgb * 255 * 1.15, 0, 255).astype(int).tolist()
        c0 = np.stack([cx * sub, cy * sub], 1).astype(int).tolist()
        c1 = np.stack([(cx + s[0] * 0.35 * r) * sub, (cy + s[1] * 0.35 * r) * sub], 1).astype(int).tolist()
        r0 = (0.7 * r * sub).astype(int).tolist()
        r1 = (0.35 * r * sub).astype(int).tolist()
        for i in range(len(f)):
            cv2.circle(img, c0[i], r0[i], dark[i], -1, cv2.LINE_AA, 2)
            cv2.circle(img, c1[i], r1[i], lit[i], -1, cv2.LINE_AA, 2)

    def _detail_tile(self, rng) -> np.ndarray:
        """A 256 x 256 tileable brightness pattern (about 1.0 mean) for close-up ground and crowns."""
        g = rng.random((64, 64), dtype=np.float32)
        g = np.tile(g, (3, 3))
        up = cv2.resize(g, (768, 768), interpolation=cv2.INTER_CUBIC)[256:512, 256:512]
        fine = rng.random((256, 256), dtype=np.float32)
        fine = cv2.GaussianBlur(np.tile(fine, (3, 3)), (0, 0), 0.8)[256:512, 256:512]
        return (0.78 + 0.28 * up + 0.22 * (fine - 0.5) * 2).astype(np.float32)

    def rgba_level(self, level: int) -> np.ndarray:
        """A mip level with a fourth (zero) channel, made on first use: remapping four-channel 8-bit
        images is about twice as fast as three-channel ones in OpenCV."""
        cache = self.__dict__.setdefault("_rgba", {})
        if level not in cache:
            cache[level] = cv2.cvtColor(self.levels[level], cv2.COLOR_RGB2RGBA)
        return cache[level]

    def level_for(self, footprint_m: float) -> int:
        lv = int(max(0, math.floor(math.log2(max(footprint_m, 1e-6) / TEXEL_M) + 0.5)))
        return min(lv, len(self.levels) - 1)


def scene_of(world) -> Scene:
    """The world's scene, built on first use. Kept on the terrain object and keyed by the forest, so
    the missions of one world seed (which share the terrain and differ only by the burnt patch) share
    scenes when their forests are equal."""
    sc = getattr(world, "_camera_scene", None)
    if sc is not None:
        return sc
    f = world.forest
    key = (len(f), float(f.x.sum()), float(f.y.sum()), world.seed)
    cache = world.terrain.__dict__.setdefault("_camera_scenes", {})
    sc = cache.get(key)
    if sc is None:
        sc = Scene(world)
        if len(cache) >= 4:
            cache.pop(next(iter(cache)))
        cache[key] = sc
    world._camera_scene = sc
    return sc
