"""The sweep of one task: methods x seeds as Tune trials, each a run of one method's algorithm.

Every trial (method x seed) has its own folder, ``runs/rl/<task>/trials/<method>/seed-<n>/``,
and its own fingerprint: the parameters its training depends on (the shared ones: budget,
evaluation, envs, the task's skill model, ...; and the method's own, ``Method.trial_params``).
A trial whose folder holds a finished result with the same fingerprint is not run again, so
adding a method or a seed to a finished sweep runs only the new trials, and changing one
method's params re-runs only that method's. A folder whose fingerprint differs is cleared.

Each trial is a Tune function trainable (``train_trial``): it builds its method's algorithm,
trains until its budget of task env steps is spent (``rl.env_steps_of``: the task's, or the
method's own), evaluates every ``rl.checkpoint_every`` iterations (``rl.evaluates_at``: sparser
past the task's budget where the method's own budget says so) and then saves a checkpoint into
its folder (written beside and renamed into place, so a kill never leaves half a checkpoint); a
trial that starts (again) with a checkpoint in its folder resumes from it, whether Tune retried
it after a failure or the stage was rerun. A finished trial keeps its result, policy and video,
not its checkpoint (nothing resumes it). Tune only schedules: trials ask for 1 +
``num_env_runners`` CPUs, so an embedded 2-core cluster runs two at a time.

MLflow logging happens on the driver (``pipeline.rl.sweep.tracking``): one writer to the store, runs
keyed by the trial's folder and fingerprint, metrics by env steps.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import ray
import torch
from ray import tune

import pipeline.envs
from pipeline.config import Params, params_model
from pipeline.data.shards import write_json_atomic
from pipeline.envs.layout import GRIPPER
from pipeline.paths import REPO_ROOT
from pipeline.rl.envs.callbacks import SUCCESS, TASK_STEPS
from pipeline.rl.envs.skill_policy import FrozenSkills
from pipeline.rl.evaluation.drift import skill_drift
from pipeline.rl.evaluation.evaluate import evaluate
from pipeline.rl.evaluation.export import export_policy
from pipeline.rl.learners.faults import NonFiniteValue, non_finite_cause
from pipeline.rl.learners.ppo import LEVEL_STATISTICS
from pipeline.rl.methods import METHODS, get_method, register
from pipeline.rl.sweep.storage import TrialStore, mirror_trial, storage_uri, store_of
from pipeline.rl.sweep.tracking import MLflowTrialLogger
from pipeline.rl.sweep.trial_files import (
    CHECKPOINT_DIR,
    POLICY_DIR,
    RESULT_FILE,
    STATE_FILE,
    TRIAL_FILE,
    VIDEO_NAME,
)
from pipeline.rl.trial import Trial
from pipeline.runtime import init_ray
from pipeline.skills.exploration import object_slices

EVAL_KEY = "eval_success_rate"
STOCHASTIC_EVAL_KEY = "eval_stochastic_success_rate"
DRIFT_KEY = "skill_drift_object_m"
"""``pipeline.rl.evaluation.drift``: how far the residual moves a skill's object."""
SHARED_EXCLUDED = ("methods", "seeds", "method_seeds", "tasks", "reuse_trial_processes")
"""``rl`` keys that are not part of every trial's fingerprint (the grid itself, the task's own
entry being added separately; how trials are scheduled onto processes)."""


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
        metrics[f"{agent}/return_mean"] = float(
            returns.get(agent, runners.get("episode_return_mean", float("nan"))))
        for key in ("policy_loss", "vf_loss", "vf_loss_unclipped", "vf_explained_var", "entropy",
                    "mean_kl_loss", "curr_kl_coeff", *LEVEL_STATISTICS):
            if key in learners.get(agent, {}):
                metrics[f"{agent}/{key}"] = float(learners[agent][key])
    return metrics


# -- fingerprints --------------------------------------------------------------------------------


def shared_trial_params(params: Params, task: str, skills_sha256: str) -> dict[str, Any]:
    """What every trial of ``task`` depends on, whatever its method."""
    owned = {section for method in METHODS.values() for section in method.owned_sections}
    rl = params.rl.model_dump(mode="json")
    return {
        "run.seed": params.run.seed,
        "envs": params.envs.model_dump(mode="json"),
        "task": task,
        # which methods the task runs is not something a trial depends on, nor another
        # method's budget (a trial's own is added by trial_fingerprint)
        "rl.tasks": {k: v for k, v in rl["tasks"][task].items()
                     if k not in ("methods", "method_budgets")},
        "rl": {k: v for k, v in rl.items() if k not in owned and k not in SHARED_EXCLUDED},
        "skill_model_sha256": skills_sha256,
    }


