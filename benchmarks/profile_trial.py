"""Where a trial's wall time goes, per task step: a cProfile of the methods' trials, by part.

Each method's trial is built as the sweep builds it (``Method.build_config`` of a ``Trial``,
one process, ``num_env_runners = 0``, one torch thread) on a freshly initialised skill model,
trained for one warm-up iteration, then profiled over ``--iterations`` training iterations, one
evaluation as the sweep runs it (``rl.evaluation`` episodes, batched) and one checkpoint. The
profile is split into parts by the functions that do them (cumulative time, counted where the
part is entered, so no second is counted twice):

- ``physics``: MuJoCo's ``mj_step`` / ``mj_forward`` / ``mj_kinematics`` calls;
- ``task env``: the task's own Python around the physics (``pipeline.envs``: mocap action,
  observation, success), ``gymnasium`` wrappers included;
- ``skill model``: the frozen decoder and priors in numpy (``FrozenSkills``);
- ``method env``: the method's env around the task (the hierarchy's, HAC's, the flat
  wrappers), less the two above;
- ``env-to-module``, ``module-to-env``: RLlib's connector pipelines while sampling;
- ``module forward``: the RLModules' forward passes while sampling;
- ``episode bookkeeping``: the rest of the env runner's sampling loop (episodes, metrics);
- ``learner``: the learner group's update (batch building, epochs of SGD, target updates);
- ``training other``: the rest of ``Algorithm.train`` (weight sync, metrics, replay);
- ``evaluation``, ``checkpoint``: as the sweep runs them, once per profile.

    .venv/bin/python benchmarks/profile_trial.py [--task slippery_push] [--methods reskill ppo
        reskill_sac] [--iterations 3] [--out benchmarks/results/profile_trial.json]

Before the profile, the same number of iterations runs without the profiler, timed by part
(the env runner's ``sample``, the learner group's ``update``, the rest), and after it the
trial's own vector env is stepped alone with random actions: the unprofiled split, and what
sampling costs without RLlib's modules, connectors and episodes (sample minus the env alone).

Prints per method a table of seconds and microseconds per task step, the unprofiled split, and
the functions that take the most time of their own; writes the numbers to ``--out``.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

import pipeline.envs
from pipeline.config import load_params
from pipeline.rl.envs.callbacks import TASK_STEPS
from pipeline.rl.envs.skill_policy import FrozenSkills
from pipeline.rl.evaluation.evaluate import evaluate
from pipeline.rl.envs.task_env import task_step_counters
from pipeline.rl.methods import get_method
from pipeline.rl.trial import Trial
from pipeline.runtime import init_ray
from pipeline.skills.model import SkillModel, model_config

RESULTS = Path(__file__).resolve().parent / "results" / "profile_trial.json"
DUMP: Path | None = None
"""With ``--dump DIR``: each method's training profile, for ``python -m pstats`` or snakeviz."""

PHYSICS = ("mj_step", "mj_forward", "mj_kinematics", "mj_step1", "mj_step2")


def cumulative(stats: dict, file_part: str | tuple[str, ...], names: tuple[str, ...],
               caller_file: str = "") -> float:
    """Cumulative seconds of the functions ``names`` in files containing ``file_part`` (one of
    them), counted only for calls from files containing ``caller_file`` (all callers when
    empty), excluding calls from a function of the same set (wrappers counted once)."""
    parts = (file_part,) if isinstance(file_part, str) else file_part
    keys = [k for k in stats if any(part in k[0] for part in parts) and k[2] in names]
    total = 0.0
    for key in keys:
        for caller, (_, _, _, ct) in stats[key][4].items():
            if caller in keys:
                continue
            if caller_file and caller_file not in caller[0]:
                continue
            total += ct
    return total


def own_time(stats: dict, names: tuple[str, ...]) -> float:
    """Own (not cumulative) seconds of the built-in functions ``names``."""
    return sum(v[2] for k, v in stats.items() if any(n in k[2] for n in names))


