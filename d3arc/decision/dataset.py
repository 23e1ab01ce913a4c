"""The warm-up dataset on disk: Parquet shards of (state, action, reward terms) samples, with the schema
below and each mission's provenance in every row.

    DIR/shards/<mission id>.parquet     one mission's samples, written as soon as the mission ends
    DIR/shards/<batch>.parquet          a finished batch's missions, merged by ``compact`` (e.g. b0000)
    DIR/normaliser.json                 the reward terms' statistics fitted on the dataset

Every shard is written to a temporary name (``.<name>.parquet.tmp``) and renamed: it is there whole or
not at all. A batch shard lists the missions it holds and each one's row count in its footer (the
schema metadata key ``d3arc.missions``, JSON ``{mission id: rows}``; a mission with no sample is listed
with 0), so that what is stored is known from footers alone. A mission's rows come from one file only:
a batch shard that lists it wins over a per-mission shard of it, which is a leftover of a compaction cut
short (``compact`` removes it the next time). ``load(DIR)`` reads every shard; one that is truncated or
corrupt is named in ``Loaded.bad`` and the rest still loads. Columns (units in each field's metadata):

    mission, seed, robots, strategy, code_version, scenario_sha256     where the row came from
    rc_x_m .. rc_timestep_prev_s, rc_action_dx_m .. rc_action_tilt_deg    the RC network's 13 inputs
    robot_yaw_deg .. robot_timestep_prev_s,
    robot_action_offload, robot_action_full, robot_action_quantized      the robot network's 11 inputs
    eta, constr, time_s, ap                                           the raw reward terms

Units: m (positions, offsets, distances), deg (yaw, tilt), s (durations), Hz (bandwidth), bit/s (rate),
1 (CPU frequency ratio, SCS, penalties), flag (the one-hot robot action).
"""

from __future__ import annotations

import json
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .samples import TERM_KEYS, Samples
from .state import ONBOARD_MODELS, RC_ACTION_FIELDS, RC_STATE_FIELDS, ROBOT_STATE_FIELDS

_UNITS = {"x_m": "m", "y_m": "m", "z_m": "m", "dx_m": "m", "dy_m": "m", "dz_m": "m", "yaw_deg": "deg",
          "dyaw_deg": "deg", "tilt_deg": "deg", "distance_to_rc_m": "m", "timestep_prev_s": "s",
          "bandwidth_hz": "Hz", "rate_bps": "bit/s", "cpu_freq_ratio": "1", "eta_prev": "1", "eta": "1",
          "constr": "1", "time_s": "s", "ap": "1", "offload": "flag", "full": "flag", "quantized": "flag"}

# The reward normaliser fitted on a dataset, in the dataset's folder.
DATASET_NORMALISER = "normaliser.json"

RC_COLUMNS = (*(f"rc_{f}" for f in RC_STATE_FIELDS), *(f"rc_action_{f}" for f in RC_ACTION_FIELDS))
ROBOT_COLUMNS = (*(f"robot_{f}" for f in ROBOT_STATE_FIELDS),
                 *(f"robot_action_{f}" for f in ("offload", *ONBOARD_MODELS)))
TERM_COLUMNS = TERM_KEYS
PROVENANCE = (("mission", pa.string()), ("seed", pa.int64()), ("robots", pa.int32()), ("strategy", pa.string()),
              ("code_version", pa.string()), ("scenario_sha256", pa.string()))
MISSIONS_KEY = b"d3arc.missions"


def _field(name: str) -> pa.Field:
    base = name
    for prefix in ("rc_action_", "robot_action_", "rc_", "robot_"):
        if name.startswith(prefix):
            base = name[len(prefix):]
            break
    return pa.field(name, pa.float64(), nullable=False, metadata={"unit": _UNITS.get(base, "")})


SCHEMA = pa.schema([pa.field(n, t, nullable=False) for n, t in PROVENANCE]
                   + [_field(n) for n in (*RC_COLUMNS, *ROBOT_COLUMNS, *TERM_COLUMNS)],
                   metadata={"format": "d3arc warm-up samples, version 1"})

# Measured on 2349 real samples (132 missions) merged into one file: dictionary pages pay only for the
# provenance and the one-hot flags; on the measured floats they cost 14 % over plain zstd. Level 9 is
# within 1 % of level 19 at a third of its write time. One row group per file.
WRITE_OPTIONS = {"compression": "zstd", "compression_level": 9,
                 "use_dictionary": [*(n for n, _ in PROVENANCE), *ROBOT_COLUMNS[-3:]]}


