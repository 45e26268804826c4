"""Task env steps/s of the ReSkill hierarchy against RLlib's flat PPO on the same task.

Three runs, each sampling and learning in one process (``num_env_runners = 0`` and
``num_envs_per_env_runner`` from params, as a sweep trial), with the same PPO settings (task
env steps per iteration, ``rl.ppo``'s minibatch size, epochs and learning rate, 64x64 tanh
networks with a separate value net), all on the same env (``pipeline.rl.task_env.FlatTaskEnv``):

- ``RLlib PPO``: RLlib's own PPO as a user would run it on the task: its default module
  (``DefaultModelConfig``: the same hidden sizes, ``vf_share_layers=False``, a free log-std)
  and its default learner. This is the baseline of the issue's ">= 0.8x".
- ``ppo method``: the library's flat baseline (method ``ppo``, ``pipeline.rl.methods.ppo``) as
  a sweep builds it, with the hierarchy's own module and learner, which are faster than
  RLlib's; the ratio against it is the cost of the hierarchy alone.
- ``ReSkill hierarchy``: the decoder at every step, the flow's inverse every H steps, one more
  RLlib step per skill for the high level's decision and a second module to train.
- ``sac method``: the flat SAC baseline (``pipeline.rl.methods.sac``) at ``rl.sac``'s
  ``updates_per_step``, reported beside the others (not a ratio target: its cost is its
  updates). Its first iteration includes ``rl.sac.learning_starts`` steps without updates,
  hence the warm-up iteration.
- ``sac, fragment 1``: the same with RLlib's default ``rollout_fragment_length`` of 1 (one
  round of updates per ``num_envs`` env steps); the ratio against it is what
  ``rl.sac.rollout_fragment_length`` buys at the same number of updates per step.
- ``sac, RLlib's Q``: the sac method with ``rl.sac.q_network: multi_stream``, RLlib 2.60's own
  Q-functions (s and a through separate MLPs, then a dense tanh fusion net) instead of the SAC
  paper's one MLP on [s, a]; the ratio against it is what ``concat`` buys.
- ``reskill_sac``: off-policy ReSkill (``pipeline.rl.methods.reskill_sac``): the hierarchy's
  sampling, SAC updates of the high level (``updates_per_decision``, batch 256, 256x256) and
  the PPO residual's update per iteration; the ratio against the hierarchy is its cost per
  task step (issue "Off-policy ReSkill": "at what cost in wall time per step").
- ``reskill_sac, RLlib updates``: the same with its SAC learner's three shortcuts replaced by
  RLlib's code, as for ``sac`` below (the multi-agent train batch: the same weights,
  ``tests/test_rl_replay.py``).
- ``sac, RLlib updates``: the sac method with its learner's three per-update shortcuts
  (``pipeline.rl.sac_modules.FiniteSACLearner``: the train batch from the buffer's columns, one
  finiteness check of all gradients, the Polyak update in place) replaced by RLlib's own code;
  the ratio against it is what they buy (the same weights: ``tests/test_rl_replay.py``).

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

import numpy as np
import torch
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.algorithms.sac.torch.sac_torch_learner import SACTorchLearner
from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

import pipeline.envs
from pipeline.config import load_params
from pipeline.rl.algorithm import ReSkillPPO
from pipeline.rl.callbacks import TASK_STEPS, make_callbacks
from pipeline.rl.methods import get_method
from pipeline.rl.sac_modules import FiniteSACLearner, ReSkillSACLearner
from pipeline.rl.skill_policy import FrozenSkills
from pipeline.rl.task_env import FlatTaskEnv
from pipeline.runtime import init_ray
from pipeline.skills.model import SkillModel, model_config

RESULTS = Path(__file__).resolve().parent / "results" / "rl_throughput.json"


RLLIB_PPO, PPO_METHOD, HIERARCHY, SAC_METHOD = ("RLlib PPO", "ppo method", "ReSkill hierarchy",
                                                 "sac method")
SAC_FRAGMENT_1 = "sac, fragment 1"
SAC_RLLIB_UPDATES = "sac, RLlib updates"
SAC_MULTI_STREAM = "sac, RLlib's Q"
RESKILL_SAC = "reskill_sac"
RESKILL_SAC_RLLIB_UPDATES = "reskill_sac, RLlib updates"


class RLlibUpdatesReSkillSACLearner(ReSkillSACLearner):
    """reskill_sac's SAC learner doing each update with RLlib's own code."""

    _make_batch_if_necessary = SACTorchLearner._make_batch_if_necessary
    apply_gradients = SACTorchLearner.apply_gradients
    after_gradient_based_update = SACTorchLearner.after_gradient_based_update


class RLlibUpdatesSACLearner(FiniteSACLearner):
    """The sac method's learner doing each update with RLlib's own code."""

    _make_batch_if_necessary = SACTorchLearner._make_batch_if_necessary
    apply_gradients = SACTorchLearner.apply_gradients
    after_gradient_based_update = SACTorchLearner.after_gradient_based_update


def rllib_ppo(params, env_config: dict, envs_per_runner: int, seed: int):
    """RLlib's PPO with its default module and learner on the flat task, ``rl.ppo``'s settings."""
    rl, level = params.rl, params.rl.ppo
    return (
        PPOConfig(algo_class=ReSkillPPO)
        .environment(FlatTaskEnv, env_config=env_config, normalize_actions=False,
                     clip_actions=True)
        .env_runners(num_env_runners=rl.num_env_runners, rollout_fragment_length="auto",
                     num_envs_per_env_runner=envs_per_runner)
        .training(train_batch_size_per_learner=rl.task_steps_per_iteration,
                  minibatch_size=level.minibatch_size, num_epochs=level.num_epochs, lr=level.lr)
        .rl_module(model_config=DefaultModelConfig(
            fcnet_hiddens=list(level.hidden), fcnet_activation="tanh", vf_share_layers=False,
            free_log_std=True))
        .callbacks(make_callbacks(None, success_window=100))
        .debugging(seed=seed)
        .build_algo()
    )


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
    obs_dim = pipeline.envs.make_env(env_id).observation_space.shape[0]
    skills = FrozenSkills(SkillModel(model_config(params.skills, obs_dim, 4)))
    blob = skills.to_config()
    costs = skill_model_costs(skills, obs_dim)
    init_ray(params.run.num_cpus)
    def library(method: str, learner_class=None, run_params=params, **env_runners):
        config = (get_method(method).build_config(run_params, args.task, args.seed, blob)
                  .env_runners(num_envs_per_env_runner=envs, **env_runners))
        if learner_class is not None:
            config = config.learners(learner_class=learner_class)
        return config.build_algo()

    rllib_q = params.rl.model_copy(
        update={"sac": params.rl.sac.model_copy(update={"q_network": "multi_stream"})})
    flat_config = get_method("ppo").env_config(params, args.task, args.seed, blob)
    algos = {
        RLLIB_PPO: (rllib_ppo(params, flat_config, envs, args.seed), task_steps),
        PPO_METHOD: (library("ppo"), task_steps),
        HIERARCHY: (library("reskill"), task_steps),
        SAC_METHOD: (library("sac"), task_steps),
        SAC_FRAGMENT_1: (library("sac", rollout_fragment_length=1), task_steps),
        SAC_RLLIB_UPDATES: (library("sac", learner_class=RLlibUpdatesSACLearner), task_steps),
        SAC_MULTI_STREAM: (library("sac", run_params=params.model_copy(update={"rl": rllib_q})),
                           task_steps),
        RESKILL_SAC: (library("reskill_sac"), task_steps),
        RESKILL_SAC_RLLIB_UPDATES: (
            library("reskill_sac", learner_class=RLlibUpdatesReSkillSACLearner), task_steps),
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
              for baseline in (RLLIB_PPO, PPO_METHOD)}
    print(f"{'run':>24} | task env steps/s (median, sample + learn) | per iteration")
    for name, values in rates.items():
        print(f"{name:>24} | {medians[name]:41.0f} | " + ", ".join(f"{v:.0f}" for v in values))
    for baseline, ratio in ratios.items():
        print(f"hierarchy / {baseline}: {ratio:.2f}x")
    sac_ratio = medians[SAC_METHOD] / medians[SAC_FRAGMENT_1]
    print(f"sac at rollout_fragment_length {params.rl.sac.rollout_fragment_length} / "
          f"fragment 1: {sac_ratio:.2f}x")
    off_policy_cost = medians[HIERARCHY] / medians[RESKILL_SAC]
    print(f"reskill_sac: {off_policy_cost:.1f}x the wall time per task step of the PPO hierarchy")
    updates_ratio = medians[SAC_METHOD] / medians[SAC_RLLIB_UPDATES]
    reskill_sac_updates_ratio = medians[RESKILL_SAC] / medians[RESKILL_SAC_RLLIB_UPDATES]
    print(f"reskill_sac / reskill_sac with RLlib's update code: {reskill_sac_updates_ratio:.2f}x")
    print(f"sac method / sac with RLlib's update code: {updates_ratio:.2f}x")
    q_ratio = medians[SAC_METHOD] / medians[SAC_MULTI_STREAM]
    print(f"sac with q_network {params.rl.sac.q_network} / with RLlib's multi-stream Q: "
          f"{q_ratio:.2f}x")
    print(f"skill model per call: decoder {costs['decode_us']:.0f} us, "
          f"flow inverse {costs['prior_inverse_us']:.0f} us")
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps({
        "task": args.task, "task_steps_per_iteration": params.rl.task_steps_per_iteration,
        "envs_per_runner": envs, "steps_per_s": medians, "all": rates,
        "ratio_hierarchy_over_rllib_ppo": ratios[RLLIB_PPO],
        "ratio_hierarchy_over_ppo_method": ratios[PPO_METHOD],
        "sac_rollout_fragment_length": params.rl.sac.rollout_fragment_length,
        "ratio_sac_over_fragment_1": sac_ratio,
        "ratio_sac_over_rllib_updates": updates_ratio,
        "sac_q_network": params.rl.sac.q_network,
        "ratio_sac_over_rllib_q": q_ratio,
        "reskill_sac_time_per_step_over_hierarchy": off_policy_cost,
        "ratio_reskill_sac_over_rllib_updates": reskill_sac_updates_ratio,
        "skill_model_us_per_call": costs,
    }, indent=2))


if __name__ == "__main__":
    main()
