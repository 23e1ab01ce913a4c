"""The decision strategies as policies of one shape, and which D3ARC mechanisms each one uses.

A policy takes a state, the candidate actions and a context, and returns the index of the chosen
candidate:

    RC side     RcPolicy.choose(state: RcState, candidates: CandidateSet, ctx: RcContext) -> int
    robot side  RobotPolicy.choose(state: RobotState, candidates: Sequence[RobotAction], ctx: RobotContext) -> int

A policy that scores the candidates with a network also has ``decide(state, candidates, ctx) -> Choice``:
the same pick from the same one batched pass, with the network's estimate of every candidate beside it.
Callers use ``decide_motion`` / ``detection_choice``, which give ``Choice(index)`` (no estimates) for the
others. The README of this package has the template for a new one. Policies hold no mission state: everything
that changes over a mission (region history, early completion, CFA) lives in the caller, which passes
what a policy may look at through the context, so the same policy object serves every robot.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, Sequence

import numpy as np

from d3arc.config import STRATEGIES, Config

from . import rfnn
from .actions import CandidateSet
from .cfa import argmax_random_tie, argmin_random_tie
from .reward import Normaliser
from .state import ROBOT_ACTIONS, RcState, RobotAction, RobotState, rc_features, robot_features


@dataclass(frozen=True)
class RcContext:
    """``ap`` is AP_{cr,r}(k) of each candidate's target region (None when coverage efficiency is off)."""

    rng: np.random.Generator
    ap: np.ndarray | None = None


@dataclass(frozen=True)
class RobotContext:
    rng: np.random.Generator


@dataclass(frozen=True)
class Choice:
    """A policy's pick; ``estimates`` is its network's rr estimate of each candidate (None: no network
    scored them), before any term added outside the network (D3ARC's mu4 * AP)."""

    index: int
    estimates: np.ndarray | None = None

    def estimate_of(self, index: int) -> float | None:
        return None if self.estimates is None else float(self.estimates[index])

    @property
    def estimate(self) -> float | None:
        """The estimate of the chosen candidate."""
        return self.estimate_of(self.index)


class RcPolicy(Protocol):
    name: str

    def choose(self, state: RcState, candidates: CandidateSet, ctx: RcContext) -> int: ...


class RobotPolicy(Protocol):
    name: str

    def choose(self, state: RobotState, candidates: Sequence[RobotAction], ctx: RobotContext) -> int: ...


@dataclass(frozen=True)
class Mechanisms:
    """The D3ARC mechanisms a strategy runs besides its policies."""

    coverage: bool           # region history drives the RC's choice (AP penalty)
    cfa: bool                # call-for-aid
    early_completion: bool   # hover / confirm / adapt ranges; without it the mission ends at k*


MECHANISMS: dict[str, Mechanisms] = {
    "d3arc": Mechanisms(coverage=True, cfa=True, early_completion=True),
    "d3ar": Mechanisms(coverage=False, cfa=False, early_completion=True),
    "ch-rbs": Mechanisms(coverage=True, cfa=True, early_completion=True),
    "h-rbs": Mechanisms(coverage=False, cfa=False, early_completion=True),
    "random": Mechanisms(coverage=False, cfa=False, early_completion=False),
}


# ----------------------------------------------------------------------------------------------- RC side

class RandomRc:
    """Warm-up and H-RBS random walk: any one of the uniformly drawn candidates."""

    name = "random"

    def choose(self, state: RcState, candidates: CandidateSet, ctx: RcContext) -> int:
        return int(ctx.rng.integers(len(candidates)))


class LowestApRc:
    """CH-RBS: the candidate whose target region has the lowest area-prioritization penalty, ties at random."""

    name = "lowest-ap"

    def choose(self, state: RcState, candidates: CandidateSet, ctx: RcContext) -> int:
        if ctx.ap is None:
            raise ValueError("the lowest-AP policy needs the candidates' AP penalties (coverage on)")
        return argmin_random_tie(ctx.ap, ctx.rng)


class ForwardLookingRc:
    """D3ARC / D3AR: greedy on the RC RFNN's estimate of rr_k, minus mu4 * AP when coverage is on.

    The network sees no region history (its input is S_RC + A_RC), so the area-prioritization term is
    added here, scaled as the reward scales it (the warm-up normaliser's AP statistics).
    """

    name = "forward-looking"

    def __init__(self, estimator, mu4: float = 0.0, normaliser: Normaliser | None = None):
        self.estimate, self.mu4, self.normaliser = estimator, mu4, normaliser

    def decide(self, state: RcState, candidates: CandidateSet, ctx: RcContext) -> Choice:
        estimates = self.estimate(rc_features(state, candidates.actions))
        score = estimates
        if ctx.ap is not None and self.mu4 > 0:
            ap = self.normaliser.scale("ap", ctx.ap) if self.normaliser is not None else ctx.ap
            score = estimates - self.mu4 * np.asarray(ap)
        return Choice(argmax_random_tie(score, ctx.rng), estimates)

    def choose(self, state: RcState, candidates: CandidateSet, ctx: RcContext) -> int:
        return self.decide(state, candidates, ctx).index


# -------------------------------------------------------------------------------------------- robot side

class RandomRobot:
    name = "random"

    def choose(self, state: RobotState, candidates: Sequence[RobotAction], ctx: RobotContext) -> int:
        return int(ctx.rng.integers(len(candidates)))