@dataclass(frozen=True)
class Provenance:
    mission: str
    seed: int
    robots: int
    strategy: str
    code_version: str
    scenario_sha256: str


def _write_atomically(table: pa.Table, path: Path, *, durable: bool = False) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(table, tmp, **WRITE_OPTIONS)
    if durable:
        # A compaction deletes the per-mission shards next: the merged file must be on disk first.
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
    os.replace(tmp, path)
    if durable:
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def write_shard(folder: Path, name: str, samples: Samples, where: Provenance) -> Path:
    """One mission's samples as ``folder/<name>.parquet``, atomically."""
    folder.mkdir(parents=True, exist_ok=True)
    n = len(samples)
    cols = {k: [getattr(where, k)] * n for k, _ in PROVENANCE}
    for block, names in ((samples.rc, RC_COLUMNS), (samples.robot, ROBOT_COLUMNS), (samples.terms, TERM_COLUMNS)):
        for j, c in enumerate(names):
            cols[c] = np.asarray(block[:, j], dtype=np.float64)
    path = folder / f"{name}.parquet"
    _write_atomically(pa.table(cols, schema=SCHEMA), path)
    return path


def shard_rows(path: Path) -> int:
    """The sample count of a shard from its footer alone (no data read)."""
    return pq.read_metadata(path).num_rows


@dataclass(frozen=True)
class _Shard:
    path: Path
    missions: dict[str, int]      # mission id -> rows
    batch: bool


_UNREADABLE = (OSError, ValueError, pa.ArrowException)


def _footer(path: Path) -> _Shard:
    meta = pq.read_metadata(path)
    listed = (meta.metadata or {}).get(MISSIONS_KEY)
    if listed is None:
        return _Shard(path, {path.stem: meta.num_rows}, False)
    missions = json.loads(listed)
    if not isinstance(missions, dict) or not all(isinstance(v, int) and v >= 0 for v in missions.values()):
        raise ValueError(f"its {MISSIONS_KEY.decode()} footer entry is not a {{mission: rows}} map")
    if sum(missions.values()) != meta.num_rows:
        raise ValueError(f"its footer lists {sum(missions.values())} rows of missions but it holds {meta.num_rows}")
    return _Shard(path, missions, True)


def _read(shard: _Shard) -> pa.Table:
    table = pq.read_table(shard.path)
    if not table.schema.equals(SCHEMA, check_metadata=False):
        raise ValueError("its columns are not the warm-up schema's")
    if shard.batch:
        found = Counter(table.column("mission").to_pylist())
        if found != Counter({m: n for m, n in shard.missions.items() if n}):
            raise ValueError("its rows' missions are not the ones its footer lists")
    return table.cast(SCHEMA)       # one schema (and its metadata) for every table, so they concatenate


def _by_mission(tables: list[pa.Table]) -> pa.Table:
    """Rows ordered by mission id, each mission's in the order written: the same table whether the
    missions sit in per-mission shards or in batch shards."""
    table = pa.concat_tables(tables) if tables else SCHEMA.empty_table()
    order = np.argsort(table.column("mission").to_numpy(zero_copy_only=False), kind="stable")
    return table.take(pa.array(order, type=pa.int64()))


@dataclass
class _Resolved:
    shards: list[tuple[_Shard, pa.Table | None]]    # the files that count, each mission in one of them
    leftovers: list[Path]                           # per-mission shards of missions a batch shard holds
    bad: list[tuple[Path, str]]


def _resolve(folder: Path, read_rows: bool) -> _Resolved:
    footers, bad = [], []
    for path in sorted(folder.glob("*.parquet")):
        try:
            footers.append(_footer(path))
        except _UNREADABLE as exc:
            bad.append((path, str(exc)))
    holder: dict[str, Path] = {}
    chosen, leftovers = [], []
    # Batch shards first (names sorted within each kind): a mission they hold is theirs.
    for shard in sorted(footers, key=lambda s: not s.batch):
        taken = [m for m in shard.missions if m in holder]
        if taken and not shard.batch:
            leftovers.append(shard.path)
            continue
        if taken:
            bad.append((shard.path, f"mission {taken[0]} is also in {holder[taken[0]].name}"))
            continue
        table = None
        if read_rows:
            try:
                table = _read(shard)
            except _UNREADABLE as exc:
                bad.append((shard.path, str(exc)))
                continue
        holder.update(dict.fromkeys(shard.missions, shard.path))
        chosen.append((shard, table))
    return _Resolved(chosen, leftovers, sorted(bad))


