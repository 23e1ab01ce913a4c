"""The paper's offline warm-up: missions with the ``random`` strategy (the RC and every ready robot act
at random) across fire sites, base-station sites, 1 to 4 robots and the limited-detection draw, run as
campaigns, each mission's executed (state, action, reward terms) samples stored as a Parquet shard
(``d3arc.decision.dataset``) as soon as it ends. It stops once K samples are stored; run again with a
larger K it goes on; a stop at any instant loses no stored sample.

    DIR/shards/b<NNNN>.parquet           the dataset (committed): a finished batch's missions in one shard
    DIR/shards/<mission>.parquet         ... and those of the batch still running, one shard each
    DIR/normaliser.json                  the reward normaliser fitted on it (committed)
    DIR/campaigns/b<NNNN>/               the batches, as campaigns: campaign.toml and campaign.jsonl
                                         (committed, so that a fresh clone goes on), missions/ (not)

A batch is finished when every mission its campaign.toml plans has a record (ok or failed); its
per-mission shards are then merged into ``shards/b<NNNN>.parquet`` (``compact_finished``), at the start
of every run and after each batch. The batch shard is renamed into place before the per-mission shards
are deleted, and a batch shard wins over a leftover per-mission shard of one of its missions, so a stop
during compaction neither loses nor double counts a sample; the next run deletes the leftovers.

Batch b holds seeds FIRST_SEED + b * per_setup .. for every robot count: far from the seeds the
evaluation rounds use, so no evaluation mission was seen in training.
"""

from __future__ import annotations

import hashlib
import itertools
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from d3arc.config import ConfigError
from d3arc.decision.dataset import DATASET_NORMALISER, Compaction, Provenance, compact, inventory, load, write_shard
from d3arc.decision.reward import Normaliser
from d3arc.decision.samples import from_records
from d3arc.metrics import read_log

from .plan import CampaignRequest, PlannedMission, Variation, mission_id
from .runner import Options, run
from .store import CampaignError, CampaignStore

FIRST_SEED = 1_000_000
ROBOT_COUNTS = ("1", "2", "3", "4")
PER_SETUP = 25            # seeds per robot count in one batch: 100 missions
MAX_BATCHES = 10_000
IGNORE = "campaigns/*/missions/\nshards/.*.tmp\n"


def code_version() -> str:
    """The commit the samples were made with (``-dirty`` when the tree had changes), else the package's."""
    root = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty", "--abbrev=12"],
                             capture_output=True, text=True, timeout=10)
        if out.returncode == 0 and out.stdout.strip():
            return out.stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        pass
    from d3arc import __version__
    return __version__


def planned_ids(campaign: Path) -> list[str]:
    """The mission ids a batch's ``campaign.toml`` plans. From the request's text alone, without
    loading the scenario (so ``--compact`` needs no scenario options, and a moved scenario file works)."""
    path = campaign / "campaign.toml"
    try:
        stored = CampaignRequest.read_toml(path)
        variations = [Variation.parse(v) for v in stored.get("vary", [])]
        first, count = int(stored["first_seed"]), int(stored["missions"])
    except (OSError, ValueError, KeyError, TypeError, ConfigError) as exc:
        raise CampaignError(f"{path}: not a readable campaign request ({exc})") from exc
    grids = [[(v.key, value) for value in v.values] for v in variations]
    return [mission_id(tuple(setup), seed) for setup in itertools.product(*grids)
            for seed in range(first, first + count)]


@dataclass
class Footprint:
    files: int
    bytes: int

    @classmethod
    def of(cls, folder: Path) -> "Footprint":
        sizes = [p.stat().st_size for p in folder.iterdir() if p.is_file()] if folder.is_dir() else []
        return cls(len(sizes), sum(sizes))

    def __str__(self) -> str:
        return f"{self.files} files, {self.bytes} bytes"


def compact_finished(out: Path, stderr: TextIO, only: Path | None = None) -> list[Compaction]:
    """Merge each finished batch's per-mission shards into ``shards/<batch>.parquet`` (every batch of
    the dataset ``out``, or ``only`` that campaign folder); a batch already compacted costs a footer
    read. Shards that cannot be read stay where they are and are named."""
    out = Path(out)
    campaigns = [only] if only is not None else sorted((out / "campaigns").glob("b*"))
    results = []
    for campaign in campaigns:
        if not (campaign / "campaign.toml").is_file():
            continue
        planned, records = planned_ids(campaign), CampaignStore(campaign).records()
        if not all(m in records for m in planned):
            continue
        result = compact(out / "shards", campaign.name, planned)
        for path, why in result.bad:
            print(f"[warmup] {path}: unreadable, not compacted ({why})", file=stderr)
        results.append(result)
    return results


