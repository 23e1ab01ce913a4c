"""The fifteen metrics of the paper's metrics table, per setup, from campaign records alone.

Input: the ``ok`` records of one setup (``campaign.jsonl`` lines: ``metrics`` holds summary.json's
scalars, ``robots`` each robot's numbers; ``d3arc.metrics.summarise`` makes the summary). Failed
missions have no result and are left out (the report counts them). Times are mission-clock seconds
in the records and minutes in the table; shares and rates are percent.

"All metrics are averaged across missions and robots" (the paper): a per-robot figure is first
averaged over the mission's robots, and every mean is then a mean over missions, so that the 95%
confidence interval (a seeded percentile bootstrap over missions, ``BOOTSTRAP_RESAMPLES`` resamples)
resamples whole missions, whose robots are not independent. Rates get Wilson score intervals.

| metric | definition | source fields |
|---|---|---|
| Total Time (min) | per robot movement + computation + transmission, averaged over the mission's robots, then over missions | ``movement_time_s``, ``computation_time_s``, ``transmission_time_s`` (mission sums) / robots |
| Computation Time (min) | per robot modelled CNN time, averaged as above | ``computation_time_s`` / robots |
| Transmission Time (min) | per robot modelled transmission time of offloaded windows, averaged as above | ``transmission_time_s`` / robots |
| Movement Time (min) | per robot flown movement time, averaged as above | ``movement_time_s`` / robots |
| MTLR (%) | missions that ended at the time limit / missions | ``end_reason == "time_limit"`` |
| TUFD (min) | mean time from t_1 to the first report with SCS >= eta_min not known to be a false positive, over the missions that had one | ``tufd_s`` (null: none) |
| MD_avg (min) | mean mission duration t_end - t_1, every mission | ``mission_duration_s`` |
| MD_median (min) | median of the same (bootstrap interval of the median) | ``mission_duration_s`` |
| MTP / CTP / TTP (%) | the mission's movement / computation / transmission time over the three together (its robots pooled), averaged over missions; MTP + CTP + TTP = 100 | the three sums |
| FPDs (%) | missions that ended in a false-positive success / missions | ``success`` and ``false_positive`` |
| MSCS (%) | mean over the successful missions of the highest cooperative confidence eta_k the mission reached | ``mscs``, ``success`` |
| MLFA (%) | mean over missions of the mission's look-forward accuracy, where it has one: summary.json's mean over the mission's robots of each robot's LFA = mean over the two networks of max(0, 1 - MAE_r / MAE^max) * 100, MAE^max the training evaluation split's (d3arc.metrics) | ``mlfa`` (absent or null: unavailable) |
| MSR (%) | successful missions that were not false positives / missions | ``success``, ``false_positive`` |

Readings where the paper says less (docs/evaluation.md has the reasons): the time split leaves out
sensing (s per task) and waiting, so that its three parts add up to the Total Time, as the paper's
46 / 46 / 8 % split of round 1 does; a success whose false-positive flag is unknown (null) counts as
valid, as the campaign's own success rate counts it; FPDs is over all missions, so MSR + FPDs is the
share that ended in success; MSCS is taken over successful missions (the paper's 87-89 % at 44-76 %
MSR cannot be a mean over failed missions too); TUFD is over the missions with a valid detection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterable, Sequence

import numpy as np

BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 20261222
CONFIDENCE = 0.95
_Z = 1.959963984540054  # the two-sided 95 % normal quantile, for Wilson intervals


@dataclass(frozen=True)
class Metric:
    key: str          # the CSV column
    label: str        # the paper's name
    unit: str         # "min" or "%"
    kind: str         # "mean", "median" or "rate"


METRICS: tuple[Metric, ...] = (
    Metric("total_time_min", "Total Time", "min", "mean"),
    Metric("computation_time_min", "Computation Time", "min", "mean"),
    Metric("transmission_time_min", "Transmission Time", "min", "mean"),
    Metric("movement_time_min", "Movement Time", "min", "mean"),
    Metric("mtlr_pct", "MTLR", "%", "rate"),
    Metric("tufd_min", "TUFD", "min", "mean"),
    Metric("md_avg_min", "MD_avg", "min", "mean"),
    Metric("md_median_min", "MD_median", "min", "median"),
    Metric("mtp_pct", "MTP", "%", "mean"),
    Metric("ctp_pct", "CTP", "%", "mean"),
    Metric("ttp_pct", "TTP", "%", "mean"),
    Metric("fpds_pct", "FPDs", "%", "rate"),
    Metric("mscs_pct", "MSCS", "%", "mean"),
    Metric("mlfa_pct", "MLFA", "%", "mean"),
    Metric("msr_pct", "MSR", "%", "rate"),
)
BY_KEY = {m.key: m for m in METRICS}


@dataclass(frozen=True)
class Estimate:
    """A metric of one setup: its value and 95 % interval (None when no mission gives it), and how
    many missions it is over."""

    value: float | None
    lo: float | None
    hi: float | None
    n: int


NONE = Estimate(None, None, None, 0)


def bootstrap(values: Sequence[float], statistic: Callable = np.mean, *, resamples: int = BOOTSTRAP_RESAMPLES,
              seed: int = BOOTSTRAP_SEED) -> Estimate:
    """``statistic`` of ``values`` with a percentile-bootstrap interval; the same values give the same
    interval (a generator of its own, seeded)."""
    x = np.asarray([v for v in values if v is not None], dtype=np.float64)
    if len(x) == 0:
        return NONE
    value = float(statistic(x))
    if len(x) == 1:
        return Estimate(value, value, value, 1)
    idx = np.random.default_rng(seed).integers(0, len(x), size=(resamples, len(x)))
    stats = statistic(x[idx], axis=1)
    tail = 100.0 * (1.0 - CONFIDENCE) / 2.0
    lo, hi = np.percentile(stats, [tail, 100.0 - tail])
    return Estimate(value, float(lo), float(hi), len(x))


def wilson(successes: int, n: int, z: float = _Z) -> Estimate:
    """A proportion with its Wilson score interval (as fractions)."""
    if n <= 0:
        return NONE
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denom
    return Estimate(p, max(0.0, centre - half), min(1.0, centre + half), n)


def _scaled(e: Estimate, factor: float) -> Estimate:
    if e.value is None:
        return e
    return Estimate(e.value * factor, e.lo * factor, e.hi * factor, e.n)


def robot_count(record: dict) -> int | None:
    """How many robots the mission had: its ``robots`` block, else its ``mission.robots`` override."""
    robots = record.get("robots")
    if robots:
        return len(robots)
    for override in reversed(record.get("overrides") or []):
        key, _, value = override.partition("=")
        if key.strip() == "mission.robots":
            return int(value)
    return None


def valid_success(metrics: dict) -> bool:
    """The paper's MSR counts a success unless it was a false positive (unknown counts as valid)."""
    return bool(metrics.get("success")) and not metrics.get("false_positive")


