"""Camera pose geometry shared by the world's ground truth and the camera renderer, and the samples
along rays that the terrain and the forest bound their ray casts with.

A camera pose is a world position (ENU metres), the body yaw as NED heading in degrees (0 = north,
clockwise) and the gimbal tilt below the horizon in degrees (0 = horizon, 90 = straight down). The
gimbal keeps the image horizontal (no roll), as a stabilised drone gimbal does.

Camera frame: x right, y down in the image, z forward (optical axis).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraPose:
    x: float
    y: float
    z: float
    yaw_deg: float = 0.0
    tilt_deg: float = 30.0

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z], np.float64)

    def basis(self) -> np.ndarray:
        """Rows: camera right, image down, forward, as ENU unit vectors."""
        return camera_basis(self.yaw_deg, self.tilt_deg)


def camera_basis(yaw_deg: float, tilt_deg: float) -> np.ndarray:
    psi, th = math.radians(yaw_deg), math.radians(tilt_deg)
    fwd = np.array([math.sin(psi) * math.cos(th), math.cos(psi) * math.cos(th), -math.sin(th)])
    right = np.array([math.cos(psi), -math.sin(psi), 0.0])
    down = np.cross(fwd, right)
    return np.stack([right, down, fwd])


def focal_px(width: int, hfov_deg: float) -> float:
    return 0.5 * width / math.tan(math.radians(hfov_deg) / 2)


def project(points: np.ndarray, pose: CameraPose, width: int, height: int, hfov_deg: float):
    """Pixel coordinates (u right, v down; pixel centres at .5) and depth along the axis of world points.

    Points behind the camera get depth <= 0; callers mask them.
    """
    p = np.asarray(points, np.float64).reshape(-1, 3) - pose.position
    cam = p @ pose.basis().T
    f = focal_px(width, hfov_deg)
    z = cam[:, 2]
    zs = np.where(z > 1e-9, z, 1e-9)
    u = width / 2 + f * cam[:, 0] / zs
    v = height / 2 + f * cam[:, 1] / zs
    return u, v, z


def pixel_rays(pose: CameraPose, width: int, height: int, hfov_deg: float, step: float = 1.0):
    """Unit ray directions (ENU) through the pixel centres of a width x height image, sampled every
    ``step`` pixels, as an array of shape (rows, cols, 3)."""
    f = focal_px(width, hfov_deg)
    us = (np.arange(0, width, step) + 0.5 * step) - width / 2
    vs = (np.arange(0, height, step) + 0.5 * step) - height / 2
    uu, vv = np.meshgrid(us / f, vs / f)
    b = pose.basis()
    d = uu[..., None] * b[0] + vv[..., None] * b[1] + b[2]
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def ray_samples(lengths: np.ndarray, step: float):
    """Distances ``s`` of points at most ``step`` apart from 0 to each length (what np.linspace(0, L,
    L // step + 2) gives per ray, for all rays at once), with ``ray`` the ray of each sample and
    ``first`` the index of each ray's first sample."""
    k = (lengths // step).astype(np.int64) + 2
    ray = np.repeat(np.arange(len(lengths)), k)
    first = np.cumsum(k) - k
    s = (np.arange(ray.size) - first[ray]) * (lengths / (k - 1))[ray]
    s[first + k - 1] = lengths
    return ray, first, s
