"""The paper's exploration evidence from the agents' own untrained policies: Table 1 and Figure 6.

Table 1 of the paper is the share of the first 20k training steps in which a task object moves,
per exploration strategy (skill prior 45.4 %, skill space 9.39 %, behaviour prior 4.72 %,
Gaussian 0.56 %). Here each strategy is a method (``exploration.strategies``) whose untrained
policy acts as it does in training, stochastically, for ``exploration.steps`` task steps spread
evenly over ``exploration.tasks``, once per seed of ``exploration.seeds`` (each seed its own
untrained networks and its own start states). Every strategy sees the same start states
(``episode_seed``). "A task object moves" is the skills stage's measure
(``pipeline.skills.exploration.object_moved``: any object listed in
``skills.exploration.objects`` for the task's data set moves more than
``skills.exploration.threshold`` in one step).

The untrained policies are the methods' own modules, built from their RLlib configs without an
algorithm and seeded; a step is read from the task itself (``TaskStepCounter.observation``),
below whatever hierarchy or wrappers the method puts around it. With the skill prior the
residual's gate starts shut (w = 0), so what moves is the skills drawn through the flow.

The share's interval is a two-level bootstrap, as the RL success rates': the seeds resampled,
then the episodes within each drawn seed, stratified by task (the steps of one episode are not
independent draws; its episodes and the networks' draws are).

For Figure 6 the first ``figure_episodes`` episodes of the first seed on ``figure_task`` keep the
gripper's and the objects' positions at every step (``traces``); the report draws them over the
table.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.data.shards import write_json_atomic
from pipeline.envs.layout import GRIPPER
from pipeline.paths import REPO_ROOT
from pipeline.rl.envs.skill_policy import FrozenSkills
from pipeline.rl.envs.task_env import task_step_counters
from pipeline.rl.evaluation.evaluate import run_episode
from pipeline.rl.evaluation.results import BOOTSTRAP_RESAMPLES as resamples
from pipeline.rl.evaluation.results import CONFIDENCE as confidence
from pipeline.rl.methods import get_method
from pipeline.rl.stage import RLStageError, check_skill_model
from pipeline.rl.trial import Trial
from pipeline.skills.exploration import object_moved, object_slices

PAPER_SHARES = {"skill_prior": 0.454, "skill_space": 0.0939, "behaviour_prior": 0.0472,
                "gaussian": 0.0056}
"""The paper's Table 1 (share of the first 20k steps that move an object, over its tasks)."""


def episode_seed(seed: int, steps: int, episode: int) -> int:
    """The seed of ``episode`` of the draw ``seed`` of a job of at most ``steps`` task steps:
    ``seed * steps + episode``. A job runs at most ``steps`` episodes (each takes a step), so no
    two seeds share a start state, and seed 0 starts from 0, 1, 2, ..."""
    return seed * steps + episode


def untrained_modules(method, trial: Trial) -> dict:
    """The method's modules as ``trial`` starts them (seeded by its seed), in eval mode."""
    config = method.build_config(trial)
    env = method.make_env(method.env_config(trial))
    try:
        with torch.random.fork_rng():
            torch.manual_seed(trial.seed)
            built = config.get_multi_rl_module_spec(env=env, inference_only=True).build()
    finally:
        env.close()
    return {module_id: built[module_id].eval() for module_id in built.keys()}


