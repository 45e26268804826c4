"""A small synthetic trajectory data set in the collection stage's format, for tests and
benchmarks that must not wait for MuJoCo.

A point "gripper" moves with proportional control (gain 5, 5 cm per action unit) either
towards the object (controller ``reach``, gripper open) or towards the goal (``carry``, gripper
closed), with Gaussian action noise, in a 28-D observation laid out like the block tasks
(``grip_pos`` 0:3, ``object_pos`` 3:6, ``goal`` 25:28, the rest small noise). The actions depend
on the state and on which controller acts, so a skill embedding has something to find.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa

from pipeline.data.schema import fixed_size_column, trajectory_schema
from pipeline.data.shards import write_json_atomic, write_shard

OBS_DIM, ACT_DIM = 28, 4


def episode(rng: np.random.Generator, length: int, controller: int) -> tuple[np.ndarray, np.ndarray]:
    obs = np.zeros((length, OBS_DIM), np.float32)
    act = np.zeros((length, ACT_DIM), np.float32)
    grip = rng.uniform(-0.15, 0.15, 3)
    obj = rng.uniform(-0.15, 0.15, 3)
    goal = rng.uniform(-0.15, 0.15, 3)
    for t in range(length):
        obs[t, 0:3], obs[t, 3:6], obs[t, 25:28] = grip, obj, goal
        obs[t, 6:9] = obj - grip
        obs[t, 9:25] = rng.normal(0, 0.01, 16)
        target = obj if controller == 0 else goal
        a = np.clip(5.0 * (target - grip) + rng.normal(0, 0.1, 3), -1, 1)
        act[t, :3] = a
        act[t, 3] = 1.0 if controller == 0 else -1.0
        grip = grip + 0.05 * a
    return obs, act


def write_dataset(directory: str | Path, episodes: int = 200, seed: int = 0,
                  min_length: int = 12, max_length: int = 40, name: str = "synthetic",
                  episodes_per_shard: int = 100) -> Path:
    """Write ``episodes`` synthetic trajectories as shards + ``manifest.json`` under ``directory``."""

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    schema = trajectory_schema(OBS_DIM, ACT_DIM, name)
    entries = []
    for shard, first in enumerate(range(0, episodes, episodes_per_shard)):
        cols = {k: [] for k in ("episode", "step", "obs", "act", "ctrl", "len")}
        for e in range(first, min(first + episodes_per_shard, episodes)):
            n = int(rng.integers(min_length, max_length + 1))
            c = int(rng.integers(2))
            o, a = episode(rng, n, c)
            cols["episode"].append(np.full(n, e, np.int64))
            cols["step"].append(np.arange(n, dtype=np.int32))
            cols["obs"].append(o)
            cols["act"].append(a)
            cols["ctrl"] += ["reach" if c == 0 else "carry"] * n
            cols["len"].append(np.full(n, n, np.int32))
        act = np.concatenate(cols["act"])
        rows = len(act)
        table = pa.Table.from_arrays(
            [
                pa.array(np.concatenate(cols["episode"])),
                pa.array(np.concatenate(cols["step"])),
                fixed_size_column(np.concatenate(cols["obs"]), OBS_DIM),
                fixed_size_column(act, ACT_DIM),
                fixed_size_column(act, ACT_DIM),
                pa.array(cols["ctrl"], pa.string()),
                pa.array(np.ones(rows, bool)),
                pa.array(np.concatenate(cols["len"])),
                pa.array(np.concatenate(cols["episode"])),
            ],
            schema=schema,
        )
        entry = write_shard(directory, shard, table)
        entry.update(index=shard, episodes=[first, min(first + episodes_per_shard, episodes)])
        entries.append(entry)
    manifest = {
        "dataset": name, "complete": True, "fingerprint": f"synthetic-{seed}-{episodes}",
        "shards": entries,
        "totals": {"episodes": episodes, "rows": int(sum(e["rows"] for e in entries))},
    }
    write_json_atomic(directory / "manifest.json", manifest)
    return directory
