"""The warm-up dataset's shards: what is written reads back with its schema and provenance, a broken
shard (a mission's or a batch's) is named while the rest still loads, and compacting missions into a
batch shard keeps every row once, whenever it is cut short."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq

from d3arc.decision.dataset import (RC_COLUMNS, ROBOT_COLUMNS, SCHEMA, Provenance, compact, inventory, load, shard_rows,
                                    write_shard)
from d3arc.decision.samples import Samples


def _samples(n: int, seed: int) -> Samples:
    g = np.random.default_rng(seed)
    return Samples(g.random((n, 13)), g.random((n, 11)), g.random((n, 4)))


def test_shards_read_back_with_their_provenance_and_a_broken_one_is_named(tmp_path):
    a, b = _samples(5, 1), _samples(3, 2)
    write_shard(tmp_path / "shards", "m-a", a, Provenance("m-a", 1, 2, "random", "abc", "f00"))
    pb = write_shard(tmp_path / "shards", "m-b", b, Provenance("m-b", 2, 4, "random", "abc", "f00"))
    assert shard_rows(pb) == 3
    (tmp_path / "shards" / "m-c.parquet").write_bytes(pb.read_bytes()[: len(pb.read_bytes()) // 2])  # torn
    loaded = load(tmp_path)
    assert [p.name for p, _ in loaded.bad] == ["m-c.parquet"]
    assert len(loaded.samples) == 8
    np.testing.assert_array_equal(loaded.samples.rc, np.vstack([a.rc, b.rc]))
    np.testing.assert_array_equal(loaded.samples.terms, np.vstack([a.terms, b.terms]))
    assert loaded.missions.tolist() == ["m-a"] * 5 + ["m-b"] * 3
    assert loaded.table.column("robots").to_pylist() == [2] * 5 + [4] * 3
    # 13 and 11 inputs, named, each with its unit.
    assert len(RC_COLUMNS) == 13 and len(ROBOT_COLUMNS) == 11
    assert SCHEMA.field("rc_action_dyaw_deg").metadata[b"unit"] == b"deg"
    assert SCHEMA.field("robot_rate_bps").metadata[b"unit"] == b"bit/s"
    assert not list((tmp_path / "shards").glob(".*.tmp"))


def _missions(shards, count: int, rows=lambda i: 2 + i % 4) -> dict[str, Samples]:
    """``count`` per-mission shards m00, m01, .. (seed i, robots 1 + i % 4); the samples of each."""
    written = {}
    for i in range(count):
        name = f"m{i:02d}"
        written[name] = _samples(rows(i), 100 + i)
        write_shard(shards, name, written[name], Provenance(name, i, 1 + i % 4, "random", f"v{i % 2}", f"sha{i}"))
    return written


def _rows(loaded) -> list[tuple]:
    return sorted(zip(*(loaded.table.column(c).to_pylist() for c in loaded.table.column_names)))


def test_compaction_keeps_every_row_with_its_provenance_and_removes_the_mission_shards(tmp_path):
    shards = tmp_path / "shards"
    written = _missions(shards, 6, rows=lambda i: 0 if i == 3 else i + 1)   # m03 ended with no sample
    before = load(tmp_path)
    result = compact(shards, "b0000", ["m00", "m01", "m02", "m03", "m04", "never-stored"])
    assert result.merged == ["m00", "m01", "m02", "m03", "m04"] and result.bad == []
    assert sorted(p.name for p in shards.iterdir()) == ["b0000.parquet", "m05.parquet"]
    after = load(tmp_path)
    assert not after.bad and _rows(after) == _rows(before)
    assert after.table.equals(before.table)      # the same order too: by mission, as written
    np.testing.assert_array_equal(after.samples.rc[after.missions == "m02"], written["m02"].rc)
    by_mission = {m: (s, r, c, h) for m, s, r, c, h in zip(*(after.table.column(k).to_pylist() for k in
                  ("mission", "seed", "robots", "code_version", "scenario_sha256")))}
    assert by_mission["m04"] == (4, 1, "v0", "sha4") and by_mission["m01"] == (1, 2, "v1", "sha1")
    assert after.table.schema.field("robot_rate_bps").metadata[b"unit"] == b"bit/s"
    # The footer alone says what is stored, the mission without a sample included.
    found = inventory(shards)
    assert found.missions == {"m00": 1, "m01": 2, "m02": 3, "m03": 0, "m04": 5, "m05": 6} and found.leftovers == []
    assert shard_rows(result.path) == 11
    # A second batch's missions join their own shard; the first is not rewritten.
    mtime = result.path.stat().st_mtime_ns
    assert compact(shards, "b0001", ["m05"]).merged == ["m05"]
    assert result.path.stat().st_mtime_ns == mtime and _rows(load(tmp_path)) == _rows(before)


def test_a_compaction_cut_short_neither_double_counts_nor_loses_and_is_finished_next_time(tmp_path):
    shards = tmp_path / "shards"
    _missions(shards, 4)
    saved = {p.name: p.read_bytes() for p in shards.glob("*.parquet")}
    before = load(tmp_path)
    # Cut before the rename: a temporary batch file beside every mission shard.
    (shards / ".b0000.parquet.tmp").write_bytes(b"PAR1 half a file")
    assert _rows(load(tmp_path)) == _rows(before) and not load(tmp_path).bad
    compact(shards, "b0000", ["m00", "m01", "m02", "m03"])
    # Cut after the rename, before (or while) deleting: the batch shard and leftovers of its missions.
    for name, data in saved.items():
        if name != "m01.parquet":
            (shards / name).write_bytes(data)
    leftovers = load(tmp_path)
    assert not leftovers.bad and len(leftovers.samples) == len(before.samples)
    assert _rows(leftovers) == _rows(before)
    found = inventory(shards)
    assert found.samples == len(before.samples)
    assert sorted(p.name for p in found.leftovers) == ["m00.parquet", "m02.parquet", "m03.parquet"]
    again = compact(shards, "b0000", ["m00", "m01", "m02", "m03"])
    assert again.merged == [] and sorted(p.name for p in again.removed) == ["m00.parquet", "m02.parquet",
                                                                           "m03.parquet"]
    assert [p.name for p in shards.iterdir()] == ["b0000.parquet"]
    assert _rows(load(tmp_path)) == _rows(before)


def test_a_corrupt_batch_shard_is_named_the_rest_loads_and_compaction_leaves_it_alone(tmp_path):
    shards = tmp_path / "shards"
    written = _missions(shards, 5)
    m00 = (shards / "m00.parquet").read_bytes()
    batch = compact(shards, "b0000", ["m00", "m01", "m02"]).path
    data = batch.read_bytes()
    batch.write_bytes(data[: len(data) // 2])                       # torn
    loaded = load(tmp_path)
    assert [p.name for p, _ in loaded.bad] == ["b0000.parquet"]
    assert sorted(set(loaded.missions.tolist())) == ["m03", "m04"]
    assert len(loaded.samples) == len(written["m03"]) + len(written["m04"])
    assert [p.name for p, _ in inventory(shards).bad] == ["b0000.parquet"]
    # Nothing is merged into it or deleted because of it: a leftover of its missions still loads.
    (shards / "m00.parquet").write_bytes(m00)
    result = compact(shards, "b0000", ["m00", "m03"])
    assert result.merged == [] and result.removed == [] and [p.name for p, _ in result.bad] == ["b0000.parquet"]
    assert (shards / "m03.parquet").exists() and batch.read_bytes() == data[: len(data) // 2]
    assert sorted(set(load(tmp_path).missions.tolist())) == ["m00", "m03", "m04"]


def test_a_batch_shard_whose_rows_disagree_with_its_footer_is_named_and_its_leftovers_kept(tmp_path):
    shards = tmp_path / "shards"
    _missions(shards, 2)
    m00 = (shards / "m00.parquet").read_bytes()
    batch = compact(shards, "b0000", ["m00", "m01"]).path
    table = pq.read_table(batch)
    pq.write_table(table.slice(0, table.num_rows - 1).replace_schema_metadata(table.schema.metadata), batch)
    assert "footer lists" in dict(load(tmp_path).bad)[batch]
    # Its footer reads, but a leftover is deleted only once the batch shard has read back whole.
    (shards / "m00.parquet").write_bytes(m00)
    result = compact(shards, "b0000", ["m00", "m01"])
    assert result.removed == [] and "footer lists" in dict(result.bad)[batch]
    assert load(tmp_path).missions.tolist() == ["m00"] * 2


def test_an_unreadable_mission_shard_stays_out_of_the_batch_and_is_named(tmp_path):
    shards = tmp_path / "shards"
    _missions(shards, 3)
    (shards / "m01.parquet").write_bytes(b"not parquet")
    result = compact(shards, "b0000", ["m00", "m01", "m02"])
    assert result.merged == ["m00", "m02"] and [p.name for p, _ in result.bad] == ["m01.parquet"]
    assert sorted(p.name for p in shards.iterdir()) == ["b0000.parquet", "m01.parquet"]
    assert [p.name for p, _ in load(tmp_path).bad] == ["m01.parquet"]
