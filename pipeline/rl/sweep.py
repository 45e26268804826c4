"""The sweep of one task: methods x seeds as Tune trials, each an RLlib PPO run of the hierarchy.

Each trial is a Tune function trainable (``train_trial``) that builds the algorithm, trains until
its budget of task env steps is spent, evaluates the deterministic policy every
``rl.checkpoint_every`` iterations and saves a checkpoint with it. An interrupted sweep resumes
from its checkpoints (``Tuner.restore``). Trials ask for 1 + ``num_env_runners`` CPUs, so an
embedded 2-core cluster runs two trials at a time instead of leaving them PENDING.

MLflow logging happens on the driver (``pipeline.rl.tracking``): one writer to the store, runs
keyed by env steps.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

from ray import tune

from pipeline.config import Params
from pipeline.data.shards import write_json_atomic
from pipeline.rl.algorithm import build_ppo_config, env_config
from pipeline.rl.callbacks import SUCCESS, TASK_STEPS
from pipeline.rl.evaluate import evaluate
from pipeline.rl.learner import LEVEL_STATISTICS

EVAL_KEY = "eval_success_rate"
STOCHASTIC_EVAL_KEY = "eval_stochastic_success_rate"
VIDEO_NAME = "episode.gif"
STATE_FILE = "trial_state.json"


def _flat_metrics(result: dict, agents: list[str], previous_steps: float) -> dict[str, float]:
    runners, learners = result.get("env_runners", {}), result.get("learners", {})
    steps = float(runners.get(TASK_STEPS, 0.0))
    seconds = float(result.get("time_this_iter_s", 0.0))
    metrics = {
        "env_steps": steps,
        "rllib_env_steps": float(runners.get("num_env_steps_sampled_lifetime", 0.0)),
        "train_success_rate": float(runners.get(SUCCESS, float("nan"))),
        "residual_weight": float(result.get("residual_weight", 0.0)),
        "env_steps_per_s": (steps - previous_steps) / seconds if seconds > 0 else 0.0,
        "time_this_iter_s": seconds,
    }
    returns = runners.get("agent_episode_returns_mean", {})
    for agent in agents:
        metrics[f"{agent}/return_mean"] = float(returns.get(agent, float("nan")))
        for key in ("policy_loss", "vf_loss", "vf_loss_unclipped", "vf_explained_var", "entropy",
                    "mean_kl_loss", "curr_kl_coeff", *LEVEL_STATISTICS):
            if key in learners.get(agent, {}):
                metrics[f"{agent}/{key}"] = float(learners[agent][key])
    return metrics


def train_trial(trial: dict[str, Any], skills_blob: dict) -> None:
    """Tune function trainable: one task x method x seed run."""
    params = Params.model_validate(trial["params"])
    rl, task, method, seed = params.rl, trial["task"], trial["method"], trial["seed"]
    algo = build_ppo_config(params, task, method, seed, skills_blob).build_algo()
    agents = sorted(algo.config.policies)
    state = {"iteration": 0, "evaluations": []}
    checkpoint = tune.get_checkpoint()
    if checkpoint is not None:
        with checkpoint.as_directory() as path:
            algo.restore_from_path(Path(path) / "algorithm")
            state = json.loads((Path(path) / STATE_FILE).read_text())

    eval_config = env_config(params, task, method, rl.evaluation.seed, skills_blob)
    steps = 0.0
    while True:
        metrics = _flat_metrics(algo.train(), agents, steps)
        # training wall time (sampling + learning, evaluations excluded), kept in the checkpoint
        state["wall_s"] = state.get("wall_s", 0.0) + metrics["time_this_iter_s"]
        steps = metrics["env_steps"]
        state["iteration"] += 1
        finished = metrics["env_steps"] >= rl.env_steps
        if not (finished or state["iteration"] % rl.checkpoint_every == 0):
            tune.report(metrics)
            continue
        with tempfile.TemporaryDirectory() as tmp:
            modules = {agent: algo.get_module(agent) for agent in agents}
            video = Path(tmp) / VIDEO_NAME if finished and rl.evaluation.video else None
            outcome = evaluate(eval_config, modules, rl.evaluation.episodes, rl.evaluation.seed,
                               gate=metrics["residual_weight"], video_path=video)
            metrics[EVAL_KEY] = outcome["success_rate"]
            metrics[STOCHASTIC_EVAL_KEY] = outcome["stochastic_success_rate"]
            state["evaluations"].append({"env_steps": metrics["env_steps"],
                                         "wall_s": state["wall_s"], **outcome})
            algo.save_to_path(Path(tmp) / "algorithm")
            (Path(tmp) / STATE_FILE).write_text(json.dumps(state))
            tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(tmp))
        if finished:
            break
    algo.stop()


def trial_resources(params: Params) -> tune.PlacementGroupFactory:
    """1 CPU for the trial (sampling + learning when num_env_runners = 0) + 1 per env runner."""
    return tune.PlacementGroupFactory([{"CPU": 1}] + [{"CPU": 1}] * params.rl.num_env_runners)


def collect_results(result_grid, out_json: Path, videos_dir: Path) -> list[dict]:
    """Every evaluation of every trial -> ``results/<task>.json``; the final GIF per method."""
    records, videos = [], {}
    for result in result_grid:
        trial = result.config
        if result.checkpoint is None:
            continue
        with result.checkpoint.as_directory() as path:
            state = json.loads((Path(path) / STATE_FILE).read_text())
            video = Path(path) / VIDEO_NAME
            if video.exists() and trial["method"] not in videos:
                videos_dir.mkdir(parents=True, exist_ok=True)
                target = videos_dir / f"{trial['method']}.gif"
                shutil.copy(video, target)
                videos[trial["method"]] = target
        for evaluation in state["evaluations"]:
            records.append({"method": trial["method"], "seed": trial["seed"], **evaluation})
    records.sort(key=lambda r: (r["method"], r["seed"], r["env_steps"]))
    write_json_atomic(out_json, records)
    return records


def sweep_param_space(params: Params, task: str) -> dict[str, Any]:
    return {
        "params": params.model_dump(mode="json"),
        "task": task,
        "method": tune.grid_search(list(params.rl.methods)),
        "seed": tune.grid_search(list(params.rl.seeds)),
    }



def run_sweep(params: Params, task: str, skills_file: Path, run_dir: Path, results_json: Path,
              videos_dir: Path, verbose: int = 1) -> list[dict]:
    """Run (or resume) the sweep of ``task`` and write its evaluation records; returns them."""
    import hashlib

    from ray.tune import CheckpointConfig, FailureConfig, RunConfig, TuneConfig, Tuner

    from pipeline.rl.skill_policy import FrozenSkills
    from pipeline.rl.tracking import MLflowTrialLogger
    from pipeline.runtime import init_ray

    init_ray(params.run.num_cpus)
    skills_sha = hashlib.sha256(Path(skills_file).read_bytes()).hexdigest()
    blob = FrozenSkills.from_file(skills_file).to_config()
    trainable = tune.with_resources(
        tune.with_parameters(train_trial, skills_blob=blob), trial_resources(params)
    )
    run_dir = Path(run_dir).resolve()
    sweep_dir = run_dir / "sweep"
    logger = MLflowTrialLogger(f"rl-{task}", tags={"skill_model_sha256": skills_sha,
                                                   "skill_model": str(skills_file)})
    if Tuner.can_restore(sweep_dir):
        tuner = Tuner.restore(str(sweep_dir), trainable, resume_unfinished=True, resume_errored=True)
    else:
        tuner = Tuner(
            trainable,
            param_space=sweep_param_space(params, task),
            tune_config=TuneConfig(reuse_actors=False),
            run_config=RunConfig(
                name="sweep",
                storage_path=str(run_dir),
                callbacks=[logger],
                checkpoint_config=CheckpointConfig(num_to_keep=2),
                failure_config=FailureConfig(max_failures=1),
                verbose=verbose,
            ),
        )
    grid = tuner.fit()
    if grid.errors:
        raise RuntimeError(f"{len(grid.errors)} trial(s) of rl@{task} failed: {grid.errors[0]}")
    return collect_results(grid, results_json, videos_dir)