@dataclass(frozen=True)
class MissionFigures:
    """One mission's contribution to each mean metric (seconds, fractions; None: it gives none)."""

    time_per_robot_s: dict[str, float | None]   # total, computation, transmission, movement
    shares: dict[str, float | None]             # movement, computation, transmission of the three
    tufd_s: float | None
    duration_s: float | None
    mscs: float | None                          # successful missions only
    mlfa: float | None


PARTS = ("movement", "computation", "transmission")


def mission_figures(record: dict) -> MissionFigures:
    m = record.get("metrics") or {}
    sums = {part: m.get(f"{part}_time_s") for part in PARTS}
    n = robot_count(record)
    known = all(v is not None for v in sums.values())
    busy = sum(sums.values()) if known else None
    per_robot = {part: (sums[part] / n if n and sums[part] is not None else None) for part in PARTS}
    per_robot["total"] = busy / n if n and busy is not None else None
    shares = {part: (sums[part] / busy if busy else None) for part in PARTS}
    return MissionFigures(per_robot, shares, m.get("tufd_s"), m.get("mission_duration_s"),
                          m.get("mscs") if m.get("success") else None, m.get("mlfa"))


def setup_metrics(records: Iterable[dict]) -> dict[str, Estimate]:
    """Every metric of ``METRICS`` over one setup's ``ok`` records."""
    records = [r for r in records if r.get("status") == "ok"]
    figs = [mission_figures(r) for r in records]
    n = len(records)
    ends = [r.get("metrics") or {} for r in records]
    minutes = 1.0 / 60.0
    out = {
        "total_time_min": _scaled(bootstrap([f.time_per_robot_s["total"] for f in figs]), minutes),
        "computation_time_min": _scaled(bootstrap([f.time_per_robot_s["computation"] for f in figs]), minutes),
        "transmission_time_min": _scaled(bootstrap([f.time_per_robot_s["transmission"] for f in figs]), minutes),
        "movement_time_min": _scaled(bootstrap([f.time_per_robot_s["movement"] for f in figs]), minutes),
        "mtlr_pct": _scaled(wilson(sum(e.get("end_reason") == "time_limit" for e in ends), n), 100.0),
        "tufd_min": _scaled(bootstrap([f.tufd_s for f in figs]), minutes),
        "md_avg_min": _scaled(bootstrap([f.duration_s for f in figs]), minutes),
        "md_median_min": _scaled(bootstrap([f.duration_s for f in figs], np.median), minutes),
        "mtp_pct": _scaled(bootstrap([f.shares["movement"] for f in figs]), 100.0),
        "ctp_pct": _scaled(bootstrap([f.shares["computation"] for f in figs]), 100.0),
        "ttp_pct": _scaled(bootstrap([f.shares["transmission"] for f in figs]), 100.0),
        "fpds_pct": _scaled(wilson(sum(bool(e.get("success")) and e.get("false_positive") is True for e in ends),
                                   n), 100.0),
        "mscs_pct": _scaled(bootstrap([f.mscs for f in figs]), 100.0),
        "mlfa_pct": bootstrap([f.mlfa for f in figs]),   # summary.json's mlfa is a percentage already
        "msr_pct": _scaled(wilson(sum(valid_success(e) for e in ends), n), 100.0),
    }
    return out