def trial_fingerprint(shared: dict[str, Any], params: Params, method: str, seed: int) -> str:
    content = {"shared": shared, "method": method, "seed": seed,
               "method_params": get_method(method).trial_params(params, shared["task"])}
    budget = params.rl.tasks[shared["task"]].method_budgets.get(method)
    if budget is not None:  # absent otherwise: a trial on the task's budget keeps its fingerprint
        content["budget"] = budget.model_dump(mode="json")
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()


def schedule(trials) -> list[dict]:
    """The order Tune starts ``trials`` in: costliest first (``Method.relative_cost`` x the
    trial's task steps), else as planned (``rl.methods`` x seeds): the longest trials do not
    start last and run alone."""
    return sorted(trials, key=lambda t: -get_method(t["method"]).relative_cost * t["task_steps"])


def plan_trials(params: Params, task: str, run_dir: Path, skills_sha256: str,
                storage: str | None = None) -> list[dict]:
    """Every trial of the grid (each of the task's methods, ``rl.methods_of``, x its seeds) with
    its folder (in ``run_dir``, and in ``storage`` where one is set;
    ``pipeline.rl.sweep.storage``), fingerprint and whether it is already finished; clears the
    folders of trials whose fingerprint changed."""
    shared = shared_trial_params(params, task, skills_sha256)
    trials = []
    for method in params.rl.methods_of(task):
        for seed in params.rl.seeds_of(method):
            store = TrialStore.of(run_dir, storage, task, method, seed)
            fingerprint = trial_fingerprint(shared, params, method, seed)
            stamp = store.read_json(TRIAL_FILE)
            if store.exists() and (stamp is None or stamp["fingerprint"] != fingerprint):
                print(f"rl@{task}: {method} seed {seed}: parameters or skill model changed; "
                      "training it again")
                store.clear()
            finished = (store.read_json(RESULT_FILE) is not None
                        or store.mirror_holds(fingerprint))
            trials.append({"task": task, "method": method, "seed": seed,
                           "task_steps": params.rl.env_steps_of(task, method), "dir": store.local,
                           "storage": store.remote, "fingerprint": fingerprint,
                           "finished": finished,
                           "resumes": not finished and store.has_checkpoint()})
    return trials


# -- one trial -------------------------------------------------------------------------------


def _save_checkpoint(folder: Path, algo, state: dict) -> None:
    """Write the checkpoint beside the current one, then swap it in (a kill leaves one whole)."""
    target = folder / CHECKPOINT_DIR
    staging = Path(tempfile.mkdtemp(prefix=".checkpoint-", dir=folder))
    algo.save_to_path(staging / "algorithm")
    (staging / STATE_FILE).write_text(json.dumps(state))
    old = folder / ".checkpoint-old"
    if target.exists():
        shutil.rmtree(old, ignore_errors=True)
        target.rename(old)
    staging.rename(target)
    shutil.rmtree(old, ignore_errors=True)


LAST_REPORT = "last_report"
"""Checkpoint state key: the metrics of the checkpointed iteration, reported again on resume."""


def _restore(folder: Path, algo) -> dict | None:
    checkpoint = folder / CHECKPOINT_DIR
    if not (checkpoint / STATE_FILE).exists():
        old = folder / ".checkpoint-old"  # killed between the two renames
        if not (old / STATE_FILE).exists():
            return None
        old.rename(checkpoint)
    algo.restore_from_path(checkpoint / "algorithm")
    return json.loads((checkpoint / STATE_FILE).read_text())


def renders_video(rl, method: str, seed: int) -> bool:
    """Whether the trial ``method`` x ``seed`` renders its final evaluation's first episode
    (``rl.evaluation.video``): rendering runs in software on a machine without a GPU."""
    choice = rl.evaluation.video
    return choice == "every_seed" or (choice == "lowest_seed" and seed == min(rl.seeds_of(method)))


def trial_name(method: str, seed: int) -> str:
    return f"{method}/seed-{seed}"


