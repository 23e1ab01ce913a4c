"""The coverage-efficiency mechanism (@RC): the region history h_{cr,k} and the area-prioritization penalty.

The world is cut into cubes of ``crs`` metres (60 m) aligned with the world origin; a region is the
integer index (i, j, l) of a cube. A visit is recorded when a robot reports the SCS of a window it
sensed inside that cube.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

Region = tuple[int, int, int]


class Category(str, Enum):
    UNEXPLORED = "unexplored"
    UNINFORMATIVE = "uninformative"
    PROMISING = "promising"


@dataclass
class RegionRecord:
    visits: int = 0
    eta_max: float = 0.0


class RegionHistory:
    """h_{cr,k}: per visited cube, the number of visits vs and the maximum SCS eta_max seen there."""

    def __init__(self, region_size_m: float, origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)):
        if region_size_m <= 0:
            raise ValueError("region size must be positive")
        self.size = float(region_size_m)
        self.origin = np.asarray(origin_m, dtype=np.float64)
        self._records: dict[Region, RegionRecord] = {}

    def region_of(self, position_m) -> Region:
        idx = np.floor((np.asarray(position_m, dtype=np.float64) - self.origin) / self.size).astype(int)
        return int(idx[0]), int(idx[1]), int(idx[2])

    def regions_of(self, positions_m: np.ndarray) -> np.ndarray:
        """Region indices of many positions, one row (i, j, l) per position."""
        return np.floor((np.asarray(positions_m, dtype=np.float64) - self.origin) / self.size).astype(int)

    def visit(self, position_m, eta: float) -> Region:
        region = self.region_of(position_m)
        rec = self._records.setdefault(region, RegionRecord())
        rec.visits += 1
        rec.eta_max = max(rec.eta_max, float(eta))
        return region

    def record(self, region: Region) -> RegionRecord | None:
        return self._records.get(region)

    def category(self, region: Region) -> Category:
        rec = self._records.get(region)
        if rec is None:
            return Category.UNEXPLORED
        return Category.PROMISING if rec.eta_max > 0 else Category.UNINFORMATIVE

    def penalty(self, region: Region, eta_min: float, rho: float) -> float:
        """AP_{cr,r}(k): 1 unexplored; vs * rho uninformative; max(0, eta_min - eta_max) promising."""
        rec = self._records.get(region)
        if rec is None:
            return 1.0
        if rec.eta_max <= 0:
            return rec.visits * rho
        return max(0.0, eta_min - rec.eta_max)

    def penalties(self, positions_m: np.ndarray, eta_min: float, rho: float) -> np.ndarray:
        """AP of the regions that N candidate target positions (N x 3) would reach."""
        cache: dict[Region, float] = {}
        out = np.empty(len(positions_m))
        for n, row in enumerate(self.regions_of(positions_m)):
            region = (int(row[0]), int(row[1]), int(row[2]))
            if region not in cache:
                cache[region] = self.penalty(region, eta_min, rho)
            out[n] = cache[region]
        return out

    def snapshot(self) -> list[dict]:
        """The history in a stable order, for logging."""
        return [{"region": list(r), "visits": rec.visits, "eta_max": rec.eta_max}
                for r, rec in sorted(self._records.items())]

    def __len__(self) -> int:
        return len(self._records)
