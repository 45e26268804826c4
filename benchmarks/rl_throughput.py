"""Task env steps/s of the ReSkill hierarchy against RLlib's flat PPO on the same task.

Both sample and learn in one process (``num_env_runners = 0``, the default in params), with the
same PPO settings (task env steps per iteration, minibatch size, epochs, 64x64 networks with a
separate value net). Flat PPO acts on the task directly; the hierarchy adds the skill decoder at
every step, the flow's inverse every H steps and a second module to train. The two run
interleaved, iteration by iteration after a warm-up, so machine noise hits both alike. The skill
model is freshly initialised: its cost does not depend on training.

    .venv/bin/python benchmarks/rl_throughput.py [--task slippery_push] [--iterations 4]

Prints a table and writes ``benchmarks/results/rl_throughput.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import gymnasium as gym
import torch
from ray.rllib.algorithms.ppo import PPOConfig

import pipeline.envs
from pipeline.config import load_params
from pipeline.rl.algorithm import ReSkillPPO, build_ppo_config, learner_settings, module_spec
from pipeline.rl.callbacks import TASK_STEPS
from pipeline.rl.learner import TwoRatePPOLearner
from pipeline.rl.skill_policy import FrozenSkills
from pipeline.runtime import init_ray
from pipeline.skills.model import SkillModel, model_config

RESULTS = Path(__file__).resolve().parent / "results" / "rl_throughput.json"


def flat_ppo(params, env_id: str, seed: int, envs_per_runner: int = 1):
    rl, level = params.rl, params.rl.residual  # the level that, like flat PPO, acts every step
    gym.register(id="ReSkillBench/Flat-v0", entry_point=lambda **kw: pipeline.envs.make_env(env_id))
    return (
        PPOConfig(algo_class=ReSkillPPO)
        .environment("ReSkillBench/Flat-v0", normalize_actions=False, clip_actions=False)
        .env_runners(num_env_runners=rl.num_env_runners, rollout_fragment_length="auto",
                     num_envs_per_env_runner=envs_per_runner)
        .rl_module(rl_module_spec=module_spec(level))
        .training(train_batch_size_per_learner=rl.task_steps_per_iteration,
                  minibatch_size=level.minibatch_size, num_epochs=rl.num_epochs, lr=level.lr)
        .learners(learner_class=TwoRatePPOLearner, learner_config_dict=learner_settings(level))
        .debugging(seed=seed)
        .build_algo()
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="slippery_push")
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--envs-per-runner", type=int, default=1,
                        help="vectorised envs per env runner, for both runs (training uses 1)")
    args = parser.parse_args()

    params = load_params()
    # As in a sweep trial: Tune gives it 1 CPU and Ray sets OMP_NUM_THREADS=1 in its process.
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    obs_dim = pipeline.envs.make_env(params.rl.tasks[args.task].env).observation_space.shape[0]
    blob = FrozenSkills(SkillModel(model_config(params.skills, obs_dim, 4))).to_config()
    init_ray(params.run.num_cpus)
    algos = {
        "flat PPO": (flat_ppo(params, params.rl.tasks[args.task].env, args.seed,
                              args.envs_per_runner),
                     lambda r: r["env_runners"]["num_env_steps_sampled_lifetime"]),
        "ReSkill hierarchy": (build_ppo_config(params, args.task, "reskill", args.seed, blob)
                              .env_runners(num_envs_per_env_runner=args.envs_per_runner)
                              .build_algo(), lambda r: r["env_runners"][TASK_STEPS]),
    }
    rates: dict[str, list[float]] = {name: [] for name in algos}
    last_steps = {name: 0.0 for name in algos}
    for iteration in range(args.iterations + 1):  # the first iteration is a warm-up
        for name, (algo, steps_of) in algos.items():
            start = time.perf_counter()
            steps = float(steps_of(algo.train()))
            seconds = time.perf_counter() - start
            if iteration > 0:
                rates[name].append((steps - last_steps[name]) / seconds)
            last_steps[name] = steps
    for algo, _ in algos.values():
        algo.stop()

    medians = {name: statistics.median(r) for name, r in rates.items()}
    ratio = medians["ReSkill hierarchy"] / medians["flat PPO"]
    print(f"{'run':>18} | task env steps/s (median, sample + learn) | per iteration")
    for name, values in rates.items():
        print(f"{name:>18} | {medians[name]:41.0f} | " + ", ".join(f"{v:.0f}" for v in values))
    print(f"hierarchy / flat PPO: {ratio:.2f}x")
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps({
        "task": args.task, "task_steps_per_iteration": params.rl.task_steps_per_iteration,
        "envs_per_runner": args.envs_per_runner,
        "steps_per_s": medians, "all": rates, "ratio_hierarchy_over_flat": ratio,
    }, indent=2))


if __name__ == "__main__":
    main()