def train_trial(config: dict[str, Any], trials: dict[str, dict], params: dict, skills_blob: dict,
                methods: dict, inputs: dict[str, dict], skill_model: dict) -> None:
    """Tune function trainable: one task x method x seed run (``config["trial"]``, a key of
    ``trials``), in its own folder (``pipeline.rl.sweep.storage``: in place, or a scratch
    folder synced with the storage). ``skill_model``: the path and SHA-256 of the skill model
    file ``skills_blob`` was read from, recorded with the exported policy."""
    planned = trials[config["trial"]]
    for method in methods.values():  # a method registered in the driver only (e.g. by a test)
        if method.name not in METHODS:
            register(method)
    params = params_model().model_validate(params)  # with the sections of methods just registered
    method = methods[planned["method"]]
    trial = Trial(params, planned["task"], planned["seed"], skills_blob,
                  inputs=inputs[method.name])
    store = store_of(planned)
    # Tune starts a trial in its working dir, inside the node's Ray session dir: a scratch
    # folder left by a killed trial goes with the session
    folder = store.open_workdir(Path.cwd())
    try:
        _train(trial, method, planned, store, folder, skill_model)
    finally:
        store.close_workdir(folder)


def _train(trial: Trial, method, planned: dict, store: TrialStore, folder: Path,
           skill_model: dict) -> None:
    params, task, seed = trial.params, trial.task, trial.seed
    rl = params.rl
    if rl.torch_threads is not None:  # before any torch work of the trial
        torch.set_num_threads(rl.torch_threads)
    write_json_atomic(folder / TRIAL_FILE, {k: planned[k] for k in ("task", "method", "seed",
                                                                    "fingerprint")})
    store.push_files(folder, TRIAL_FILE)
    algo = method.build_config(trial).build_algo()
    modules = method.modules(algo)
    agents = sorted(modules)
    state = _restore(folder, algo)
    if state is None:
        state = {"iteration": 0, "evaluations": [], "resumed_at_iterations": []}
    else:  # a killed stage run again, or Tune retrying a trial whose process died
        state.setdefault("resumed_at_iterations", []).append(state["iteration"])
        if state.get(LAST_REPORT):
            # A kill between the checkpoint and its report leaves the checkpointed iteration
            # out of MLflow; the logger skips it if it did arrive (it logs each step once).
            tune.report(state[LAST_REPORT])
    state["torch_threads"] = torch.get_num_threads()  # recorded with the result
    # which Ray node ran the trial from which iteration (a resumed trial has several)
    state.setdefault("started_on", []).append({"node": ray.get_runtime_context().get_node_id(),
                                               "iteration": state["iteration"]})

    eval_config = method.env_config(trial.with_seed(rl.evaluation.seed))
    steps = state["evaluations"][-1]["env_steps"] if state["evaluations"] else 0.0
    while True:
        try:
            result = algo.train()
        except Exception as err:
            fault = non_finite_cause(err)
            if fault is None:
                raise
            kept = (f"its last checkpoint (task step {state['evaluations'][-1]['env_steps']:.0f}) "
                    f"is kept in {folder / CHECKPOINT_DIR}" if state["evaluations"]
                    else "it has no checkpoint yet")
            raise NonFiniteValue(f"{task} {trial_name(method.name, seed)}, iteration "
                                 f"{state['iteration'] + 1}: {fault}; {kept}") from None
        metrics = _flat_metrics(result, agents, steps)
        # training wall time (sampling + learning, evaluations excluded), kept in the checkpoint
        state["wall_s"] = state.get("wall_s", 0.0) + metrics["time_this_iter_s"]
        steps = metrics["env_steps"]
        state["iteration"] += 1
        finished = metrics["env_steps"] >= rl.env_steps_of(task, method.name)
        if not (finished or rl.evaluates_at(task, method.name, state["iteration"], steps)):
            tune.report(metrics)
            continue
        video = folder / VIDEO_NAME if finished and renders_video(rl, method.name, seed) else None
        evaluation_start = time.perf_counter()
        outcome = evaluate(method, eval_config, method.modules(algo), rl.evaluation.episodes,
                           rl.evaluation.seed, gate=metrics["residual_weight"], video_path=video,
                           stochastic=finished or rl.evaluation.stochastic == "every",
                           batch_envs=rl.evaluation.batch_envs)
        metrics[EVAL_KEY] = outcome["success_rate"]
        if "stochastic_success_rate" in outcome:
            metrics[STOCHASTIC_EVAL_KEY] = outcome["stochastic_success_rate"]
        if rl.evaluation.drift_states and eval_config.get("uses_residual"):
            outcome["skill_drift"] = measure_drift(params, task, method, algo, eval_config,
                                                   metrics["residual_weight"])
            metrics[DRIFT_KEY] = outcome["skill_drift"]["object_m"]
        if finished and rl.tasks[task].evaluate_on:
            outcome["variants"] = evaluate_variants(params, task, method, algo, eval_config,
                                                    metrics["residual_weight"])
            for variant, result in outcome["variants"].items():
                metrics[f"{EVAL_KEY}/{variant}"] = result["success_rate"]  # an MLflow metric
        # eval_s: this evaluation's own wall time (all its episodes and variants), not in wall_s
        state["evaluations"].append({"env_steps": metrics["env_steps"],
                                     "wall_s": state["wall_s"],
                                     "eval_s": time.perf_counter() - evaluation_start, **outcome})
        state[LAST_REPORT] = metrics
        _save_checkpoint(folder, algo, state)
        store.push_checkpoint(folder, state["iteration"])
        if finished:
            export_policy(folder / POLICY_DIR, method.modules(algo), {
                "task": task, "method": method.name, "seed": seed,
                "env_steps": metrics["env_steps"], "residual_weight": metrics["residual_weight"],
                "skill_model": skill_model["path"], "skill_model_sha256": skill_model["sha256"],
                "params": params.model_dump(mode="json")})
            write_json_atomic(folder / RESULT_FILE,
                              {k: v for k, v in state.items() if k != LAST_REPORT})
            store.push_finished(folder)  # and drops the checkpoint: a finished trial never resumes
        tune.report(metrics)
        if finished:
            break
    algo.stop()