@dataclass
class Inventory:
    missions: dict[str, int]                 # every stored mission's sample count, each mission once
    leftovers: list[Path]                    # per-mission shards a batch shard supersedes (not counted)
    bad: list[tuple[Path, str]]              # shards whose footer could not be read, and why

    @property
    def samples(self) -> int:
        return sum(self.missions.values())


def inventory(folder: Path) -> Inventory:
    """What the shards in ``folder`` hold, from their footers alone (no data read)."""
    resolved = _resolve(Path(folder), read_rows=False)
    missions = {m: n for shard, _ in resolved.shards for m, n in shard.missions.items()}
    return Inventory(missions, resolved.leftovers, resolved.bad)


@dataclass
class Compaction:
    path: Path                               # the batch shard (absent when none of the missions is stored)
    merged: list[str]                        # missions moved into it by this call
    removed: list[Path]                      # per-mission shards (and stale temporaries) deleted
    bad: list[tuple[Path, str]]              # shards left where they are because they could not be read


def compact(folder: Path, name: str, missions: Iterable[str]) -> Compaction:
    """Merge the per-mission shards of ``missions`` in ``folder`` into the batch shard
    ``folder/<name>.parquet`` (with what it already holds), written atomically and synced, and only
    then delete the per-mission shards of every mission it holds. Safe to run again at any point: a
    mission already in the batch shard is not merged twice, and its leftover shard is deleted. An
    unreadable batch shard leaves everything in place; an unreadable per-mission shard stays, named."""
    folder = Path(folder)
    wanted = sorted(set(missions))
    target = folder / f"{name}.parquet"
    existing = None
    if target.exists():
        try:
            existing = _footer(target)
            if not existing.batch:
                raise ValueError("it is a mission's shard, not a batch shard; give the batch another name")
        except _UNREADABLE as exc:
            return Compaction(target, [], [], [(target, str(exc))])
    held = dict(existing.missions) if existing else {}
    leftovers = [p for p in (folder / f"{m}.parquet" for m in sorted(held)) if p != target and p.exists()]
    tables: list[pa.Table] = []
    if existing and (leftovers or any(m not in held and (folder / f"{m}.parquet").exists() for m in wanted)):
        # Read whole before anything is merged into it or deleted because of it; a batch shard with
        # nothing to do costs only its footer.
        try:
            tables.append(_read(existing))
        except _UNREADABLE as exc:
            return Compaction(target, [], [], [(target, str(exc))])
    merged, bad = {}, []
    for mission in wanted:
        path = folder / f"{mission}.parquet"
        if mission in held or not path.exists():
            continue
        try:
            shard = _footer(path)
            if shard.batch:
                raise ValueError(f"it is a batch shard, not mission {mission}'s")
            tables.append(_read(shard))
        except _UNREADABLE as exc:
            bad.append((path, str(exc)))
            continue
        merged[mission] = tables[-1].num_rows
    if merged:
        held.update(merged)
        listing = json.dumps(dict(sorted(held.items())), separators=(",", ":")).encode()
        table = _by_mission(tables).replace_schema_metadata({**SCHEMA.metadata, MISSIONS_KEY: listing})
        _write_atomically(table, target, durable=True)
    removed = []
    stale = [folder / f".{m}.parquet.tmp" for m in wanted] + [target.with_name(f".{target.name}.tmp")]
    for path in [folder / f"{m}.parquet" for m in sorted(held)] + stale:
        if path != target and path.exists():
            path.unlink()
            removed.append(path)
    return Compaction(target, sorted(merged), removed, bad)


@dataclass
class Loaded:
    samples: Samples
    missions: np.ndarray                     # the mission id of every row (for splits by mission)
    table: pa.Table
    bad: list[tuple[Path, str]] = field(default_factory=list)   # shards that could not be read, and why


def load(folder: Path) -> Loaded:
    """Every stored sample of the dataset ``folder`` (per-mission and batch shards, each mission once),
    rows ordered by mission id."""
    resolved = _resolve(Path(folder) / "shards", read_rows=True)
    table = _by_mission([t for _, t in resolved.shards])

    def block(names):
        return np.column_stack([table.column(c).to_numpy() for c in names]) if table.num_rows else \
            np.zeros((0, len(names)))
    samples = Samples(block(RC_COLUMNS), block(ROBOT_COLUMNS), block(TERM_COLUMNS))
    return Loaded(samples, table.column("mission").to_numpy(zero_copy_only=False), table, resolved.bad)
