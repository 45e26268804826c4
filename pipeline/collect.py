"""The collection stage: scripted controllers + Perlin noise in a collection env, on Ray actors.

``collect_dataset(params, name, out_dir)`` collects data set ``name`` (``params.collect.datasets``)
into ``out_dir`` as Parquet shards (``pipeline.data``), resuming whatever an earlier, interrupted
run of the same parameters left there.

Determinism: episode i of data set ``name`` gets the seed ``episode_seed(run.seed, name, i)``
(numpy ``SeedSequence`` with spawn key (hash(name), i)); that seed alone fixes the env reset,
the controller that acts and the noise. Shard k holds episodes ``[k E, (k + 1) E)`` with
``E = collect.episodes_per_shard``. So the data set does not depend on the number of actors,
on scheduling, or on how often the collection was interrupted.

Per episode: draw the controller by its weight, reset env and controller, draw the episode's
noise ``(T, 4)`` and the carry height of ``pick_and_place`` (``carry_height``); at every step
execute ``clip(clip(controller(obs)) + noise_t, -1, 1)`` and store it with the observation it
was executed in. The trajectory ends at the time limit or
``collect.steps_after_success`` steps after its first successful step (so that the data show the
controller settling and releasing at the goal); it is kept if it is longer than
``collect.horizon`` and, unless ``collect.keep_failed``, if it succeeded.

Resumption: after each shard, ``progress.json`` records its entry (rows, sha256) and the
parameters' fingerprint. A new run with the same fingerprint keeps every shard whose file
matches its checksum and collects the rest (a mismatching shard is collected again, with a
warning); a different fingerprint (seed, noise, env, controllers, ..., and the bytes of the collection
code: env, controller, noise and this module) starts over. The manifest
is written last; ``num_actors``, ``episodes_per_task`` and the episode count are not part of the
fingerprint (more episodes later only add shards, the last partial one is redone).
"""

from __future__ import annotations

import hashlib
import json
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

import pipeline.envs as envs
from pipeline import runtime
from pipeline.collect_params import DatasetParams
from pipeline.config import Params
from pipeline.controllers import APPLIES_TO, make_controller
from pipeline.controllers.pick_and_place import PickAndPlaceController
from pipeline.data import shards as shard_io
from pipeline.data.schema import SCHEMA_VERSION, fixed_size_column, trajectory_schema
from pipeline.envs import task_params
from pipeline.noise import perlin_noise

COLLECTOR_VERSION = 1
"""Version of the stored format/episode logic; part of the fingerprint (as is the code itself)."""


class CollectError(ValueError):
    """Bad collection parameters, found before any work starts; the message names the key."""


class ShardWarning(UserWarning):
    """Existing collection output was discarded (checksum mismatch or changed parameters)."""


# ---------------------------------------------------------------------------------------------
# seeds, parameters, fingerprint
# ---------------------------------------------------------------------------------------------


def _name_key(name: str) -> int:
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:4], "little")


def episode_seed(root_seed: int, dataset: str, index: int) -> int:
    """The seed of episode ``index`` of ``dataset``: a non-negative int64."""
    seq = np.random.SeedSequence(entropy=root_seed, spawn_key=(_name_key(dataset), index))
    return int(seq.generate_state(1, np.uint64)[0] >> np.uint64(1))


