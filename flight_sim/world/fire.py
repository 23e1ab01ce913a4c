"""The fire: flames over a burning patch of forest and a smoke plume that drifts with the wind.

Its state is a deterministic function of the simulated time t and the fire's seed, so every camera
(and every process) sees the same fire at the same t. Flames flicker at a few hertz so that
consecutive frames at 11 FPS differ; the plume rises and bends with a slowly veering wind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Particles:
    """Soft blobs for the renderer: world centres, horizontal and vertical extents (1-sigma, metres),
    linear RGB in [0, 1] and strength (emission for flames, opacity for smoke)."""
    centres: np.ndarray
    sigma_h: np.ndarray
    sigma_v: np.ndarray
    rgb: np.ndarray
    strength: np.ndarray


@dataclass
class Fire:
    site: int
    x: float
    y: float
    z: float
    height: float = 46.0                 # flames and smoke together (the paper's 46 m)
    radius: float = 8.0                  # burning patch
    seed: int = 0
    wind_heading_deg: float = 60.0       # direction the smoke drifts to (NED heading)
    wind_speed: float = 1.6
    _rng_cache: dict = field(default_factory=dict, repr=False)

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z])

    @property
    def flame_height(self) -> float:
        # Crown-fire flames reach above a ~20 m canopy; the rest of the 46 m is smoke.
        return 0.5 * self.height

    def _consts(self):
        if "c" not in self._rng_cache:
            rng = np.random.default_rng([self.seed, 31])
            n = 28
            r = self.radius * np.sqrt(rng.random(n)) * 0.85
            a = rng.random(n) * 2 * np.pi
            # Tongues near the middle of the patch burn tallest.
            tall = (1.0 - 0.5 * (r / self.radius) ** 2) * rng.uniform(0.35, 1.0, n)
            self._rng_cache["c"] = dict(
                fx=r * np.cos(a), fy=r * np.sin(a), fh=tall,
                ff1=rng.uniform(1.3, 3.7, n), ff2=rng.uniform(4.0, 7.5, n), fp1=rng.random(n) * 2 * np.pi,
                fp2=rng.random(n) * 2 * np.pi, fw=rng.uniform(0.7, 1.5, n),
                sphase=rng.random(48), sx=rng.normal(0, 1, 48), sy=rng.normal(0, 1, 48),
                sshade=rng.uniform(-0.08, 0.08, 48))
        return self._rng_cache["c"]

    def wind(self, t: float) -> np.ndarray:
        """Horizontal drift direction (unit ENU x, y) times speed at time t; veers +-17 deg over ~45 s."""
        h = math.radians(self.wind_heading_deg + 17.0 * math.sin(2 * math.pi * t / 45.0))
        s = self.wind_speed * (1.0 + 0.25 * math.sin(2 * math.pi * t / 17.0 + 1.0))
        return np.array([math.sin(h), math.cos(h)]) * s

    # Along each tongue, from its root to its tip: height fraction, width, colour, strength.
    _TONGUE = ((0.12, 1.00, (1.00, 0.86, 0.45), 1.00),
               (0.36, 0.78, (1.00, 0.66, 0.22), 0.95),
               (0.60, 0.52, (1.00, 0.45, 0.10), 0.85),
               (0.84, 0.30, (0.92, 0.30, 0.06), 0.70))

    def flames(self, t: float) -> Particles:
        c = self._consts()
        fh = self.flame_height
        flick = (1.0 + 0.22 * np.sin(2 * np.pi * c["ff1"] * t + c["fp1"])
                 + 0.14 * np.sin(2 * np.pi * c["ff2"] * t + c["fp2"]))
        h = fh * c["fh"] * flick
        lean = self.wind(t) * 0.8
        parts = []
        for frac, width, rgb, strength in self._TONGUE:
            # Tips flicker more than roots and lean with the wind.
            tip = frac ** 1.5
            sway = 0.6 * np.sin(2 * np.pi * c["ff2"] * t * 0.7 + c["fp1"]) * tip
            x = self.x + c["fx"] + lean[0] * tip * h / fh * 2.0 + sway
            y = self.y + c["fy"] + lean[1] * tip * h / fh * 2.0 + sway
            z = self.z + frac * h
            s = strength * (1.0 + (flick - 1.0) * (0.5 + tip))
            parts.append((np.stack([x, y, z], 1), c["fw"] * width, 0.16 * h, np.tile(rgb, (len(h), 1)), s))
        return Particles(*(np.concatenate([p[i] for p in parts]) for i in range(5)))

    def smoke(self, t: float) -> Particles:
        c = self._consts()
        life = 18.0
        age = np.mod(t / life + c["sphase"], 1.0)
        base = self.z + 0.75 * self.flame_height
        top = self.z + self.height
        w = self.wind(t)
        sigma = 2.5 + 8.0 * age
        z = base + (top - base - 0.8 * sigma) * np.sqrt(age)
        drift = age * life * 0.9
        x = self.x + w[0] * drift + c["sx"] * (1.0 + 3.0 * age)
        y = self.y + w[1] * drift + c["sy"] * (1.0 + 3.0 * age)
        opacity = 0.95 * np.clip(age / 0.06, 0, 1) * (1.0 - age) ** 0.7
        g = (0.30 + 0.28 * age + c["sshade"])[:, None]
        rgb = np.concatenate([g * 1.02, g * 0.98, g * 0.95], axis=1)
        return Particles(np.stack([x, y, z], axis=1), sigma, sigma * 0.85, rgb, opacity)

    def sample_points(self) -> np.ndarray:
        """Points inside the flame body, the ground truth of "the fire is seen" (static in t)."""
        r = self.radius * 0.55
        pts = [[self.x, self.y, self.z + f * self.flame_height] for f in (0.15, 0.35, 0.55, 0.75)]
        for f in (0.15, 0.4, 0.65):
            for k in range(8):
                a = 2 * np.pi * k / 8 + f
                pts.append([self.x + r * np.cos(a), self.y + r * np.sin(a), self.z + f * self.flame_height])
        return np.array(pts)
