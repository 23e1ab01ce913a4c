"""Cooperative confidence, the penalty terms and the mutual reward rr_k, with their normalisation.

rr_k = mu1 * eta_k - mu2 * P_constr(k) - mu3 * P_T(k) - mu4 * sum_r AP_{cr,r}(k)

Each term is min-max normalised and then divided by its (normalised) mean, with statistics fitted on
warm-up data (:class:`Normaliser`), so that the weights mu act on terms of comparable average size.
Without a fitted normaliser the raw terms are used; that is what warm-up itself records.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

TERMS = ("eta", "constr", "time", "ap")


def cooperative_confidence(scores: Iterable[float]) -> float:
    """eta_k = max over the ready robots and the RC of their SCS at k (0 when nobody reported)."""
    return max((float(s) for s in scores), default=0.0)


def bound_violation(value: float, lo: float, hi: float) -> float:
    """max(0, p - p_max, p_min - p): how far one commanded value lies outside its hardware bounds."""
    return max(0.0, value - hi, lo - value)


def constraint_penalty(eta_k: float, eta_min: float, violations: Iterable[float] = ()) -> float:
    """P_constr(k): the confidence shortfall plus the bound violations of the motion commands issued at k."""
    return max(0.0, eta_min - eta_k) + float(sum(violations))


@dataclass(frozen=True)
class RewardTerms:
    """The raw terms of one timestep: eta_k, P_constr(k), P_T(k) = T(k) in seconds, sum of AP."""

    eta: float
    constr: float
    time: float
    ap: float = 0.0

    def as_array(self) -> np.ndarray:
        return np.array([self.eta, self.constr, self.time, self.ap])


@dataclass
class Normaliser:
    """Per-term min-max scaling followed by division by the mean of the scaled warm-up values.

    ``transform(x) = ((x - min) / (max - min)) / mean_scaled``. A term that was constant during warm-up
    (max == min) maps to 0, and a term whose scaled mean is 0 is left min-max scaled only, so no
    division by zero can arise. Values outside the warm-up range are not clipped: a timestep longer than
    any seen in warm-up is penalised more, as it should be.
    """

    minimum: dict[str, float]
    maximum: dict[str, float]
    mean_scaled: dict[str, float]

    @classmethod
    def fit(cls, samples: Sequence[RewardTerms] | np.ndarray) -> "Normaliser":
        data = np.array([s.as_array() for s in samples]) if not isinstance(samples, np.ndarray) else samples
        data = np.atleast_2d(np.asarray(data, dtype=np.float64))
        if data.shape[0] == 0 or data.shape[1] != len(TERMS):
            raise ValueError(f"need at least one sample of {len(TERMS)} terms, got shape {data.shape}")
        lo, hi = data.min(axis=0), data.max(axis=0)
        span = np.where(hi > lo, hi - lo, 1.0)
        scaled = np.where(hi > lo, (data - lo) / span, 0.0)
        mean = scaled.mean(axis=0)
        return cls(minimum=dict(zip(TERMS, lo.tolist())), maximum=dict(zip(TERMS, hi.tolist())),
                   mean_scaled=dict(zip(TERMS, mean.tolist())))

    def scale(self, term: str, value: float | np.ndarray) -> float | np.ndarray:
        lo, hi = self.minimum[term], self.maximum[term]
        if hi <= lo:
            return value * 0.0
        x = (np.asarray(value, dtype=np.float64) - lo) / (hi - lo)
        m = self.mean_scaled[term]
        out = x / m if m > 0 else x
        return float(out) if np.ndim(out) == 0 else out

    def transform(self, terms: RewardTerms) -> RewardTerms:
        return RewardTerms(*(self.scale(t, v) for t, v in zip(TERMS, terms.as_array())))

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(asdict(self), indent=2, sort_keys=True) + "\n", encoding="utf-8")

    @classmethod
    def load(cls, path: str | Path) -> "Normaliser":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"reward normaliser {path} not found: it is written by the warm-up/training "
                                    f"step (d3arc.decision.Normaliser.fit(...).save(path))")
        data = json.loads(path.read_text(encoding="utf-8"))
        norm = cls(**{k: {t: float(data[k][t]) for t in TERMS} for k in ("minimum", "maximum", "mean_scaled")})
        if any(not math.isfinite(v) for d in (norm.minimum, norm.maximum, norm.mean_scaled) for v in d.values()):
            raise ValueError(f"{path}: non-finite normaliser statistics")
        return norm


def mutual_reward(terms: RewardTerms, mu: Sequence[float], normaliser: Normaliser | None = None,
                  use_ap: bool = True) -> float:
    """rr_k from its terms; ``use_ap`` False drops the area-prioritization term (D3AR, no coverage)."""
    t = normaliser.transform(terms) if normaliser is not None else terms
    rr = mu[0] * t.eta - mu[1] * t.constr - mu[2] * t.time
    if use_ap:
        rr -= mu[3] * t.ap
    return float(rr)


def reward_record(terms: RewardTerms, mu: Sequence[float], normaliser: Normaliser | None) -> dict[str, float]:
    """The raw terms and rr_k as logged in mission.jsonl: ``rr`` with the area-prioritization term (the
    paper's reward with coverage efficiency), ``rr_without_ap`` without it (the reward before coverage,
    which D3AR optimises), both normalised when a fitted normaliser is given."""
    return {"eta": terms.eta, "constr": terms.constr, "time_s": terms.time, "ap": terms.ap,
            "rr": mutual_reward(terms, mu, normaliser, True),
            "rr_without_ap": mutual_reward(terms, mu, normaliser, False), "normalised": normaliser is not None}