def explore_task(method, params, task: str, skills_blob: dict, steps: int, seed: int,
                 traced_episodes: int = 0) -> dict[str, Any]:
    """``steps`` task steps of ``method``'s untrained policy on ``task``: the steps that moved
    an object, and the gripper / object paths of the first ``traced_episodes`` episodes."""

    env_id = params.rl.tasks[task].env
    dataset = params.rl.tasks[task].skills
    explore = params.skills.exploration
    objects = explore.objects.get(dataset, ["object_pos"])
    slices = object_slices(env_id, objects)
    gripper = object_slices(env_id, [GRIPPER])[0]
    trial = Trial(params, task, seed, skills_blob)
    modules = untrained_modules(method, trial)
    env = method.make_env(method.env_config(trial))
    (counter,) = task_step_counters(env)
    tally = {"steps": 0, "moving_steps": 0}
    traces: list[dict[str, Any]] = []

    def on_step() -> None:
        taken = counter.take_task_steps()
        if taken > 1:
            raise ValueError(f"exploration.strategies: {method.name} runs {taken} task steps in "
                             "one env step (a whole skill); the measure needs every task step "
                             "(a method with a residual, or a flat one)")
        if not taken or tally["steps"] >= steps:  # a high-level decision, or enough steps
            return
        before, after = counter.previous_observation, counter.observation
        tally["steps"] += 1
        moved = bool(object_moved(before, after, slices, explore.threshold))
        tally["moving_steps"] += moved
        per_episode[-1][0] += 1
        per_episode[-1][1] += moved
        if len(traces) > episode:  # this episode is traced
            if not traces[episode]["gripper"]:
                _append(traces[episode], before, gripper, slices)
            _append(traces[episode], after, gripper, slices)

    episode = 0
    per_episode: list[list[int]] = []  # [steps, moving steps] of each episode
    try:
        while tally["steps"] < steps:
            per_episode.append([0, 0])
            start = episode_seed(seed, steps, episode)
            if episode < traced_episodes:
                traces.append({"seed": start, "gripper": [], "objects": []})
            run_episode(method, env, modules, start, stochastic=True, on_step=on_step)
            episode += 1
    finally:
        env.close()
    return {"env": env_id, "objects": list(objects), "episodes": episode, **tally,
            "share": share(tally["moving_steps"], tally["steps"]),
            "episode_counts": per_episode, "traces": traces}


def share(moving: float, steps: float) -> float:
    """The share of moving steps among ``steps`` (0 where there are none)."""
    return moving / max(steps, 1)


def share_interval(episode_counts: list[list[list[list[int]]]], seed: int) -> tuple[float, float]:
    """Interval of the share of moving steps, sum(moving) / sum(steps), from a two-level
    bootstrap: the seeds resampled, then within each drawn seed its episodes, stratified by task
    (``episode_counts``: per seed, per task, its episodes' [steps, moving]). The resamples and
    the confidence are the RL results' (``pipeline.rl.evaluation.results``)."""

    rng = np.random.default_rng(seed)
    seeds = [[np.asarray(counts, dtype=float).reshape(-1, 2) for counts in tasks if counts]
             for tasks in episode_counts]
    seeds = [tasks for tasks in seeds if tasks]
    if not seeds:
        return (float("nan"), float("nan"))
    shares = np.empty(resamples)
    for i in range(resamples):
        drawn = [counts[rng.integers(len(counts), size=len(counts))].sum(axis=0)
                 for j in rng.integers(len(seeds), size=len(seeds)) for counts in seeds[j]]
        steps, moving = np.sum(drawn, axis=0)
        shares[i] = share(moving, steps)
    tail = (1 - confidence) / 2
    return (float(np.quantile(shares, tail)), float(np.quantile(shares, 1 - tail)))


def _append(trace: dict, observation: np.ndarray, gripper: slice, slices: list[slice]) -> None:
    trace["gripper"].append(np.asarray(observation[gripper]).tolist())
    trace["objects"].append([np.asarray(observation[sl]).tolist() for sl in slices])


def _explore_job(method_name: str, params, task: str, skills_blob: dict, steps: int, seed: int,
                 traced_episodes: int, torch_threads: int | None) -> dict[str, Any]:
    """``explore_task`` by method name, as a worker process of ``measure_exploration`` runs it."""

    if torch_threads is not None:
        torch.set_num_threads(torch_threads)
    return explore_task(get_method(method_name), params, task, skills_blob, steps, seed,
                        traced_episodes)


