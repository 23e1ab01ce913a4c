"""The adaptive early mission completion mechanism (@RC), line by line as the paper's listing.

One :class:`EarlyCompletion` per robot. At each timestep where robot r is ready, :meth:`step` is given
eta_{k-1,r} (the SCS r reported for its last window) and says whether r hovers, whether the mission is
complete, and the multipliers of r's action ranges.

Reading of the listing's range updates: the listing writes a / fv_a and a + fv_a, while the text and the
configuration table call fv = [3, 10, 10] % a *decrease factor* that "reduces the ranges by a fixed
value" and then "expands them using the same value". Taken literally, a / 0.03 would multiply the axes
range by 33 on the decrease line, so the update is read as a relative change: decrease a <- a * (1 - fv_a),
increase a <- a * (1 + fv_a), compounding over consecutive timesteps, reset to the scenario's ranges.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence


@dataclass(frozen=True)
class EarlyStep:
    hover: bool
    complete: bool
    scale: tuple[float, float, float]   # multipliers of (axes, body rotation, gimbal tilt) ranges
    branch: str                          # "reliable", "intermediate-decrease", "intermediate-increase", "reset"


class EarlyCompletion:
    def __init__(self, eta_min: float, eta_int: float, esp: int, c_thr: int, fv: Sequence[float]):
        if len(fv) != 3:
            raise ValueError("fv needs one factor per range: axes, body rotation, gimbal tilt")
        self.eta_min, self.eta_int, self.esp, self.c_thr = eta_min, eta_int, esp, c_thr
        self.fv = tuple(float(f) for f in fv)
        self.c_stop = 0
        self.c_low = 0
        self.scale = (1.0, 1.0, 1.0)

    @classmethod
    def from_config(cls, config) -> "EarlyCompletion":
        d = config.d3arc
        return cls(d.eta_min, d.eta_int, d.early_stop_patience, d.low_confidence_threshold, d.decrease_factors)

    def step(self, eta_prev: float) -> EarlyStep:
        if eta_prev >= self.eta_min:
            self.c_stop += 1
            self.c_low = 0
            return EarlyStep(hover=True, complete=self.c_stop >= self.esp, scale=self.scale, branch="reliable")
        if self.eta_int <= eta_prev < self.eta_min:
            self.c_stop = 0
            self.c_low += 1
            if self.c_low < self.c_thr:
                self.scale = tuple(s * (1.0 - f) for s, f in zip(self.scale, self.fv))
                branch = "intermediate-decrease"
            else:
                self.scale = tuple(s * (1.0 + f) for s, f in zip(self.scale, self.fv))
                branch = "intermediate-increase"
            return EarlyStep(hover=False, complete=False, scale=self.scale, branch=branch)
        self.scale = (1.0, 1.0, 1.0)
        self.c_stop = 0
        self.c_low = 0
        return EarlyStep(hover=False, complete=False, scale=self.scale, branch="reset")