def parts(stats: dict, train_s: float) -> dict[str, float]:
    physics = own_time(stats, PHYSICS)
    task = cumulative(stats, "pipeline/envs/", ("step", "reset"))
    skills = cumulative(stats, "pipeline/rl/envs/skill_policy.py",
                        ("decode", "prior_inverse", "gaussian_prior_inverse",
                         "action_prior_inverse", "normalise"))
    # the method's env: the vector env's step of the sub-envs, as the runner calls it
    env = cumulative(stats, ("gymnasium/vector/", "gymnasium/wrappers/vector/", "rllib/env/vector/"),
                     ("step", "reset"), "rllib/env/")
    sample = cumulative(stats, "rllib/env/", ("sample",), "rllib/")
    # both pipelines as the runner calls them (EnvToModulePipeline overrides __call__)
    to_module = cumulative(stats, "rllib/connectors/", ("__call__",), "env_runner")
    forward = cumulative(stats, "", ("forward_exploration", "forward_inference"), "env_runner")
    learner = cumulative(stats, "rllib/core/learner/learner_group.py", ("update",))
    return {
        "physics": physics,
        "task env": max(task - physics, 0.0),
        "skill model": skills,
        "method env": max(env - task - skills, 0.0),
        "env-to-module + module-to-env": to_module,
        "module forward": forward,
        "episode bookkeeping": max(sample - env - to_module - forward, 0.0),
        "learner": learner,
        "training other": max(train_s - sample - learner, 0.0),
    }


def unprofiled_split(algo, iterations: int) -> dict[str, float]:
    """Seconds of ``iterations`` training iterations without the profiler, split into the env
    runner's ``sample`` calls, the learner group's ``update`` calls and the rest, with the task
    steps they made: the profile's parts without its overhead on Python."""
    seconds = {"sample": 0.0, "learn": 0.0}

    def timed(part, call):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            try:
                return call(*args, **kwargs)
            finally:
                seconds[part] += time.perf_counter() - start
        return wrapper

    runner, learners = algo.env_runner, algo.learner_group
    runner.sample = timed("sample", runner.sample)
    learners.update = timed("learn", learners.update)
    steps_before = _task_steps(algo)
    start = time.perf_counter()
    try:
        for _ in range(iterations):
            result = algo.train()
    finally:
        del runner.sample, learners.update  # back to the classes' methods
    total = time.perf_counter() - start
    return {"task_steps": float(result["env_runners"][TASK_STEPS]) - steps_before,
            "train_s": total, **seconds, "other": total - seconds["sample"] - seconds["learn"]}


def env_alone_us(algo, task_steps: int, seed: int) -> float:
    """Microseconds per task step of the trial's own vector env (its sub-envs, wrappers, skill
    model and hierarchy) stepped with uniform random actions: sampling without RLlib's modules,
    connectors and episodes."""
    env = algo.env_runner.env
    counters = list(task_step_counters(env.unwrapped))
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    for counter in counters:
        counter.take_task_steps()
    subs = getattr(env.unwrapped, "envs", None)
    multi_agent = isinstance(obs, list)  # the multi-agent vector env: one dict per sub-env
    done, start = 0, time.perf_counter()
    while done < task_steps:
        if multi_agent:
            actions = [{agent: rng.uniform(-1, 1, subs[i].unwrapped.action_spaces[agent].shape)
                        .astype(np.float32) for agent in agents} for i, agents in enumerate(obs)]
        else:
            space = env.action_space
            actions = rng.uniform(-1, 1, space.shape).astype(space.dtype)
        obs, *_ = env.step(actions)
        done += sum(counter.take_task_steps() for counter in counters)
    return (time.perf_counter() - start) / done * 1e6