def measure_drift(params: Params, task: str, method, algo, eval_config: dict,
                  gate: float) -> dict:
    """``pipeline.rl.evaluation.drift.skill_drift`` of the trial's current modules from
    ``rl.evaluation.drift_states`` start states (seeds after the evaluation episodes'), the
    gripper and the task objects of ``skills.exploration.objects``."""

    rl = params.rl
    env_id, dataset = rl.tasks[task].env, rl.tasks[task].skills
    objects = params.skills.exploration.objects.get(dataset, ["object_pos"])
    first = rl.evaluation.seed + rl.evaluation.episodes
    return skill_drift(method, eval_config, method.modules(algo),
                       list(range(first, first + rl.evaluation.drift_states)), gate,
                       object_slices(env_id, [GRIPPER])[0], object_slices(env_id, objects))


def evaluate_variants(params: Params, task: str, method, algo, eval_config: dict,
                      gate: float) -> dict[str, dict]:
    """The final policy on every ``rl.tasks.<task>.evaluate_on`` variant of the task's env: the
    same episode seeds as the final evaluation, the env params changed; sampled as well only
    with ``rl.evaluation.variants_stochastic``."""

    rl = params.rl
    spec = rl.tasks[task]
    if "envs_params" not in eval_config:
        raise ValueError(f"rl.tasks.{task}.evaluate_on: method {method.name}'s env config has no "
                         "envs_params to change")
    results = {}
    for variant, changes in spec.evaluate_on.items():
        envs = pipeline.envs.with_task_params(params.envs, spec.env, changes)
        config = dict(eval_config, envs_params=envs.model_dump(mode="json"))
        results[variant] = evaluate(method, config, method.modules(algo), rl.evaluation.episodes,
                                    rl.evaluation.seed, gate=gate,
                                    stochastic=rl.evaluation.variants_stochastic,
                                    batch_envs=rl.evaluation.batch_envs)
    return results


def trial_resources(params: Params) -> tune.PlacementGroupFactory:
    """1 CPU for the trial (sampling + learning when num_env_runners = 0) + 1 per env runner."""
    return tune.PlacementGroupFactory([{"CPU": 1}] + [{"CPU": 1}] * params.rl.num_env_runners)


# -- the sweep -------------------------------------------------------------------------------


