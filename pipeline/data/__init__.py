"""Trajectory data: the Parquet schema (``schema``) and the shard writer/reader (``shards``)."""

from pipeline.data.schema import COLUMNS, SCHEMA_VERSION, trajectory_schema
from pipeline.data.shards import (
    DatasetError,
    open_dataset,
    read_manifest,
    read_table,
    verify,
)

__all__ = [
    "COLUMNS",
    "SCHEMA_VERSION",
    "DatasetError",
    "open_dataset",
    "read_manifest",
    "read_table",
    "trajectory_schema",
    "verify",
]
