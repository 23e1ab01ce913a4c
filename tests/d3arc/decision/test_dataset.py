"""The warm-up dataset's shards: what is written reads back with its schema and provenance, and a
broken shard is named while the rest still loads."""

from __future__ import annotations

import numpy as np

from d3arc.decision.dataset import RC_COLUMNS, ROBOT_COLUMNS, SCHEMA, Provenance, load, shard_rows, write_shard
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