def profile_method(name: str, params, task: str, blob: dict, iterations: int, seed: int) -> dict:
    method = get_method(name)
    trial = Trial(params, task, seed, blob)
    algo = method.build_config(trial).build_algo()
    try:
        algo.train()  # warm-up: first builds, RLlib's first-iteration costs, SAC's warm-up steps
        plain = unprofiled_split(algo, iterations)
        profiler = cProfile.Profile()
        steps_before = _task_steps(algo)
        start = time.perf_counter()
        profiler.enable()
        for _ in range(iterations):
            result = algo.train()
        profiler.disable()
        train_s = time.perf_counter() - start
        steps = float(result["env_runners"][TASK_STEPS]) - steps_before
        stats = pstats.Stats(profiler).stats
        if DUMP:
            profiler.dump_stats(DUMP / f"{name}.prof")
        evaluation = params.rl.evaluation
        eval_profiler = cProfile.Profile()
        start = time.perf_counter()
        eval_profiler.enable()
        evaluate(method, method.env_config(trial.with_seed(evaluation.seed)), method.modules(algo),
                 episodes=evaluation.episodes, seed=evaluation.seed, gate=0.0,
                 batch_envs=evaluation.batch_envs, stochastic=evaluation.stochastic == "every")
        eval_profiler.disable()
        eval_s = time.perf_counter() - start
        start = time.perf_counter()
        with tempfile.TemporaryDirectory() as folder:
            algo.save_to_path(folder)
        checkpoint_s = time.perf_counter() - start
        env_us = env_alone_us(algo, params.rl.task_steps_per_iteration, seed)
    finally:
        algo.stop()
    split = parts(stats, train_s)
    per_step = {part: seconds / steps * 1e6 for part, seconds in split.items()}
    top = sorted(stats.items(), key=lambda kv: -kv[1][2])[:12]
    return {
        "task_steps": steps, "train_s": train_s, "steps_per_s": steps / train_s,
        "seconds": split, "us_per_task_step": per_step,
        "evaluation_s": eval_s, "evaluation_episodes": params.rl.evaluation.episodes,
        "checkpoint_s": checkpoint_s,
        "unprofiled_us_per_task_step": {
            **{part: plain[part] / plain["task_steps"] * 1e6
               for part in ("sample", "learn", "other")},
            "env alone": env_us},
        "unprofiled_steps_per_s": plain["task_steps"] / plain["train_s"],
        "evaluation_physics_s": own_time(pstats.Stats(eval_profiler).stats, PHYSICS),
        "top_own_time": [{"function": f"{Path(k[0]).name}:{k[1]} {k[2]}", "own_s": v[2],
                          "calls": v[1]} for k, v in top],
    }


def _task_steps(algo) -> float:
    peek = algo.metrics.peek(("env_runners", TASK_STEPS), default=0.0)
    return float(peek)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="slippery_push")
    parser.add_argument("--methods", nargs="+", default=["reskill", "ppo", "reskill_sac"])
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--dump", type=Path, default=None, metavar="DIR",
                        help="also write each method's training profile to DIR/<method>.prof")
    args = parser.parse_args()
    global DUMP
    DUMP = args.dump
    if DUMP:
        DUMP.mkdir(parents=True, exist_ok=True)

    params = load_params()
    torch.set_num_threads(1)  # as a sweep trial (rl.torch_threads)
    torch.manual_seed(args.seed)
    env_id = params.rl.tasks[args.task].env
    obs_dim = pipeline.envs.make_env(env_id).observation_space.shape[0]
    blob = FrozenSkills(SkillModel(model_config(params.skills, obs_dim, 4))).to_config()
    init_ray(params.run.num_cpus)
    report = {"task": args.task, "iterations": args.iterations,
              "task_steps_per_iteration": params.rl.task_steps_per_iteration,
              "envs_per_runner": params.rl.num_envs_per_env_runner, "methods": {}}
    for name in args.methods:
        report["methods"][name] = profile_method(name, params, args.task, blob, args.iterations,
                                                 args.seed)
    for name, r in report["methods"].items():
        print(f"\n{name}: {r['task_steps']:.0f} task steps in {r['train_s']:.1f} s "
              f"({r['steps_per_s']:.0f}/s, sample + learn); evaluation of "
              f"{r['evaluation_episodes']} episodes {r['evaluation_s']:.1f} s "
              f"(physics {r['evaluation_physics_s']:.1f} s), checkpoint {r['checkpoint_s']:.2f} s")
        print(f"  {'part':<32} {'s':>7} {'us/step':>9} {'share':>6}")
        for part, seconds in r["seconds"].items():
            print(f"  {part:<32} {seconds:7.2f} {r['us_per_task_step'][part]:9.0f} "
                  f"{seconds / r['train_s']:6.1%}")
        plain = r["unprofiled_us_per_task_step"]
        print(f"  unprofiled ({r['unprofiled_steps_per_s']:.0f} task steps/s), us per task step: "
              f"sample {plain['sample']:.0f} (the env alone, random actions: "
              f"{plain['env alone']:.0f}), learn {plain['learn']:.0f}, rest {plain['other']:.0f}")
        print("  most own time: " + "; ".join(f"{t['function']} {t['own_s']:.2f} s"
                                              for t in r["top_own_time"][:6]))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(report, indent=2))
    tmp.replace(args.out)


if __name__ == "__main__":
    main()