class ThresholdRobot:
    """H-RBS offload rule (docs/design.md#h-rbs-offload-rule): transmission ratio d / (b_max * se_max) against thr1,
    processing ratio f / f_max against thr2. Only one clears -> that one; both -> random; neither -> the one
    closer to its threshold (random on a tie). The onboard model is drawn at random."""

    name = "threshold"

    def __init__(self, thr_transmission: float, thr_processing: float, best_rate_bps: float):
        self.thr1, self.thr2, self.best_rate = thr_transmission, thr_processing, best_rate_bps

    def offload(self, state: RobotState, rng: np.random.Generator) -> bool:
        tr = state.rate_bps / self.best_rate
        pr = state.cpu_freq_ratio
        t_ok, p_ok = tr >= self.thr1, pr >= self.thr2
        if t_ok != p_ok:
            return t_ok
        if t_ok:
            return bool(rng.integers(2))
        gap_t, gap_p = self.thr1 - tr, self.thr2 - pr
        if np.isclose(gap_t, gap_p):
            return bool(rng.integers(2))
        return gap_t < gap_p

    def choose(self, state: RobotState, candidates: Sequence[RobotAction], ctx: RobotContext) -> int:
        if self.offload(state, ctx.rng):
            picks = [i for i, a in enumerate(candidates) if a.offload]
        else:
            picks = [i for i, a in enumerate(candidates) if not a.offload]
        return picks[0] if len(picks) == 1 else int(ctx.rng.choice(picks))


class ForwardLookingRobot:
    """D3ARC / D3AR: the robot evaluates all of its actions with its RFNN and takes the best."""

    name = "forward-looking"

    def __init__(self, estimator):
        self.estimate = estimator

    def decide(self, state: RobotState, candidates: Sequence[RobotAction], ctx: RobotContext) -> Choice:
        actions = np.stack([a.vector() for a in candidates])
        estimates = self.estimate(robot_features(state, actions))
        return Choice(argmax_random_tie(estimates, ctx.rng), estimates)

    def choose(self, state: RobotState, candidates: Sequence[RobotAction], ctx: RobotContext) -> int:
        return self.decide(state, candidates, ctx).index


# ------------------------------------------------------------------------------------------------ factory

def _check(strategy: str) -> None:
    if strategy not in STRATEGIES:
        raise ValueError(f"unknown strategy {strategy!r}; expected one of {', '.join(STRATEGIES)}")


def mechanisms(strategy: str) -> Mechanisms:
    _check(strategy)
    return MECHANISMS[strategy]


def needs_networks(strategy: str) -> bool:
    return strategy in ("d3arc", "d3ar")


def rc_policy(strategy: str, config: Config, models_dir: str | Path = rfnn.NETWORKS_DIR) -> RcPolicy:
    """The RC's stage-1 policy; D3ARC/D3AR load ``models_dir/rfnn-rc.pt`` (and, for D3ARC, the reward
    normaliser) and raise :class:`rfnn.MissingNetworkError` / FileNotFoundError naming the missing file."""
    _check(strategy)
    if strategy in ("random", "h-rbs"):
        return RandomRc()
    if strategy == "ch-rbs":
        return LowestApRc()
    models = Path(models_dir)
    estimator = rfnn.Estimator(rfnn.load(models / rfnn.FILE_NAMES["rc"], "rc", strategy, config))
    if strategy == "d3ar":
        return ForwardLookingRc(estimator)
    return ForwardLookingRc(estimator, config.d3arc.reward_mu[3], Normaliser.load(models / rfnn.NORMALISER_FILE))


def robot_policy(strategy: str, config: Config, models_dir: str | Path = rfnn.NETWORKS_DIR) -> RobotPolicy:
    """A robot's stage-2 policy; D3ARC/D3AR load ``models_dir/rfnn-robot.pt``."""
    _check(strategy)
    if strategy == "random":
        return RandomRobot()
    if strategy in ("ch-rbs", "h-rbs"):
        n = config.network
        return ThresholdRobot(config.heuristic.transmission_threshold, config.heuristic.processing_threshold,
                              n.bandwidth_max_hz * n.se_max)
    return ForwardLookingRobot(rfnn.Estimator(rfnn.load(Path(models_dir) / rfnn.FILE_NAMES["robot"], "robot",
                                                        strategy, config)))


def _decide(policy, state, candidates, ctx) -> Choice:
    decide = getattr(policy, "decide", None)
    return decide(state, candidates, ctx) if decide is not None else Choice(policy.choose(state, candidates, ctx))


def decide_motion(policy: RcPolicy, state: RcState, candidates: CandidateSet, ctx: RcContext) -> Choice:
    """Stage 1 with the estimates behind the pick: the network's where the policy has one, else None."""
    return _decide(policy, state, candidates, ctx)


def detection_choice(policy: RobotPolicy, state: RobotState, rng: np.random.Generator) -> Choice:
    """Stage 2 over all robot actions (an index into ``ROBOT_ACTIONS``), with the network's estimates
    of all three where the policy has one."""
    return _decide(policy, state, ROBOT_ACTIONS, RobotContext(rng))


def choose_detection(policy: RobotPolicy, state: RobotState, rng: np.random.Generator) -> RobotAction:
    """Stage 2 in one call: the chosen one of all robot actions (offload, full, quantized)."""
    return ROBOT_ACTIONS[detection_choice(policy, state, rng).index]
