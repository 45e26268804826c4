"""Trajectory schema and the shard writer/reader (pipeline/data), without Ray or envs."""

from __future__ import annotations

import hashlib

import numpy as np
import pyarrow as pa
import pytest

from pipeline.data import shards as shard_io
from pipeline.data.schema import COLUMNS, fixed_size_column, trajectory_schema


def table(episodes: list[int], length: int = 3, obs_dim: int = 5) -> pa.Table:
    n = len(episodes) * length
    rng = np.random.default_rng(sum(episodes))
    cols = {
        "episode": pa.array(np.repeat(episodes, length).astype(np.int64)),
        "step": pa.array(np.tile(np.arange(length), len(episodes)).astype(np.int32)),
        "observation": fixed_size_column(rng.normal(size=(n, obs_dim)), obs_dim),
        "action": fixed_size_column(rng.uniform(-1, 1, size=(n, 4)), 4),
        "controller_action": fixed_size_column(rng.uniform(-1, 1, size=(n, 4)), 4),
        "controller": pa.array(["push"] * n),
        "success": pa.array([True] * n),
        "length": pa.array(np.full(n, length, np.int32)),
        "episode_seed": pa.array(np.repeat(episodes, length).astype(np.int64) * 7),
    }
    return pa.Table.from_arrays(list(cols.values()), schema=trajectory_schema(obs_dim, 4, "t"))


def finish(directory, entries):
    shard_io.write_json_atomic(directory / shard_io.MANIFEST, {"shards": entries})


def test_schema_columns():
    schema = trajectory_schema(7, 4, "block")
    assert tuple(schema.names) == COLUMNS
    assert schema.field("observation").type == pa.list_(pa.float32(), 7)
    assert schema.metadata[b"reskill.dataset"] == b"block"


def test_write_and_read_in_shard_order(tmp_path):
    entries = []
    for k in (2, 0, 1):  # written out of order, read in index order
        entry = shard_io.write_shard(tmp_path, k, table([3 * k, 3 * k + 1]))
        entries.append({"index": k, **entry})
        written = (tmp_path / entry["file"]).read_bytes()
        assert entry["sha256"] == hashlib.sha256(written).hexdigest()
    assert not list(tmp_path.glob(".*.tmp"))  # the temporary names are gone
    with pytest.raises(shard_io.DatasetError, match="did not finish"):
        shard_io.read_table(tmp_path)
    finish(tmp_path, entries)
    t = shard_io.read_table(tmp_path)
    assert t["episode"].to_pylist() == [0, 0, 0, 1, 1, 1, 3, 3, 3, 4, 4, 4, 6, 6, 6, 7, 7, 7]
    assert t.schema.field("action").type == pa.list_(pa.float32(), 4)


def test_writing_the_same_table_gives_the_same_bytes(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a = shard_io.write_shard(tmp_path / "a", 0, table([1, 2]))
    b = shard_io.write_shard(tmp_path / "b", 0, table([1, 2]))
    assert a["sha256"] == b["sha256"]


def test_verify_detects_a_changed_shard(tmp_path):
    entry = {"index": 0, **shard_io.write_shard(tmp_path, 0, table([0]))}
    finish(tmp_path, [entry])
    shard_io.verify(tmp_path)
    path = tmp_path / entry["file"]
    path.write_bytes(path.read_bytes()[:-1] + b"x")
    with pytest.raises(shard_io.DatasetError, match="checksum"):
        shard_io.verify(tmp_path)
    path.unlink()
    with pytest.raises(shard_io.DatasetError, match="missing"):
        shard_io.open_dataset(tmp_path, check=True)