class Warmup:
    def __init__(self, out: Path, target: int, *, scenario: str | None = None, overrides: tuple[str, ...] = (),
                 options: Options, per_setup: int = PER_SETUP, progress: bool = True, stderr: TextIO = sys.stderr):
        self.out, self.target, self.scenario, self.overrides = Path(out), target, scenario, tuple(overrides)
        self.options, self.per_setup, self.progress, self.stderr = options, per_setup, progress, stderr
        self.shards = self.out / "shards"
        self.version = code_version()
        self.held: dict[str, int] = {}       # stored missions (per-mission and batch shards) -> samples
        self.stored = 0
        self.bar = None
        self._scan(report=False)

    def _scan(self, report: bool) -> None:
        found = inventory(self.shards)
        for path, why in found.bad if report else ():
            print(f"[warmup] {path}: unreadable, its samples not counted ({why})", file=self.stderr)
        self.held, self.stored = found.missions, found.samples

    def request(self, batch: int) -> CampaignRequest:
        return CampaignRequest(scenario=self.scenario, overrides=(*self.overrides, "mission.strategy=random"),
                               missions=self.per_setup, variations=(Variation("mission.robots", ROBOT_COUNTS),),
                               first_seed=FIRST_SEED + batch * self.per_setup)

    def _done(self, mission: PlannedMission) -> bool:
        return mission.id in self.held

    def _on_record(self, mission: PlannedMission, record: dict, folder: Path) -> bool:
        if record["status"] != "ok":
            return False
        scenario = (folder / "scenario.toml").read_bytes()
        samples = from_records(read_log(folder / "mission.jsonl"))
        where = Provenance(mission=mission.id, seed=mission.seed, robots=int(dict(mission.setup)["mission.robots"]),
                           strategy="random", code_version=self.version,
                           scenario_sha256=hashlib.sha256(scenario).hexdigest())
        write_shard(self.shards, mission.id, samples, where)
        self.held[mission.id] = len(samples)
        self.stored += len(samples)
        if self.bar is not None:
            self.bar.update(len(samples))
        return self.stored >= self.target

    def _repair(self) -> None:
        """Shards for missions recorded as finished whose shard a stop cut off (the record is written
        first), from their folders where those are still there."""
        for records in sorted((self.out / "campaigns").glob("b*/campaign.jsonl")):
            store = CampaignStore(records.parent)
            for rec in store.records().values():
                if rec["status"] != "ok" or rec["id"] in self.held:
                    continue
                folder = records.parent / "missions" / rec["id"]
                if (folder / "mission.jsonl").exists():
                    robots = next(v for k, v in rec["setup"].items() if k == "mission.robots")
                    m = PlannedMission(rec["id"], rec["seed"], (("mission.robots", str(robots)),))
                    self._on_record(m, rec, folder)

    def _compact(self, only: Path | None = None) -> None:
        before = Footprint.of(self.shards)
        changed = [r.path.name for r in compact_finished(self.out, self.stderr, only) if r.merged or r.removed]
        if changed:
            print(f"[warmup] compacted {', '.join(changed)}: {before} -> {Footprint.of(self.shards)} "
                  f"in {self.shards}", file=self.stderr)

    def run(self) -> int:
        from tqdm import tqdm

        self.out.mkdir(parents=True, exist_ok=True)
        ignore = self.out / ".gitignore"
        if not ignore.exists():
            ignore.write_text(IGNORE, encoding="utf-8")
        self._repair()
        self._compact()
        self._scan(report=True)
        print(f"[warmup] {self.stored} samples of {len(self.held)} missions stored in {self.shards}, target "
              f"{self.target} (code {self.version})", file=self.stderr)
        status = 0
        if self.stored < self.target:
            self.bar = tqdm(total=self.target, initial=self.stored, unit="sample", file=self.stderr,
                            disable=not self.progress, dynamic_ncols=True, desc="warm-up", smoothing=0.05)
            t0, first = time.monotonic(), self.stored
            try:
                for batch in range(MAX_BATCHES):
                    campaign = self.out / "campaigns" / f"b{batch:04d}"
                    status = run(self.request(batch), campaign, self.options,
                                 stdout=self.stderr, stderr=self.stderr, on_record=self._on_record, done=self._done)
                    self._compact(campaign)
                    if status != 0 or self.stored >= self.target:
                        break
            finally:
                self.bar.close()
                minutes = (time.monotonic() - t0) / 60.0
                made = self.stored - first
                print(f"[warmup] {made} samples in {minutes:.1f} min ({made / minutes if minutes else 0:.0f} "
                      f"per minute); {self.stored} stored", file=self.stderr)
        self.fit()
        return status

    def fit(self) -> None:
        data = load(self.out)
        for path, why in data.bad:
            print(f"[warmup] {path}: unreadable, left out ({why})", file=self.stderr)
        if len(data.samples) == 0:
            return
        Normaliser.fit(data.samples.terms).save(self.out / DATASET_NORMALISER)
        missions = len(set(data.missions.tolist()))
        print(f"[warmup] {len(data.samples)} samples from {missions} missions; reward normaliser -> "
              f"{self.out / DATASET_NORMALISER}", file=self.stderr)