def measure_exploration(params, skills_blobs: dict[str, dict], progress: bool = False) -> dict:
    """Every strategy on every task of ``params.exploration``, once per seed; ``skills_blobs``:
    data set -> its skill model's file dict. Returns per strategy the overall share over every
    seed, its interval and per-seed shares, its method, the paper's share and the per-task
    results (summed over the seeds, each seed's beside them; traces on ``figure_task``).

    The (strategy, task, seed) jobs run in ``exploration.workers`` processes. Each job builds its
    own seeded modules and seeds its own episodes, so the pool changes no number."""

    ex = params.exploration
    tasks = list(ex.tasks)
    per_task_steps = [ex.steps // len(tasks) + (i < ex.steps % len(tasks)) for i in range(len(tasks))]
    traced = (ex.figure_task, ex.seeds[0])  # Figure 6: the first seed's episodes
    jobs = {(strategy, task, seed): (ex.strategies[strategy], params, task,
                                     skills_blobs[params.rl.tasks[task].skills], n, seed,
                                     ex.figure_episodes if (task, seed) == traced else 0,
                                     params.rl.torch_threads)
            for strategy in ex.strategies for task, n in zip(tasks, per_task_steps)
            for seed in ex.seeds}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc="exploration", unit="job")
    done: dict[tuple[str, str, int], dict] = {}
    workers = min(ex.workers, len(jobs))
    try:
        if workers <= 1:
            for key, job in jobs.items():  # this process's torch threads left as they are
                done[key] = _explore_job(*job[:-1], torch_threads=None)
                if bar is not None:
                    bar.update()
        else:
            # spawn, not fork: this process may hold torch's and MuJoCo's threads
            with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
                futures = {pool.submit(_explore_job, *job): key for key, job in jobs.items()}
                for future in as_completed(futures):
                    done[futures[future]] = future.result()
                    if bar is not None:
                        bar.update()
    finally:
        if bar is not None:
            bar.close()
    results: dict[str, Any] = {}
    for strategy in ex.strategies:  # the jobs' order, whatever order they finished in
        per_task = {task: _over_seeds({seed: done[(strategy, task, seed)] for seed in ex.seeds})
                    for task in tasks}
        steps = sum(r["steps"] for r in per_task.values())
        moving = sum(r["moving_steps"] for r in per_task.values())
        low, high = share_interval(
            [[per_task[task]["seeds"][i]["episode_counts"] for task in tasks]
             for i in range(len(ex.seeds))], ex.seeds[0])
        per_seed = [share(sum(per_task[t]["seeds"][i]["moving_steps"] for t in tasks),
                          sum(per_task[t]["seeds"][i]["steps"] for t in tasks))
                    for i in range(len(ex.seeds))]
        results[strategy] = {"method": ex.strategies[strategy], "tasks": per_task,
                             "steps": steps, "moving_steps": moving,
                             "share": share(moving, steps), "share_ci": [low, high],
                             "share_per_seed": per_seed, "paper_share": PAPER_SHARES.get(strategy)}
    return results


def _over_seeds(runs: dict[int, dict]) -> dict[str, Any]:
    """One strategy's ``explore_task`` results on one task, one per seed, summed; each seed's
    counts kept under ``seeds`` (in the order of ``runs``), the traces of the seeds that have
    them under ``traces``."""

    steps = sum(r["steps"] for r in runs.values())
    moving = sum(r["moving_steps"] for r in runs.values())
    first = next(iter(runs.values()))
    return {"env": first["env"], "objects": first["objects"],
            "episodes": sum(r["episodes"] for r in runs.values()),
            "steps": steps, "moving_steps": moving, "share": share(moving, steps),
            "seeds": [{"seed": seed, **{k: r[k] for k in ("episodes", "steps", "moving_steps",
                                                          "share", "episode_counts")}}
                      for seed, r in runs.items()],
            "traces": [trace for r in runs.values() for trace in r["traces"]]}


def run_exploration_stage(params, results_path: Path, metrics_path: Path,
                          progress: bool = True) -> dict:
    """dvc stage ``exploration``: ``results_path`` gets every number and trace (the report draws
    Table 1 and Figure 6 from it), ``metrics_path`` the shares (``dvc metrics``)."""

    blobs = {}
    for task in params.exploration.tasks:
        dataset = params.rl.tasks[task].skills
        path = REPO_ROOT / "models" / "skills" / dataset / "skill_model.pt"
        if dataset not in blobs:
            if not path.exists():
                raise RLStageError(f"exploration.tasks has {task!r}, whose skill model {path} "
                                   f"does not exist; run `dvc repro skills@{dataset}`")
            check_skill_model(path, dataset)
            blobs[dataset] = FrozenSkills.from_file(path).to_config()
    results = measure_exploration(params, blobs, progress=progress)
    write_json_atomic(results_path, {"params": params.exploration.model_dump(mode="json"),
                                     "strategies": results})
    metrics = {strategy: {"share": entry["share"], "paper_share": entry["paper_share"],
                          **{f"share_{task}": r["share"] for task, r in entry["tasks"].items()}}
               for strategy, entry in results.items()}
    write_json_atomic(metrics_path, metrics)
    return metrics
