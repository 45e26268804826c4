"""H-step skill windows from the trajectory shards: loading, the split by trajectory, sampling.

A *skill* is H consecutive (state, action) pairs of one trajectory (paper, section 3.1). The
trajectories are read once into two flat arrays (rows in episode, then step order) plus each
trajectory's first row and length; a window is then just a start row, and a batch of windows
is one fancy-indexing gather ``obs[start[:, None] + arange(H)]``: no Python loop per window.

- The train/validation split is by trajectory (a held-out trajectory contributes no window to
  training), seeded.
- An epoch draws ``windows_per_trajectory`` windows uniformly from every training trajectory
  (start uniform over the trajectory's valid starts), in a seeded random order. The reference
  code draws one random window per trajectory and "epoch".
- Validation windows are drawn once, seeded, from the held-out trajectories (at most
  ``val_windows``) and stay fixed for every epoch, so per-epoch validation curves are comparable.
- Normalisation statistics (per-dimension mean/std of the training states) are computed here and
  stored with the model (``pipeline.skills.model``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.data.shards import read_table

STD_FLOOR = 1e-3
"""Features whose training std is below this are (near-)constant in the data (e.g. the goal's
height, always the table top at collection time): they are only centred, not scaled (std := 1).
Scaling them by a floored std would turn a downstream change (the tray's or the blue block's
height, a few cm) into tens of standard deviations at the networks' input."""


@dataclass(frozen=True)
class Trajectories:
    """All kept trajectories of a data set as flat row arrays."""

    obs: np.ndarray
    """(rows, obs_dim) float32: the state each action was executed in."""
    act: np.ndarray
    """(rows, act_dim) float32: the action column the model learns (``skills.action_target``):
    the executed, noisy action (the paper) or the controller's own, before the noise."""
    starts: np.ndarray
    """(trajectories,) int64: first row of each trajectory."""
    lengths: np.ndarray
    """(trajectories,) int64: rows of each trajectory."""
    episodes: np.ndarray
    """(trajectories,) int64: the data set's episode index of each trajectory."""

    @property
    def obs_dim(self) -> int:
        return self.obs.shape[1]

    @property
    def act_dim(self) -> int:
        return self.act.shape[1]

    def __len__(self) -> int:
        return len(self.starts)

    def subset(self, index: np.ndarray) -> "Trajectories":
        """The trajectories ``index`` (rows stay shared with the parent: no copy)."""
        return Trajectories(self.obs, self.act, self.starts[index], self.lengths[index],
                            self.episodes[index])


ACTION_COLUMNS = {"executed": "action", "controller": "controller_action"}
"""``skills.action_target`` -> the trajectory column it reads (pipeline/data/schema.py)."""


def from_table(table, action_target: str = "executed") -> Trajectories:
    """Trajectories from a pyarrow table with the trajectory schema (rows in episode order);
    ``action_target`` picks the action column (``ACTION_COLUMNS``)."""
    episode = table.column("episode").to_numpy()
    obs = _fixed_size_to_numpy(table.column("observation"))
    act = _fixed_size_to_numpy(table.column(ACTION_COLUMNS[action_target]))
    if len(episode) == 0:
        raise ValueError("the data set has no rows")
    if np.any(np.diff(episode) < 0):
        order = np.argsort(episode, kind="stable")  # shards are in order; be safe anyway
        episode, obs, act = episode[order], obs[order], act[order]
    boundaries = np.flatnonzero(np.diff(episode)) + 1
    starts = np.concatenate([[0], boundaries]).astype(np.int64)
    lengths = np.diff(np.concatenate([starts, [len(episode)]])).astype(np.int64)
    return Trajectories(obs, act, starts, lengths, episode[starts].astype(np.int64))


def load_trajectories(directory: str | Path, check: bool = True,
                      action_target: str = "executed") -> Trajectories:
    """Read a finished data set folder (``pipeline.data.shards``). ``check``: every shard must
    match its checksum in the manifest first (``DatasetError`` naming the shard): whatever
    trains on a data set never trains on a shard that changed after collection.
    ``action_target``: which action the trajectories carry (``from_table``)."""

    column = ACTION_COLUMNS[action_target]
    return from_table(read_table(directory, columns=["episode", "observation", column],
                                 check=check), action_target)


def _fixed_size_to_numpy(column) -> np.ndarray:
    column = column.combine_chunks() if hasattr(column, "combine_chunks") else column
    width = column.type.list_size
    flat = column.flatten().to_numpy(zero_copy_only=False)
    return np.ascontiguousarray(flat.reshape(-1, width), dtype=np.float32)


def split_by_trajectory(
    trajs: Trajectories, horizon: int, val_fraction: float, rng: np.random.Generator
) -> tuple[Trajectories, Trajectories]:
    """Seeded train/validation split of the trajectories that hold at least one window."""
    usable = np.flatnonzero(trajs.lengths >= horizon)
    if len(usable) < 2:
        raise ValueError(
            f"need at least 2 trajectories with >= {horizon} steps, found {len(usable)}"
        )
    perm = rng.permutation(usable)
    n_val = min(max(1, int(round(val_fraction * len(perm)))), len(perm) - 1)
    return trajs.subset(np.sort(perm[n_val:])), trajs.subset(np.sort(perm[:n_val]))


def sample_starts(
    trajs: Trajectories, horizon: int, per_trajectory: int, rng: np.random.Generator
) -> np.ndarray:
    """Start rows of ``per_trajectory`` uniform windows from every trajectory, shuffled."""
    starts = np.repeat(trajs.starts, per_trajectory)
    n_valid = np.repeat(trajs.lengths - horizon + 1, per_trajectory)
    offsets = np.floor(rng.random(len(starts)) * n_valid).astype(np.int64)
    return rng.permutation(starts + offsets)


def _ranges(firsts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Concatenated ``arange(first, first + count)`` for every pair, without a Python loop."""
    within = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    return np.repeat(firsts, counts) + within


def all_starts(trajs: Trajectories, horizon: int) -> np.ndarray:
    """Start rows of every window of every trajectory."""
    return _ranges(trajs.starts, trajs.lengths - horizon + 1)


def rows(trajs: Trajectories) -> np.ndarray:
    """Every row of the trajectories."""
    return _ranges(trajs.starts, trajs.lengths)


def validation_starts(
    trajs: Trajectories, horizon: int, max_windows: int, rng: np.random.Generator
) -> np.ndarray:
    """Fixed validation windows: all of them, or ``max_windows`` drawn without replacement."""
    starts = all_starts(trajs, horizon)
    if len(starts) > max_windows:
        starts = np.sort(rng.choice(starts, size=max_windows, replace=False))
    return starts


def gather(trajs: Trajectories, starts: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """The windows at ``starts``: states (B, H, obs_dim) and actions (B, H, act_dim)."""
    rows = starts[:, None] + np.arange(horizon)[None, :]
    return trajs.obs[rows], trajs.act[rows]


def normalization_stats(trajs: Trajectories) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension mean and std of the trajectories' states (std 1 where below ``STD_FLOOR``)."""
    obs = trajs.obs[rows(trajs)].astype(np.float64)
    std = obs.std(0)
    return obs.mean(0).astype(np.float32), np.where(std < STD_FLOOR, 1.0, std).astype(np.float32)
