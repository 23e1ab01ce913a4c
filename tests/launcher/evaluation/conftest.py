"""A synthetic campaign folder whose metrics were worked out by hand (test_metrics.py has the sums)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


def _record(seed: int, strategy: str, *, success: bool, false_positive, duration: float, tufd, mscs: float,
            movement: float, computation: float, transmission: float, mlfa, robots: int = 2) -> dict:
    return {"id": f"strategy-{strategy}_s{seed:04d}", "status": "ok", "seed": seed,
            "setup": {"mission.strategy": strategy},
            "overrides": ["mission.robots=3", f"mission.strategy={strategy}", f"mission.seed={seed}"],
            "metrics": {"success": success, "false_positive": false_positive,
                        "end_reason": "success" if success else "time_limit", "mission_duration_s": duration,
                        "tufd_s": tufd, "mscs": mscs, "timesteps": 9, "cfa_calls": 1,
                        "movement_time_s": movement, "computation_time_s": computation,
                        "transmission_time_s": transmission, "mlfa": mlfa},
            "robots": {str(r): {"lost": False, "limited_detection": r == 0} for r in range(robots)},
            "wall_s": 10.0, "host": "h", "worker": "w"}


# Four d3arc missions of 2 robots (times are the mission's sums over its robots) and a failed one.
D3ARC = [
    dict(success=True, false_positive=False, duration=60.0, tufd=40.0, mscs=0.8, movement=40.0, computation=30.0,
         transmission=10.0, mlfa=80.0),
    dict(success=True, false_positive=True, duration=90.0, tufd=None, mscs=0.9, movement=60.0, computation=60.0,
         transmission=0.0, mlfa=70.0),
    dict(success=False, false_positive=False, duration=180.0, tufd=None, mscs=0.3, movement=100.0,
         computation=80.0, transmission=20.0, mlfa=None),
    dict(success=False, false_positive=False, duration=180.0, tufd=150.0, mscs=0.6, movement=120.0,
         computation=60.0, transmission=20.0, mlfa=60.0),
]
# Two ch-rbs missions: no networks, so no look-forward accuracy.
CH_RBS = [
    dict(success=True, false_positive=None, duration=120.0, tufd=100.0, mscs=0.77, movement=50.0,
         computation=50.0, transmission=0.0, mlfa=None),
    dict(success=False, false_positive=False, duration=180.0, tufd=None, mscs=0.2, movement=90.0,
         computation=90.0, transmission=0.0, mlfa=None),
]


def write_campaign(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    lines = [_record(seed, "ch-rbs", **m) for seed, m in enumerate(CH_RBS, 1)]
    lines += [_record(seed, "d3arc", **m) for seed, m in enumerate(D3ARC, 1)]
    lines.append({"id": "strategy-d3arc_s0005", "status": "failed", "error": "d3arc run exited with status 1",
                  "seed": 5, "setup": {"mission.strategy": "d3arc"}, "overrides": []})
    # A mission run twice: the later record is the one that counts (the store's rule).
    lines.insert(0, {**_record(1, "ch-rbs", **CH_RBS[0]), "status": "failed", "error": "first try"})
    (folder / "campaign.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines), encoding="utf-8")
    # The request asked for d3arc first: the report keeps that order.
    (folder / "campaign.toml").write_text('missions = 5\nfirst_seed = 1\nflavour = "px4"\noverrides = []\n'
                                          'vary = ["mission.strategy=d3arc,ch-rbs"]\n', encoding="utf-8")
    return folder


@pytest.fixture
def synthetic_campaign(tmp_path) -> Path:
    return write_campaign(tmp_path / "campaign")
