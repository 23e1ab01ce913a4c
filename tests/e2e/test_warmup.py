"""``d3arc warmup`` through the real command: random missions as a campaign, their samples in Parquet
shards, a stop at K, a second run with a larger K that goes on without running a mission twice, and
``--compact`` merging the batch once every one of its missions is recorded."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from d3arc.decision.dataset import load
from launcher.campaign.warmup import planned_ids

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]


def warmup(out: Path, samples: int | None, env: dict) -> subprocess.CompletedProcess:
    what = ["--compact"] if samples is None else ["--samples", str(samples), "-q", "--set", "mission.time_limit_s=45"]
    cmd = [sys.executable, "-m", "launcher.cli", "warmup", *what, "--out", str(out)]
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
    assert (out / "normaliser.json").is_file() and (out / ".gitignore").read_text() == "campaigns/*/missions/\nshards/.*.tmp\n"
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

    # The rest of batch 0 recorded as failed: the batch is finished, and --compact merges its shards.
    campaign = out / "campaigns" / "b0000"
    with open(campaign / "campaign.jsonl", "a", encoding="utf-8") as f:
        for mission in sorted(set(planned_ids(campaign)) - set(again)):
            f.write(json.dumps({"id": mission, "status": "failed", "error": "not run (test)"}) + "\n")
    compacted = warmup(out, None, stub_env)
    assert compacted.returncode == 0, compacted.stdout + compacted.stderr
    assert " -> 1 files, " in compacted.stdout
    assert [p.name for p in (out / "shards").iterdir()] == ["b0000.parquet"]
    merged = load(out)
    assert not merged.bad and merged.table.equals(more.table)
    # A run whose K is already stored counts the batch shard's samples and starts no mission.
    third = warmup(out, len(merged.samples), stub_env)
    assert third.returncode == 0, third.stdout + third.stderr
    assert f"{len(merged.samples)} samples of {len(set(merged.missions.tolist()))} missions stored" in third.stderr
    assert (campaign / "campaign.jsonl").read_text().count("\n") == len(planned_ids(campaign))