@dataclass(frozen=True)
class Plan:
    """A checked collection job: what to collect, and the facts read from the env."""

    name: str
    dataset: DatasetParams
    obs_dim: int
    act_dim: int
    max_steps: int
    episodes_per_shard: int

    @property
    def n_shards(self) -> int:
        return -(-self.dataset.episodes // self.episodes_per_shard)

    def shard_range(self, k: int) -> tuple[int, int]:
        """Episode indices ``[start, stop)`` of shard ``k``."""
        start = k * self.episodes_per_shard
        return start, min(start + self.episodes_per_shard, self.dataset.episodes)


def _env_params(params: Params, env_id: str) -> dict[str, Any]:
    """The task parameters of ``env_id`` only: other envs' parameters do not touch the data."""

    return task_params(env_id, params.envs).model_dump(mode="json")


def prepare(params: Params, name: str) -> Plan:
    """Check everything about collecting ``name`` that can be checked without Ray.

    Raises ``CollectError`` naming the parameter: an unknown data set or env, a controller that
    does not apply to the env, a horizon that no episode can exceed, a noise channel mask that
    does not fit the action. (Controller names and episode counts are checked when the params
    load, in ``pipeline.config``.)
    """
    datasets = params.collect.datasets
    if name not in datasets:
        known = ", ".join(sorted(datasets)) or "(none)"
        raise CollectError(f"collect.datasets has no data set {name!r}; known: {known}")
    dataset = datasets[name]
    where = f"collect.datasets.{name}"

    if dataset.env not in envs.ENV_IDS:
        raise CollectError(
            f"{where}.env = {dataset.env!r}: unknown env; known: {', '.join(envs.ENV_IDS)}"
        )
    for controller in dataset.controllers:
        if dataset.env not in APPLIES_TO[controller]:
            raise CollectError(
                f"{where}.controllers: {controller!r} does not apply to {dataset.env} "
                f"(it applies to {', '.join(APPLIES_TO[controller])})"
            )
    default_carry = DatasetParams.model_fields["carry_height"].default
    if "pick_and_place" not in dataset.controllers and dataset.carry_height != default_carry:
        raise CollectError(
            f"{where}.carry_height = {list(dataset.carry_height)}: only pick_and_place carries, "
            f"and this data set's controllers are {sorted(dataset.controllers)}"
        )
    env = envs.make_env(dataset.env, params.envs)
    try:
        obs_dim = int(np.prod(env.observation_space.shape))
        act_dim = int(np.prod(env.action_space.shape))
        max_steps = env.spec.max_episode_steps  # make_env always sets the task's time limit
    finally:
        env.close()
    if params.collect.horizon >= max_steps:
        raise CollectError(
            f"collect.horizon = {params.collect.horizon}: episodes of {dataset.env} last at most "
            f"{max_steps} steps, so no trajectory could be longer than the horizon"
        )
    if len(params.noise.channels) != act_dim:
        raise CollectError(
            f"noise.channels has {len(params.noise.channels)} entries; the action of "
            f"{dataset.env} has {act_dim} channels"
        )
    return Plan(name, dataset, obs_dim, act_dim, max_steps, params.collect.episodes_per_shard)


CODE_PATHS = ("envs", "controllers", "noise.py", "collect.py", "data/schema.py")
"""The code (under ``pipeline/``) whose every byte counts in the fingerprint: the code that
decides what is collected. DVC's dependencies of the stage are wider (all of ``pipeline/data``
and ``stages/collect.py``): a change there reruns the stage, which then keeps the shards whose
fingerprint still matches (e.g. after a change of the shard writer's compression)."""


def code_fingerprint() -> str:
    """sha256 over the collection code (``CODE_PATHS``) and the physics library versions."""
    import gymnasium_robotics
    import mujoco

    root = Path(__file__).resolve().parent
    digest = hashlib.sha256(f"mujoco {mujoco.__version__} "
                            f"gymnasium-robotics {gymnasium_robotics.__version__}".encode())
    for rel in CODE_PATHS:
        base = root / rel
        files = [base] if base.is_file() else sorted(base.rglob("*"))
        for path in files:
            if path.is_file() and "__pycache__" not in path.parts:
                digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def fingerprint_content(params: Params, plan: Plan) -> dict[str, Any]:
    """Everything that decides the content of the shards (and nothing that does not)."""
    c = params.collect
    return {
        "schema_version": SCHEMA_VERSION,
        "collector_version": COLLECTOR_VERSION,
        "code": code_fingerprint(),
        "seed": params.run.seed,
        "dataset": plan.name,
        "env": plan.dataset.env,
        "env_params": _env_params(params, plan.dataset.env),
        "controllers": dict(sorted(plan.dataset.controllers.items())),
        "carry_height": list(plan.dataset.carry_height),
        "noise": params.noise.model_dump(mode="json"),
        "horizon": c.horizon,
        "keep_failed": c.keep_failed,
        "steps_after_success": c.steps_after_success,
        "episodes_per_shard": c.episodes_per_shard,
    }


def fingerprint(content: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()


# ---------------------------------------------------------------------------------------------
# episodes
# ---------------------------------------------------------------------------------------------


@dataclass
class Chunk:
    """What a runner returns for a run of consecutive episodes."""

    summaries: list[dict[str, Any]] = field(default_factory=list)
    """Per episode: episode, seed, controller, success, length, kept."""
    observations: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    controller_actions: list[np.ndarray] = field(default_factory=list)


class EpisodeRunner:
    """Runs seeded episodes of one data set in one env; the body of a collection actor."""

    def __init__(self, params: Params, name: str):
        self.params = params
        self.name = name
        self.dataset = params.collect.datasets[name]
        self.env = envs.make_env(self.dataset.env, params.envs)
        self.names = sorted(self.dataset.controllers)
        weights = np.array([self.dataset.controllers[n] for n in self.names], dtype=np.float64)
        self.probabilities = weights / weights.sum()
        self.controllers = {n: make_controller(n) for n in self.names}
        self.carriers = {n for n, c in self.controllers.items()
                         if isinstance(c, PickAndPlaceController)}
        """The controllers whose carry height ``carry_height`` sets per episode."""
        self.max_steps = self.env.spec.max_episode_steps

    def ready(self) -> bool:
        """For the driver: returns once the env and controllers are built."""
        return True

    def run(self, start: int, stop: int) -> Chunk:
        """Episodes ``[start, stop)``."""
        chunk = Chunk()
        for index in range(start, stop):
            self._episode(index, chunk)
        return chunk

    def _episode(self, index: int, chunk: Chunk) -> None:
        c = self.params.collect
        seed = episode_seed(self.params.run.seed, self.name, index)
        rng = np.random.default_rng(seed)
        name = self.names[int(rng.choice(len(self.names), p=self.probabilities))]
        env_seed = int(rng.integers(2**31))
        noise = perlin_noise(rng, self.max_steps, self.params.noise)
        # drawn after everything else, so the other draws do not depend on the carry range
        carry_height = float(rng.uniform(*self.dataset.carry_height))
        controller = self.controllers[name]
        obs, info = self.env.reset(seed=env_seed)
        controller.reset()
        if name in self.carriers:
            controller.max_lift = carry_height
        observations, actions, raw_actions = [], [], []
        success, first_success = False, None
        for t in range(self.max_steps):
            raw = np.clip(np.asarray(controller(obs), dtype=np.float64), -1.0, 1.0)
            action = np.clip(raw + noise[t], -1.0, 1.0)
            observations.append(np.asarray(obs, dtype=np.float32).reshape(-1))
            actions.append(action)
            raw_actions.append(raw)
            obs, _, terminated, truncated, info = self.env.step(action)
            success = bool(info.get("is_success", False))
            if success and first_success is None:
                first_success = t
            if terminated or truncated or _settled(t, first_success, c.steps_after_success):
                break
        length = len(actions)
        kept = length > c.horizon and (success or c.keep_failed)
        chunk.summaries.append(
            {
                "episode": index,
                "seed": seed,
                "controller": name,
                "success": success,
                "length": length,
                "kept": kept,
            }
        )
        if kept:
            chunk.observations.append(np.stack(observations))
            chunk.actions.append(np.stack(actions).astype(np.float32))
            chunk.controller_actions.append(np.stack(raw_actions).astype(np.float32))


def _settled(t: int, first_success: int | None, steps_after_success: int | None) -> bool:
    """The trajectory has recorded ``steps_after_success`` steps past its first success."""
    if first_success is None or steps_after_success is None:
        return False
    return t - first_success >= steps_after_success


def chunks_to_table(chunks: list[Chunk], schema: pa.Schema) -> pa.Table:
    """One shard's table from its chunks, in episode order."""
    kept = [s for c in chunks for s in c.summaries if s["kept"]]
    lengths = np.array([s["length"] for s in kept], dtype=np.int64)
    obs_dim = schema.field("observation").type.list_size
    act_dim = schema.field("action").type.list_size

    def stacked(attr: str, width: int) -> np.ndarray:
        parts = [a for c in chunks for a in getattr(c, attr)]
        return np.concatenate(parts) if parts else np.zeros((0, width), np.float32)

    def per_row(key: str, dtype) -> np.ndarray:
        return np.repeat(np.array([s[key] for s in kept], dtype=dtype), lengths)

    steps = np.concatenate([np.arange(n) for n in lengths]) if len(kept) else np.zeros(0)
    columns = {
        "episode": per_row("episode", np.int64),
        "step": steps.astype(np.int32),
        "observation": fixed_size_column(stacked("observations", obs_dim), obs_dim),
        "action": fixed_size_column(stacked("actions", act_dim), act_dim),
        "controller_action": fixed_size_column(stacked("controller_actions", act_dim), act_dim),
        "controller": pa.array(
            np.repeat(np.array([s["controller"] for s in kept], dtype=np.str_), lengths),
            pa.string(),
        ),
        "success": per_row("success", np.bool_),
        "length": np.repeat(lengths, lengths).astype(np.int32),
        "episode_seed": per_row("seed", np.int64),
    }
    return pa.Table.from_arrays(
        [pa.array(v) if isinstance(v, np.ndarray) else v for v in columns.values()],
        schema=schema,
    )


def shard_stats(summaries: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts for one shard (or any list of episode summaries)."""
    per_controller: dict[str, dict[str, int]] = {}
    for s in summaries:
        d = per_controller.setdefault(s["controller"], {"episodes": 0, "successes": 0, "kept": 0})
        d["episodes"] += 1
        d["successes"] += int(s["success"])
        d["kept"] += int(s["kept"])
    return {
        "episodes": len(summaries),
        "env_steps": sum(s["length"] for s in summaries),
        "trajectories": sum(int(s["kept"]) for s in summaries),
        "controllers": dict(sorted(per_controller.items())),
    }


def totals(entries: list[dict[str, Any]]) -> dict[str, Any]:
    """Data-set totals (the dvc metrics) from the shards' manifest entries."""
    episodes = sum(e["stats"]["episodes"] for e in entries)
    trajectories = sum(e["stats"]["trajectories"] for e in entries)
    rows = sum(e["rows"] for e in entries)
    per_controller: dict[str, dict[str, int]] = {}
    for e in entries:
        for name, d in e["stats"]["controllers"].items():
            acc = per_controller.setdefault(name, {"episodes": 0, "successes": 0, "kept": 0})
            for key in acc:
                acc[key] += d[key]
    return {
        "episodes": episodes,
        "trajectories": trajectories,
        "rows": rows,
        "env_steps": sum(e["stats"]["env_steps"] for e in entries),
        "kept_share": trajectories / episodes if episodes else 0.0,
        "mean_length": rows / trajectories if trajectories else 0.0,
        "success_rate": {
            n: d["successes"] / d["episodes"] for n, d in sorted(per_controller.items())
        },
        "episodes_per_controller": {n: d["episodes"] for n, d in sorted(per_controller.items())},
    }


# ---------------------------------------------------------------------------------------------
# resumption state
# ---------------------------------------------------------------------------------------------


def _valid_shards(out_dir: Path, plan: Plan, fp: str) -> dict[int, dict[str, Any]]:
    """Manifest entries of the shards in ``out_dir`` that can be kept; clears the rest."""
    manifest_path, progress_path = out_dir / shard_io.MANIFEST, out_dir / shard_io.PROGRESS
    state = shard_io.read_json(manifest_path) or shard_io.read_json(progress_path)
    entries: dict[int, dict[str, Any]] = {}
    if state is not None and state.get("fingerprint") != fp:
        warnings.warn(
            f"{out_dir}: the parameters changed since its shards were collected; starting over",
            ShardWarning,
            stacklevel=3,
        )
    elif state is not None:
        for entry in state.get("shards", []):
            k = entry["index"]
            path = out_dir / entry["file"]
            if k >= plan.n_shards or list(entry["episodes"]) != list(plan.shard_range(k)):
                continue  # the episode count changed: this shard's range is different now
            if not path.exists():
                continue
            if shard_io.sha256_file(path) != entry["sha256"]:
                warnings.warn(
                    f"{path} does not match its recorded checksum; collecting it again",
                    ShardWarning,
                    stacklevel=3,
                )
                continue
            entries[k] = entry
    # everything not kept goes: stray or partial shard files, temporary files, stale state
    keep = {entries[k]["file"] for k in entries}
    for path in out_dir.glob(shard_io.SHARD_GLOB):
        if path.name not in keep:
            path.unlink()
    for path in out_dir.glob(".*.tmp"):
        path.unlink()
    return entries


def _state(plan: Plan, content: dict, fp: str, entries: dict) -> dict[str, Any]:
    return {
        "schema_version": SCHEMA_VERSION,
        "dataset": plan.name,
        "fingerprint": fp,
        "params": {
            **content,
            "episodes": plan.dataset.episodes,
        },
        "obs_dim": plan.obs_dim,
        "act_dim": plan.act_dim,
        "max_episode_steps": plan.max_steps,
        "n_shards": plan.n_shards,
        "shards": [entries[k] for k in sorted(entries)],
    }


# ---------------------------------------------------------------------------------------------
# the stage
# ---------------------------------------------------------------------------------------------


def _ray_runner_class():
    import ray

    # Episodes are pure functions of their index: a restarted actor simply redoes its task.
    return ray.remote(num_cpus=1, max_restarts=3, max_task_retries=3)(EpisodeRunner)


def collect_dataset(
    params: Params,
    name: str,
    out_dir: str | Path,
    metrics_path: str | Path | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Collect (or finish collecting) data set ``name`` into ``out_dir``; return its totals.

    Checks the parameters first (``CollectError``, before Ray starts), keeps valid shards from
    an earlier run, collects the missing ones on a pool of Ray actors, then writes
    ``manifest.json`` and, if given, the metrics JSON.
    """
    plan = prepare(params, name)
    content = fingerprint_content(params, plan)
    fp = fingerprint(content)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    entries = _valid_shards(out_dir, plan, fp)
    todo = [k for k in range(plan.n_shards) if k not in entries]
    manifest_path = out_dir / shard_io.MANIFEST
    progress_path = out_dir / shard_io.PROGRESS
    if todo:
        # not finished any more: the record of what is done moves to progress.json first
        shard_io.write_json_atomic(progress_path, _state(plan, content, fp, entries))
        manifest_path.unlink(missing_ok=True)
        timing = _collect_shards(params, plan, todo, out_dir, content, fp, entries, progress)
    else:
        timing = {"startup_s": 0.0, "collect_s": 0.0, "env_steps": 0}

    manifest = _state(plan, content, fp, entries)
    manifest["complete"] = True
    manifest["totals"] = totals(manifest["shards"])
    shard_io.write_json_atomic(manifest_path, manifest)
    progress_path.unlink(missing_ok=True)
    result = {"dataset": name, **manifest["totals"]}
    if metrics_path is not None:  # deterministic content only: no timings in the dvc metrics
        metrics_path = Path(metrics_path)
        metrics_path.parent.mkdir(parents=True, exist_ok=True)
        shard_io.write_json_atomic(metrics_path, result)
    return {**result, "timing": timing}


def _collect_shards(params, plan, todo, out_dir, content, fp, entries, progress) -> dict:
    """Collect shards ``todo`` on Ray actors; returns this run's timing (start-up, collection)."""
    import ray
    from tqdm import tqdm

    schema = trajectory_schema(plan.obs_dim, plan.act_dim, plan.name)
    per_task = params.collect.episodes_per_task
    tasks: list[tuple[int, int, int, int]] = []  # (shard, chunk, start, stop)
    n_chunks: dict[int, int] = {}
    for k in todo:
        start, stop = plan.shard_range(k)
        bounds = list(range(start, stop, per_task)) + [stop]
        n_chunks[k] = len(bounds) - 1
        tasks += [(k, j, a, b) for j, (a, b) in enumerate(zip(bounds[:-1], bounds[1:]))]
    tasks.reverse()  # pop() from the end = in order
    episodes_todo = sum(b - a for _, _, a, b in tasks)

    t0 = time.perf_counter()
    runtime.init_ray(params.run.num_cpus)
    n_actors = params.collect.num_actors or max(int(ray.cluster_resources().get("CPU", 1)), 1)
    n_actors = min(n_actors, len(tasks))
    runner = _ray_runner_class()
    actors = [runner.remote(params, plan.name) for _ in range(n_actors)]
    ray.get([actor.ready.remote() for actor in actors])
    in_flight: dict[Any, tuple[Any, int, int]] = {}
    done: dict[int, dict[int, Chunk]] = {}

    def submit(actor) -> None:
        if tasks:
            k, j, a, b = tasks.pop()
            in_flight[actor.run.remote(a, b)] = (actor, k, j)

    bar = tqdm(
        total=episodes_todo, unit="ep", desc=f"collect {plan.name}", disable=not progress,
        dynamic_ncols=True, mininterval=1.0,
    )
    started, steps = time.perf_counter(), 0
    try:
        for actor in actors:  # two tasks per actor: it never waits for the driver
            submit(actor)
            submit(actor)
        while in_flight:
            [ref], _ = ray.wait(list(in_flight), num_returns=1)
            actor, k, j = in_flight.pop(ref)
            chunk: Chunk = ray.get(ref)
            submit(actor)
            done.setdefault(k, {})[j] = chunk
            n_steps = sum(s["length"] for s in chunk.summaries)
            steps += n_steps
            bar.update(len(chunk.summaries))
            rate = steps / (time.perf_counter() - started)
            bar.set_postfix_str(f"{rate:,.0f} steps/s", refresh=False)
            if len(done[k]) == n_chunks[k]:
                parts = done.pop(k)
                chunks = [parts[i] for i in range(n_chunks[k])]
                entry = {"index": k, "episodes": list(plan.shard_range(k))}
                entry.update(shard_io.write_shard(out_dir, k, chunks_to_table(chunks, schema)))
                entry["stats"] = shard_stats([s for c in chunks for s in c.summaries])
                entries[k] = entry
                shard_io.write_json_atomic(
                    out_dir / shard_io.PROGRESS, _state(plan, content, fp, entries)
                )
    finally:
        bar.close()
        for actor in actors:
            ray.kill(actor)
    return {"startup_s": started - t0, "collect_s": time.perf_counter() - started,
            "env_steps": steps}


def collect_local(params: Params, name: str, start: int, stop: int) -> Chunk:
    """Episodes ``[start, stop)`` in this process, without Ray (tests, the plain-loop baseline)."""
    prepare(params, name)
    return EpisodeRunner(params, name).run(start, stop)
