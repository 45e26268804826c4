"""Parquet shards of trajectories and the manifest beside them.

A data set is a folder ``<dir>/`` holding ``shard-NNNNN.parquet`` files (zstd, one contiguous
range of episode indices each) and ``manifest.json``. The manifest is written last, atomically,
once every shard is there; it lists per shard the file, the episode range, the row count and
the sha256 of the file, plus the parameters the data was collected with and totals. While a
collection is in progress the same record lives in ``progress.json`` instead, so an interrupted
run can tell which shards are complete; a folder without ``manifest.json`` is not a finished
data set.

Readers: ``open_dataset(dir)`` (a ``pyarrow.dataset.Dataset`` over the shards in index order)
and ``read_table(dir)``; ``verify(dir)`` re-checks every shard's checksum.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq

MANIFEST = "manifest.json"
PROGRESS = "progress.json"
SHARD_GLOB = "shard-*.parquet"
COMPRESSION = "zstd"


class DatasetError(RuntimeError):
    """A data set folder is incomplete, or a shard does not match its manifest entry."""


def shard_name(index: int) -> str:
    return f"shard-{index:05d}.parquet"


def sha256_file(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_shard(directory: str | Path, index: int, table: pa.Table) -> dict[str, Any]:
    """Write ``table`` as shard ``index``: to a temporary name, fsync, then rename.

    Returns its manifest entry fields: file, rows, bytes, sha256.
    """
    directory = Path(directory)
    final = directory / shard_name(index)
    tmp = directory / f".{final.name}.tmp"
    pq.write_table(table, tmp, compression=COMPRESSION, row_group_size=max(len(table), 1))
    _fsync(tmp)
    os.replace(tmp, final)
    return {
        "file": final.name,
        "rows": len(table),
        "bytes": final.stat().st_size,
        "sha256": sha256_file(final),
    }


def write_json_atomic(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as JSON to ``path`` so that a reader sees the old file or the new one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=False) + "\n")
    _fsync(tmp)
    os.replace(tmp, path)


def read_json(path: str | Path) -> dict[str, Any] | None:
    """The JSON object in ``path``, or None if it is missing or unreadable."""
    try:
        obj = json.loads(Path(path).read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None
    return obj if isinstance(obj, dict) else None


def read_manifest(directory: str | Path) -> dict[str, Any]:
    manifest = read_json(Path(directory) / MANIFEST)
    if manifest is None:
        raise DatasetError(
            f"{directory} has no readable {MANIFEST}: the data set is missing or its collection "
            "did not finish (run the collect stage again to complete it)"
        )
    return manifest


def shard_paths(directory: str | Path, manifest: dict[str, Any] | None = None) -> list[Path]:
    """The shard files of a finished data set, in shard (= episode) order."""
    manifest = read_manifest(directory) if manifest is None else manifest
    shards = sorted(manifest["shards"], key=lambda s: s["index"])
    return [Path(directory) / s["file"] for s in shards]


def verify(directory: str | Path) -> dict[str, Any]:
    """Check every shard against the manifest (existence, sha256); return the manifest."""
    manifest = read_manifest(directory)
    fix = (f"`dvc checkout` restores the collected data, `dvc repro -f collect@"
           f"{Path(directory).name}` collects it again")
    for entry in manifest["shards"]:
        path = Path(directory) / entry["file"]
        if not path.exists():
            raise DatasetError(f"{path} is listed in the manifest but missing; {fix}")
        if sha256_file(path) != entry["sha256"]:
            raise DatasetError(f"{path} does not match its checksum in the manifest (it changed "
                               f"after collection); {fix}")
    return manifest


def open_dataset(directory: str | Path, check: bool = False) -> ds.Dataset:
    """A ``pyarrow.dataset`` over a finished data set's shards, in episode order.

    ``check=True`` verifies every shard's sha256 first.
    """
    manifest = verify(directory) if check else read_manifest(directory)
    return ds.dataset([str(p) for p in shard_paths(directory, manifest)], format="parquet")


def read_table(directory: str | Path, columns: list[str] | None = None,
               check: bool = False) -> pa.Table:
    """The whole data set as one table (rows in episode, then step order); ``check=True``
    verifies every shard's sha256 first."""
    return open_dataset(directory, check=check).to_table(columns=columns)


def _fsync(path: Path) -> None:
    with open(path, "rb") as f:
        os.fsync(f.fileno())
