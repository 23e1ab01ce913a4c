"""The warm-up's batches compacted into one shard each, without running a mission: a stand-in for the
campaign runner records missions and hands each to the warm-up as the real one does. A finished batch is
merged (at the start of a run and after the batch), missions in a batch shard count as stored and never
run again, and ``d3arc warmup --compact`` does only the merging."""

from __future__ import annotations

import io
import re

import numpy as np
import pytest

from d3arc.decision.dataset import inventory, load
from d3arc.decision.samples import Samples
from launcher import cli
from launcher.campaign import warmup as warmup_module
from launcher.campaign.plan import PlannedMission, plan
from launcher.campaign.runner import Options
from launcher.campaign.store import CampaignStore
from launcher.campaign.warmup import FIRST_SEED, Warmup, planned_ids

PER_MISSION = 3           # samples each stand-in mission yields
PER_SETUP = 2             # 2 seeds x 4 robot counts: 8 missions a batch
FAILING = "robots-2_s1000001"


class StandInRunner:
    """``launcher.campaign.runner.run`` without Dask or missions: every mission not recorded and not
    ``done`` is recorded (ok, or failed for FAILING), seed by seed, and handed to ``on_record``."""

    def __init__(self):
        self.ran: list[str] = []

    def __call__(self, request, out_dir, options, *, stdout, stderr, on_record, done):
        store = CampaignStore(out_dir)
        store.open(request)
        records = store.records()
        for m in sorted(plan(request), key=lambda m: m.seed):
            if m.id in records or done(m):
                continue
            self.ran.append(m.id)
            folder = store.clear(m)
            folder.mkdir()
            (folder / "scenario.toml").write_text("[mission]\n", encoding="utf-8")
            (folder / "mission.jsonl").write_text("", encoding="utf-8")
            rec = {"id": m.id, "status": "failed" if m.id == FAILING else "ok", "seed": m.seed,
                   "setup": dict(m.setup)}
            store.append(rec)
            if on_record(m, rec, folder):
                return 0
        return 0


@pytest.fixture
def runner(monkeypatch):
    stand_in = StandInRunner()
    monkeypatch.setattr(warmup_module, "run", stand_in)
    seeds = iter(range(10_000))

    def samples(_records):
        g = np.random.default_rng(next(seeds))
        return Samples(g.random((PER_MISSION, 13)), g.random((PER_MISSION, 11)), g.random((PER_MISSION, 4)))
    monkeypatch.setattr(warmup_module, "from_records", samples)
    return stand_in


def warmup(out, target: int) -> Warmup:
    return Warmup(out, target, options=Options(), per_setup=PER_SETUP, progress=False, stderr=io.StringIO())


def batch_ids(b: int) -> list[str]:
    """Batch b's missions in the order the runner starts them: seed by seed across the robot counts."""
    return [m.id for m in sorted(plan(warmup("unused", 1).request(b)), key=lambda m: m.seed)]


def files(out) -> list[str]:
    return sorted(p.name for p in (out / "shards").iterdir())


def shards_of(missions) -> list[str]:
    return sorted(f"{m}.parquet" for m in missions)


def test_planned_ids_are_the_plans_without_loading_a_scenario(tmp_path, runner):
    warmup(tmp_path, 1).run()
    assert sorted(planned_ids(tmp_path / "campaigns" / "b0000")) == sorted(batch_ids(0))
    assert len(batch_ids(0)) == 8 and batch_ids(1)[0] == f"robots-1_s{FIRST_SEED + PER_SETUP}"


def test_a_finished_batch_is_one_shard_and_its_missions_count_and_never_run_again(tmp_path, runner):
    out = tmp_path / "warmup"
    b0, b1 = batch_ids(0), batch_ids(1)
    ok0 = [m for m in b0 if m != FAILING]
    # Batch 0: 7 ok missions (21 samples), compacted once finished; batch 1 stops at 30 after 3 more.
    assert warmup(out, 30).run() == 0
    assert runner.ran == b0 + b1[:3]
    assert files(out) == ["b0000.parquet", *shards_of(b1[:3])]
    data = load(out)
    assert len(data.samples) == 30 and not data.bad
    assert sorted(set(data.missions.tolist())) == sorted(ok0 + b1[:3])
    assert (out / "normaliser.json").is_file()

    # A new run sees the compacted missions as stored: the count at start, _done, no rerun.
    again = warmup(out, 30)
    assert again.stored == 30
    assert all(again._done(PlannedMission(m, 0)) for m in ok0 + b1[:3])
    assert not again._done(PlannedMission(FAILING, 0)) and not again._done(PlannedMission(b1[3], 0))
    runner.ran.clear()
    assert again.run() == 0 and runner.ran == []

    # Without batch 0's records (its campaign.jsonl lost), of its missions only the one with no stored
    # shard runs again (and fails again); then batch 1 goes on.
    (out / "campaigns" / "b0000" / "campaign.jsonl").unlink()
    assert warmup(out, 33).run() == 0
    assert runner.ran == [FAILING, b1[3]]
    assert len(load(out).samples) == 33 and len(set(load(out).missions.tolist())) == 11

    # Batch 1 finishes exactly at the target and is compacted after it.
    runner.ran.clear()
    assert warmup(out, 45).run() == 0
    assert runner.ran == b1[4:]
    assert files(out) == ["b0000.parquet", "b0001.parquet"]
    assert inventory(out / "shards").samples == 45 == len(load(out).samples)


def uncompacted(out, target: int) -> None:
    """A warm-up run as before compaction existed: per-mission shards only."""
    with pytest.MonkeyPatch.context() as m:
        m.setattr(Warmup, "_compact", lambda self, only=None: None)
        warmup(out, target).run()


def test_a_dataset_of_mission_shards_is_compacted_when_the_warmup_starts(tmp_path, runner):
    out = tmp_path / "warmup"
    uncompacted(out, 24)                        # batch 0 (7 ok missions) and batch 1's first
    b0, b1 = batch_ids(0), batch_ids(1)
    assert files(out) == shards_of([m for m in b0 if m != FAILING] + b1[:1])
    before = load(out)
    runner.ran.clear()
    assert warmup(out, 24).run() == 0 and runner.ran == []
    assert files(out) == ["b0000.parquet", *shards_of(b1[:1])]
    assert load(out).table.equals(before.table)


def test_compact_only_merges_finished_batches_and_prints_files_and_bytes(tmp_path, runner, capsys):
    out = tmp_path / "warmup"
    uncompacted(out, 24)
    before = load(out)
    runner.ran.clear()
    assert cli.main(["warmup", "--compact", "--out", str(out)]) == 0
    said = capsys.readouterr().out
    counts = re.search(r"(\d+) files, (\d+) bytes -> (\d+) files, (\d+) bytes", said)
    assert counts and (int(counts[1]), int(counts[3])) == (8, 2), said
    assert int(counts[4]) < int(counts[2]) and runner.ran == []
    assert files(out) == ["b0000.parquet", *shards_of(batch_ids(1)[:1])]
    assert load(out).table.equals(before.table)
    assert cli.main(["warmup", "--out", str(out)]) == 2
    assert "--samples K is required" in capsys.readouterr().err
