"""The call-for-aid mechanism (@Robot): trigger, join, candidate scoring with P_CFA, and exit.

P_CFA(k, r, r_ref) = l1 * distance + l2 * alignment + l3 * rotation, each term brought to a unitless
scale of its own before the weights apply (the paper: "each term is normalized according to its own scale"):
- distance: the candidate target's distance to the reported position divided by the robot's current
  distance to it. 1 = no progress, 0 = arrives, > 1 = moves away. (A current distance under 1 m counts as 1 m.)
- alignment: (1 - cos theta) / 2 in [0, 1], theta the angle between the candidate's displacement and the
  direction from the robot to the reported position; 0 = straight at it. A candidate that does not move
  (displacement under 1 cm) gets the neutral 0.5, and so does every candidate of a robot already on the spot.
- rotation: |candidate heading - reported heading| wrapped to [0, 180] deg, divided by 180, in [0, 1].
Fixed scales rather than min-max over the N candidates, so that one term with a tiny spread among the
candidates (all of them well aligned, say) is not blown up to dominate the others.

"Reaching the region" (exit) is read as: inside the same crs cube as the reported position, or within
``reach_radius_m`` (default crs / 2 = 30 m) of it, so that a report near a cube's face does not make a
robot a metre away across the face count as not arrived.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from d3arc.angles import wrap_deg

from .actions import CandidateSet


@dataclass(frozen=True)
class CfaCall:
    """What a CFA broadcast carries: sender, the position (world ENU m) and heading (deg) of the window
    that gave the confidence, the confidence, and the timestep it was sensed at."""

    sender: int
    position_m: tuple[float, float, float]
    yaw_deg: float
    confidence: float
    timestep: int


def should_call_for_aid(eta: float, best_before: float | None, eta_cfa: float, eta_min: float) -> bool:
    """Broadcast when this SCS is the robot's best so far (strictly above every earlier one, so that an
    equal score does not call again), at least eta_cfa, and still below eta_min."""
    best_so_far = best_before is None or eta > best_before
    return best_so_far and eta_cfa <= eta < eta_min


def should_join(robot_id: int, position_m, call: CfaCall, speed_m_s: float, max_travel_s: float,
                current: CfaCall | None = None) -> bool:
    """A robot that has a call, heard within delta_CFA or relayed by the RC, joins it when it is not the
    sender, is not already answering a call of equal or higher confidence (a better call replaces the
    one it follows), and can reach the reported position at the CFA speed (``speed_m_s``: cruise x
    fv_CFA) within ``max_travel_s``, the paper's "excessive travel time" (docs/design.md#cfa-reach-and-join)."""
    if robot_id == call.sender:
        return False
    if current is not None and call.confidence <= current.confidence:
        return False
    return distance_m(position_m, call.position_m) <= speed_m_s * max_travel_s


def distance_m(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)))


def cfa_terms(candidates: CandidateSet, position_m, call: CfaCall) -> np.ndarray:
    """The three normalised P_CFA terms (N x 3: distance, alignment, rotation) of every candidate."""
    pos = np.asarray(position_m, dtype=np.float64)
    ref = np.asarray(call.position_m, dtype=np.float64)
    to_ref = ref - pos
    now = max(1.0, float(np.linalg.norm(to_ref)))
    dist = np.linalg.norm(candidates.targets - ref, axis=1) / now
    disp = candidates.targets - pos
    disp_len = np.linalg.norm(disp, axis=1)
    ref_len = float(np.linalg.norm(to_ref))
    align = np.full(len(candidates), 0.5)
    moving = disp_len > 0.01
    if ref_len > 0.01:
        cos = (disp[moving] @ to_ref) / (disp_len[moving] * ref_len)
        align[moving] = (1.0 - np.clip(cos, -1.0, 1.0)) / 2.0
    rot = np.abs(wrap_deg(candidates.headings_deg - call.yaw_deg)) / 180.0
    return np.column_stack([dist, align, rot])


def cfa_penalties(candidates: CandidateSet, position_m, call: CfaCall, lambdas: Sequence[float]) -> np.ndarray:
    """P_CFA of every candidate; lower supports the call better."""
    return cfa_terms(candidates, position_m, call) @ np.asarray(lambdas, dtype=np.float64)


def choose_cfa_candidate(candidates: CandidateSet, position_m, call: CfaCall, lambdas: Sequence[float],
                         rng: np.random.Generator) -> int:
    """The index of the candidate with the lowest P_CFA (ties broken at random)."""
    return argmin_random_tie(cfa_penalties(candidates, position_m, call, lambdas), rng)


def reached(position_m, call: CfaCall, region_size_m: float, reach_radius_m: float | None = None,
            origin_m=(0.0, 0.0, 0.0)) -> bool:
    radius = region_size_m / 2.0 if reach_radius_m is None else reach_radius_m
    if distance_m(position_m, call.position_m) <= radius:
        return True
    o = np.asarray(origin_m, dtype=np.float64)
    here = np.floor((np.asarray(position_m, dtype=np.float64) - o) / region_size_m)
    there = np.floor((np.asarray(call.position_m, dtype=np.float64) - o) / region_size_m)
    return bool(np.all(here == there))


def argmin_random_tie(values: np.ndarray, rng: np.random.Generator, tol: float = 1e-12) -> int:
    v = np.asarray(values, dtype=np.float64)
    best = np.flatnonzero(v <= v.min() + tol)
    return int(best[0]) if len(best) == 1 else int(rng.choice(best))


def argmax_random_tie(values: np.ndarray, rng: np.random.Generator, tol: float = 1e-12) -> int:
    return argmin_random_tie(-np.asarray(values, dtype=np.float64), rng, tol)
