"""Task env steps/s of the ReSkill hierarchy against RLlib's flat PPO on the same task.

Three runs, each sampling and learning in one process (``num_env_runners = 0`` and
``num_envs_per_env_runner`` from params, as a sweep trial), with the same PPO settings (task
env steps per iteration, the residual level's minibatch size, epochs and learning rate, 64x64
tanh networks with a separate value net):

- ``RLlib PPO``: RLlib's own PPO as a user would run it on the task: its default module
  (``DefaultModelConfig``: the same hidden sizes, ``vf_share_layers=False``, a free log-std)
  and its default learner. This is the baseline of the issue's ">= 0.8x".
- ``flat PPO, ReSkill module``: the same flat PPO with the hierarchy's own module and learner
  (``module_spec`` / ``learner_settings`` of ``rl.residual``), which are faster than RLlib's;
  the ratio against it is the cost of the hierarchy alone.
- ``ReSkill hierarchy``: the decoder at every step, the flow's inverse every H steps, one more
  RLlib step per skill for the high level's decision and a second module to train.

The runs are interleaved, iteration by iteration after a warm-up, so machine noise hits them
alike. The skill model is freshly initialised: its cost does not depend on training. Before the
runs, the skill model's two calls are timed on their own: the decoder (every task step) and the
flow's inverse (every skill).

    .venv/bin/python benchmarks/rl_throughput.py [--task slippery_push] [--iterations 4]

Prints a table and writes ``benchmarks/results/rl_throughput.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import timeit
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

import pipeline.envs
from pipeline.config import load_params
from pipeline.rl.algorithm import ReSkillPPO, build_ppo_config, learner_settings, module_spec
from pipeline.rl.callbacks import TASK_STEPS
from pipeline.rl.learner import TwoRatePPOLearner
from pipeline.rl.skill_policy import FrozenSkills
from pipeline.runtime import init_ray
from pipeline.skills.model import SkillModel, model_config

RESULTS = Path(__file__).resolve().parent / "results" / "rl_throughput.json"


FLAT_ENV = "ReSkillBench/Flat-v0"
RLLIB_PPO, FLAT_RESKILL_MODULE, HIERARCHY = "RLlib PPO", "flat PPO, ReSkill module", "ReSkill hierarchy"


def flat_ppo(params, envs_per_runner: int, seed: int, reskill_module: bool):
    """Flat PPO on ``FLAT_ENV`` with the settings of the level that, like it, acts every step."""
    rl, level = params.rl, params.rl.residual
    config = (
        PPOConfig(algo_class=ReSkillPPO)
        .environment(FLAT_ENV, normalize_actions=False, clip_actions=False)
        .env_runners(num_env_runners=rl.num_env_runners, rollout_fragment_length="auto",
                     num_envs_per_env_runner=envs_per_runner)
        .training(train_batch_size_per_learner=rl.task_steps_per_iteration,
                  minibatch_size=level.minibatch_size, num_epochs=level.num_epochs, lr=level.lr)
        .debugging(seed=seed)
    )
    if reskill_module:
        config = config.rl_module(rl_module_spec=module_spec(level)).learners(
            learner_class=TwoRatePPOLearner, learner_config_dict=learner_settings(level))
    else:
        config = config.rl_module(model_config=DefaultModelConfig(
            fcnet_hiddens=list(level.hidden), fcnet_activation="tanh", vf_share_layers=False,
            free_log_std=True))
    return config.build_algo()


def skill_model_costs(skills: FrozenSkills, obs_dim: int, calls: int = 2000) -> dict[str, float]:
    """Microseconds per call of the decoder and of the flow's inverse, on one random state."""
    rng = np.random.default_rng(0)
    obs = rng.normal(size=obs_dim).astype(np.float32)
    g = rng.normal(size=skills.latent_dim).astype(np.float32)
    return {
        "decode_us": timeit.timeit(lambda: skills.decode(obs, g), number=calls) / calls * 1e6,
        "prior_inverse_us":
            timeit.timeit(lambda: skills.prior_inverse(g, obs), number=calls) / calls * 1e6,
    }


def env_steps(result: dict) -> float:
    return result["env_runners"]["num_env_steps_sampled_lifetime"]


def task_steps(result: dict) -> float:
    return result["env_runners"][TASK_STEPS]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="slippery_push")
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--envs-per-runner", type=int, default=None,
                        help="vectorised envs per env runner, for every run "
                             "(default: rl.num_envs_per_env_runner)")
    args = parser.parse_args()

    params = load_params()
    envs = args.envs_per_runner or params.rl.num_envs_per_env_runner
    # As in a sweep trial: Tune gives it 1 CPU and Ray sets OMP_NUM_THREADS=1 in its process.
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    env_id = params.rl.tasks[args.task].env
    gym.register(id=FLAT_ENV, entry_point=lambda **kw: pipeline.envs.make_env(env_id))
    obs_dim = pipeline.envs.make_env(env_id).observation_space.shape[0]
    skills = FrozenSkills(SkillModel(model_config(params.skills, obs_dim, 4)))
    blob = skills.to_config()
    costs = skill_model_costs(skills, obs_dim)
    init_ray(params.run.num_cpus)
    algos = {
        RLLIB_PPO: (flat_ppo(params, envs, args.seed, reskill_module=False), env_steps),
        FLAT_RESKILL_MODULE: (flat_ppo(params, envs, args.seed, reskill_module=True), env_steps),
        HIERARCHY: (build_ppo_config(params, args.task, "reskill", args.seed, blob)
                    .env_runners(num_envs_per_env_runner=envs).build_algo(),
                    task_steps),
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
    ratios = {baseline: medians[HIERARCHY] / medians[baseline]
              for baseline in (RLLIB_PPO, FLAT_RESKILL_MODULE)}
    print(f"{'run':>24} | task env steps/s (median, sample + learn) | per iteration")
    for name, values in rates.items():
        print(f"{name:>24} | {medians[name]:41.0f} | " + ", ".join(f"{v:.0f}" for v in values))
    for baseline, ratio in ratios.items():
        print(f"hierarchy / {baseline}: {ratio:.2f}x")
    print(f"skill model per call: decoder {costs['decode_us']:.0f} us, "
          f"flow inverse {costs['prior_inverse_us']:.0f} us")
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps({
        "task": args.task, "task_steps_per_iteration": params.rl.task_steps_per_iteration,
        "envs_per_runner": envs, "steps_per_s": medians, "all": rates,
        "ratio_hierarchy_over_rllib_ppo": ratios[RLLIB_PPO],
        "ratio_hierarchy_over_flat_reskill_module": ratios[FLAT_RESKILL_MODULE],
        "skill_model_us_per_call": costs,
    }, indent=2))


if __name__ == "__main__":
    main()
