"""Small parameter sets for the collection tests, and writing them where a stage reads them."""

from __future__ import annotations

import copy
from pathlib import Path

import yaml

from pipeline.paths import REPO_ROOT
from pipeline.config import load_params


def small_collect(scale: str, episodes: int, per_shard: int, per_task: int, **collect) -> dict:
    """``scale``'s parameters as a plain dict, with a block data set of ``episodes`` episodes in
    shards of ``per_shard``, two actors and 2 CPUs; ``collect`` overrides more collect keys."""
    p = load_params(REPO_ROOT / "params.yaml", scale=scale).model_dump(mode="json")
    p["scale"] = scale
    p["run"]["num_cpus"] = 2  # sizes only the embedded cluster
    c = p["collect"]
    c["datasets"]["block"]["episodes"] = episodes
    c["datasets"]["hook"]["episodes"] = 4
    c.update(episodes_per_shard=per_shard, episodes_per_task=per_task, num_actors=2)
    c.update(collect)
    return p


def write_params(directory: Path, d: dict) -> Path:
    """``d`` as a parameter file (plus the empty overlay its scale names) for the stage."""
    (directory / "params").mkdir(parents=True, exist_ok=True)
    (directory / "params" / f"{d['scale']}.yaml").write_text("{}\n")
    path = directory / "params.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


def with_value(data: dict, path: tuple, value) -> dict:
    """A deep copy of the parameter tree ``data`` with ``value`` at ``path`` (keys or indices)."""
    data = copy.deepcopy(data)
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return data
