"""The trajectory table: one row per executed env step, episodes in index order.

| column            | Arrow type                      | meaning                                                    |
| ----------------- | ------------------------------- | ---------------------------------------------------------- |
| episode           | int64                           | episode index in the data set (0 .. episodes-1); episodes that were not kept leave gaps |
| step              | int32                           | step index within the episode (0 .. length-1)              |
| observation       | fixed_size_list<float32>[obs]   | the state the action was executed in                       |
| action            | fixed_size_list<float32>[act]   | the executed action: clip(controller + noise, -1, 1)       |
| controller_action | fixed_size_list<float32>[act]   | the controller's own action, clipped to [-1, 1], before noise |
| controller        | string                          | name of the controller that acted (``push``, ...)          |
| success           | bool                            | the episode ended in success (same on every row of it)     |
| length            | int32                           | the episode's number of rows                               |
| episode_seed      | int64                           | the seed that fixes everything random in the episode       |

Schema-level key/value metadata: ``reskill.schema_version``, ``reskill.dataset``.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

SCHEMA_VERSION = 1

COLUMNS = (
    "episode",
    "step",
    "observation",
    "action",
    "controller_action",
    "controller",
    "success",
    "length",
    "episode_seed",
)


def trajectory_schema(obs_dim: int, act_dim: int, dataset: str = "") -> pa.Schema:
    """The Arrow schema of a data set with ``obs_dim``-D observations and ``act_dim``-D actions."""
    fields = [
        pa.field("episode", pa.int64(), nullable=False),
        pa.field("step", pa.int32(), nullable=False),
        pa.field("observation", pa.list_(pa.float32(), obs_dim), nullable=False),
        pa.field("action", pa.list_(pa.float32(), act_dim), nullable=False),
        pa.field("controller_action", pa.list_(pa.float32(), act_dim), nullable=False),
        pa.field("controller", pa.string(), nullable=False),
        pa.field("success", pa.bool_(), nullable=False),
        pa.field("length", pa.int32(), nullable=False),
        pa.field("episode_seed", pa.int64(), nullable=False),
    ]
    metadata = {"reskill.schema_version": str(SCHEMA_VERSION), "reskill.dataset": dataset}
    return pa.schema(fields, metadata=metadata)


def fixed_size_column(values, width: int) -> pa.FixedSizeListArray:
    """A (rows, width) array as a fixed-size float32 list column, without a copy per row."""

    values = np.ascontiguousarray(values, dtype=np.float32)
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), width)
