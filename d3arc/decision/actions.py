"""The RC's action space: action ranges, candidate sampling within hardware limits and the geofence.

An RC action for robot r is (dx, dy, dz, dyaw, tilt): a position offset in the world frame (ENU metres),
a change of body yaw (degrees, clockwise positive as the NED heading) and the absolute gimbal tilt
(degrees below the horizon). The paper's camera-roll range [0, 90] deg is one-sided, so it is read as the
gimbal setpoint itself rather than a change of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from d3arc.config import Config

N_ACTION = 5
# Gimbal tilt the hardware can take: horizon to straight down (flight_sim conventions).
TILT_HARDWARE_DEG = (0.0, 90.0)


def heading_deg(angle):
    """Headings into [0, 360)."""
    return np.asarray(angle, dtype=np.float64) % 360.0


@dataclass(frozen=True)
class Bounds:
    """An axis-aligned box in the world frame (metres) the robots must stay inside: the geofence."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    @classmethod
    def world(cls, config: Config, margin_m: float = 0.0, floor_m: float = 0.0) -> "Bounds":
        """The world box shrunk by ``margin_m`` on every side; ``floor_m`` raises the lowest altitude."""
        w = config.world
        return cls((margin_m, margin_m, max(margin_m, floor_m)),
                   (w.size_x_m - margin_m, w.size_y_m - margin_m, w.size_z_m - margin_m))

    def clip(self, positions: np.ndarray) -> np.ndarray:
        return np.clip(positions, self.lo, self.hi)

    def excess(self, positions: np.ndarray) -> np.ndarray:
        """Per position, the summed distance (m) by which it lies outside the box on each axis."""
        p = np.atleast_2d(positions)
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        return (np.maximum(0.0, p - hi) + np.maximum(0.0, lo - p)).sum(axis=1)

    def contains(self, position) -> bool:
        p = np.asarray(position)
        return bool(np.all(p >= self.lo) and np.all(p <= self.hi))


@dataclass(frozen=True)
class ActionRanges:
    """Half-ranges of the axes (m) and of the yaw change (deg), and the tilt interval (deg).

    ``tilt_scale`` shrinks (< 1) the tilt interval towards the robot's current tilt, keeping the same
    share on either side of it, so that a narrower range means finer exploration around the current
    viewpoint; at 1 or more the whole [tilt_min, tilt_max] is drawn from.
    """

    axis_m: float
    yaw_deg: float
    tilt_min_deg: float
    tilt_max_deg: float
    tilt_scale: float = 1.0

    @classmethod
    def from_config(cls, config: Config) -> "ActionRanges":
        d = config.d3arc
        return cls(d.axis_range_m, d.body_rotation_range_deg, d.camera_tilt_min_deg, d.camera_tilt_max_deg)

    def scaled(self, scale: tuple[float, float, float]) -> "ActionRanges":
        """The ranges with the early-completion multipliers (axes, body rotation, tilt) applied."""
        return ActionRanges(self.axis_m * scale[0], min(180.0, self.yaw_deg * scale[1]), self.tilt_min_deg,
                            self.tilt_max_deg, self.tilt_scale * scale[2])

    def tilt_interval(self, current_tilt_deg: float) -> tuple[float, float]:
        lo, hi = self.tilt_min_deg, self.tilt_max_deg
        t = float(np.clip(current_tilt_deg, lo, hi))
        s = min(1.0, self.tilt_scale)
        return t - s * (t - lo), t + s * (hi - t)


@dataclass(frozen=True)
class CandidateSet:
    """N candidate actions for one robot, with what they lead to.

    ``actions`` (N x 5) are the executable actions: their targets already clipped to the geofence and the
    gimbal's hardware range. ``violation`` (N) is how far the action as drawn would have left those bounds
    (metres + degrees): P_constr's hardware term, zero for a candidate that needed no clipping.
    """

    actions: np.ndarray
    targets: np.ndarray
    headings_deg: np.ndarray
    violation: np.ndarray

    def __len__(self) -> int:
        return len(self.actions)

    def one(self, i: int) -> "CandidateSet":
        return CandidateSet(self.actions[i:i + 1], self.targets[i:i + 1], self.headings_deg[i:i + 1],
                            self.violation[i:i + 1])


def sample_candidates(rng: np.random.Generator, n: int, position_m, yaw_deg: float, tilt_deg: float,
                      ranges: ActionRanges, bounds: Bounds) -> CandidateSet:
    """N actions drawn independently and uniformly over the ranges, then clipped to the bounds."""
    pos = np.asarray(position_m, dtype=np.float64)
    offsets = rng.uniform(-ranges.axis_m, ranges.axis_m, size=(n, 3))
    dyaw = rng.uniform(-ranges.yaw_deg, ranges.yaw_deg, size=n)
    tlo, thi = ranges.tilt_interval(tilt_deg)
    tilt = rng.uniform(tlo, thi, size=n)
    return _bounded(pos, yaw_deg, offsets, dyaw, tilt, bounds)


def hover_candidate(position_m, yaw_deg: float, tilt_deg: float, bounds: Bounds) -> CandidateSet:
    """Hold position, heading and gimbal: the early-completion mechanism's hover."""
    pos = np.asarray(position_m, dtype=np.float64)
    return _bounded(pos, yaw_deg, np.zeros((1, 3)), np.zeros(1), np.array([float(tilt_deg)]), bounds)


def _bounded(pos, yaw_deg, offsets, dyaw, tilt, bounds: Bounds) -> CandidateSet:
    requested = pos + offsets
    targets = bounds.clip(requested)
    violation = bounds.excess(requested) + np.maximum(0.0, tilt - TILT_HARDWARE_DEG[1]) \
        + np.maximum(0.0, TILT_HARDWARE_DEG[0] - tilt)
    tilt = np.clip(tilt, *TILT_HARDWARE_DEG)
    actions = np.column_stack([targets - pos, dyaw, tilt])
    return CandidateSet(actions=actions, targets=targets, headings_deg=heading_deg(yaw_deg + dyaw),
                        violation=violation)
