"""``d3arc warmup`` through the real command: random missions as a campaign, their samples in Parquet
shards, a stop at K, and a second run with a larger K that goes on without running a mission twice."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from d3arc.decision.dataset import load

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]


def warmup(out: Path, samples: int, env: dict) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "launcher.cli", "warmup", "--samples", str(samples), "--out", str(out), "-q",
           "--set", "mission.time_limit_s=45"]
    return subprocess.run(cmd, cwd=ROOT, env={**os.environ, **env}, capture_output=True, text=True, timeout=600)


def test_warmup_stores_samples_stops_at_k_and_goes_on(tmp_path, stub_env):
    out = tmp_path / "warmup"
    first = warmup(out, 10, stub_env)
    assert first.returncode == 0, first.stdout + first.stderr
    data = load(out)
    assert len(data.samples) >= 10 and not data.bad
    shards = sorted(p.name for p in (out / "shards").glob("*.parquet"))
    # Seed by seed across the robot counts: the first missions are one of each.
    assert shards[0].startswith("robots-1_")
    assert set(data.table.column("strategy").to_pylist()) == {"random"}
    assert (out / "normaliser.json").is_file() and (out / ".gitignore").read_text() == "campaigns/*/missions/\n"
    recorded = [json.loads(x)["id"] for x in (out / "campaigns" / "b0000" / "campaign.jsonl").read_text().splitlines()]

    second = warmup(out, len(data.samples) + 15, stub_env)
    assert second.returncode == 0, second.stdout + second.stderr
    more = load(out)
    assert len(more.samples) >= len(data.samples) + 15
    again = [json.loads(x)["id"] for x in (out / "campaigns" / "b0000" / "campaign.jsonl").read_text().splitlines()]
    assert again[: len(recorded)] == recorded and len(set(again)) == len(again)  # no mission twice
    # Every stored shard is a recorded mission's, and the first run's shards are untouched.
    assert set(more.missions.tolist()) <= set(again)
    assert set(shards) <= {p.name for p in (out / "shards").glob("*.parquet")}