def collect_results(trials: list[dict], out_json: Path, videos_dir: Path,
                    policies_dir: Path | None = None) -> list[dict]:
    """Every evaluation of every trial of the grid -> ``results/<task>.json``; per method the
    final GIF of its lowest seed; every trial's exported policy ->
    ``<policies_dir>/<method>/seed-<n>/``."""
    records = []
    for trial in sorted(trials, key=lambda t: (t["method"], t["seed"])):
        folder = Path(trial["dir"])
        state = json.loads((folder / RESULT_FILE).read_text())
        for evaluation in state["evaluations"]:
            records.append({"method": trial["method"], "seed": trial["seed"], **evaluation})
        if policies_dir is not None:
            _publish_policy(folder, Path(policies_dir) / trial["method"] / f"seed-{trial['seed']}")
        video = folder / VIDEO_NAME
        target = videos_dir / f"{trial['method']}.gif"
        if video.exists() and not target.exists():
            videos_dir.mkdir(parents=True, exist_ok=True)
            shutil.copy(video, target)
    records.sort(key=lambda r: (r["method"], r["seed"], r["env_steps"]))
    write_json_atomic(out_json, records)
    return records


def _publish_policy(trial_folder: Path, target: Path) -> None:
    source = trial_folder / POLICY_DIR
    if not source.is_dir():  # a trial finished by a version of the sweep that did not export
        print(f"{trial_folder}: no exported policy (finished before policies were exported; "
              "delete the folder to train it again)")
        return
    shutil.rmtree(target, ignore_errors=True)
    shutil.copytree(source, target)


def run_sweep(params: Params, task: str, skills_file: Path, run_dir: Path, results_json: Path,
              videos_dir: Path, policies_dir: Path | None = None, verbose: int = 1) -> list[dict]:
    """Run the unfinished trials of ``task``'s sweep (resuming each from its checkpoint) and
    write the evaluation records of the whole grid (and, with ``policies_dir``, publish every
    trial's exported policy there); returns them."""
    from ray.tune import FailureConfig, RunConfig, TuneConfig, Tuner

    run_dir = Path(run_dir).resolve()
    storage = storage_uri()  # RESKILL_RL_STORAGE, checked before Ray starts
    skills_sha = hashlib.sha256(Path(skills_file).read_bytes()).hexdigest()
    skill_model = {"path": _relative_to_repo(Path(skills_file)), "sha256": skills_sha}
    trials = plan_trials(params, task, run_dir, skills_sha, storage)
    pending = schedule(t for t in trials if not t["finished"])
    print(f"rl@{task}: {len(trials) - len(pending)} of {len(trials)} trials finished; "
          f"running {len(pending)}")
    if pending:
        init_ray(params.run.num_cpus)
        blob = FrozenSkills.from_file(skills_file).to_config()
        methods = {name: get_method(name) for name in params.rl.methods_of(task)}
        # files a trial needs beyond the skill model, read here: its node may not see them
        inputs = {name: method.trial_inputs(params, task) for name, method in methods.items()}
        by_name = {trial_name(t["method"], t["seed"]): t for t in pending}
        trainable = tune.with_resources(
            tune.with_parameters(train_trial, trials=by_name, params=params.model_dump(mode="json"),
                                 skills_blob=blob, methods=methods, inputs=inputs,
                                 skill_model=skill_model),
            trial_resources(params),
        )
        logger = MLflowTrialLogger(f"rl-{task}", by_name, params,
                                   tags={"skill_model_sha256": skills_sha,
                                         "skill_model": str(skills_file)})
        shutil.rmtree(run_dir / "tune", ignore_errors=True)  # scheduling scratch of a past run
        tuner = Tuner(
            trainable,
            param_space={"trial": tune.grid_search(list(by_name))},
            # A new process per trial unless rl.reuse_trial_processes: a trial process grows by
            # ~0.1 GB per iteration and does not give it back (docs/decisions.md#trial-processes)
            tune_config=TuneConfig(reuse_actors=params.rl.reuse_trial_processes),
            run_config=RunConfig(
                name="tune",
                storage_path=str(run_dir),
                callbacks=[logger],
                failure_config=FailureConfig(max_failures=1),
                verbose=verbose,
            ),
        )
        grid = tuner.fit()
        if grid.errors:
            raise RuntimeError(f"{len(grid.errors)} trial(s) of rl@{task} failed: {grid.errors[0]}")
    for trial in trials:  # finished in the storage, by this run or an earlier one
        mirror_trial(trial)
    return collect_results(trials, results_json, videos_dir, policies_dir)


def _relative_to_repo(path: Path) -> str:
    """``path`` relative to the repository root where it lies inside it (exports then load in
    any checkout), else absolute."""

    path = path.resolve()
    return str(path.relative_to(REPO_ROOT)) if path.is_relative_to(REPO_ROOT) else str(path)
