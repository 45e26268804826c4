"""Task env steps/s of the ReSkill hierarchy against RLlib's flat PPO on the same task.

Three runs, each sampling and learning in one process (``num_env_runners = 0`` and
``num_envs_per_env_runner`` from params, as a sweep trial), with the same PPO settings (task
env steps per iteration, ``rl.ppo``'s minibatch size, epochs and learning rate, 64x64 tanh
networks with a separate value net), all on the same env (``pipeline.rl.envs.task_env.FlatTaskEnv``):

- ``RLlib PPO``: RLlib's own PPO as a user would run it on the task: its default module
  (``DefaultModelConfig``: the same hidden sizes, ``vf_share_layers=False``, a free log-std)
  and its default learner: the baseline inside RLlib.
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
  task step (its wall time per step against the hierarchy's).
- ``reskill_sac, RLlib updates``: the same with its SAC learner's three shortcuts replaced by
  RLlib's code, as for ``sac`` below (the multi-agent train batch: the same weights,
  ``tests/test_rl_replay.py``).
- ``reskill_sac, RLlib's Q``: reskill_sac with ``rl.reskill_sac.q_network: multi_stream``
  (its high level's Q-functions as RLlib builds them); the ratio is what ``concat`` buys there.
- ``hac`` and ``hac, RLlib's Q``: the HAC baseline (``pipeline.rl.methods.hac``: two SAC
  levels on relabelled transitions) with ``rl.hac.q_network`` at ``concat`` and at
  ``multi_stream``; the ratio is what ``concat`` buys there.
- ``sac, RLlib updates``: the sac method with its learner's three per-update shortcuts
  (``pipeline.rl.learners.sac.FiniteSACLearner``: the train batch from the buffer's columns, one
  finiteness check of all gradients, the Polyak update in place) replaced by RLlib's own code;
  the ratio against it is what they buy (the same weights: ``tests/test_rl_replay.py``).

- ``SB3 PPO``: Stable-Baselines3's PPO as the anchor, with the same rollout and update sizes
  (``num_envs_per_env_runner`` ``DummyVecEnv`` envs x ``task_steps_per_iteration / envs`` steps
  per rollout, ``rl.ppo``'s minibatch size, epochs, learning rate and hidden sizes, tanh, a
  separate value net) on the same ``FlatTaskEnv``. Optional: ``pip install -e '.[bench]'``
  (``make bench`` does); without it the row is skipped with a note.
- ``physics ceiling``: the task's bare ``mj_step`` over its substeps along a random-action
  rollout (``benchmarks/env_throughput.py``), the rate no method can pass; every run is also
  given as a share of it.
- ``PPO floor`` and ``hierarchy floor``: what no PPO trainer with these settings can pass on one
  core: the task env's own steps (``FlatTaskEnv``, random actions: the physics and the env's
  Python), plus for the hierarchy the skill model's calls (a decode per step, a flow inverse per
  skill), plus the iteration's PPO updates as plain torch does them (each level's epochs x
  minibatches of the clipped surrogate, the KL penalty and the value loss, backward, multi-tensor
  Adam, on random data of the level's sizes): no sampling machinery, no batch building, no
  metrics. ``ppo method`` and ``SB3 PPO`` are also given as a share of the first, the hierarchy
  of the second.
- ``reskill_sac floor``: the same for ``reskill_sac``: the hierarchy floor's env steps and skill
  model calls, the residual's PPO updates, and the high level's SAC updates
  (``rl.reskill_sac.updates_per_decision`` per decision) as plain torch does them (the twin
  critics' targets, both critics, the actor and the temperature one Adam step each, the Polyak
  update in place; batch and hidden sizes from ``rl.reskill_sac``).
- ``headroom``: each floor against the runs it bounds: ``PPO floor / SB3 PPO`` and ``hierarchy
  floor / SB3 PPO`` are the most a trainer doing nothing but that work on this env could run at
  against SB3, and ``reskill_sac floor`` over the hierarchy's (floor and measured) the least
  ``reskill_sac``'s time per task step can be over the hierarchy's.

The runs are interleaved, iteration by iteration after a warm-up, so machine noise hits them
alike; the physics ceiling and the floors' parts are measured once in every round beside them
(medians over the rounds), so the shares and the headroom compare numbers of the same moments.
The skill model is freshly initialised: its cost does not depend on training. Before the
runs, the skill model's two calls are timed on their own: the decoder (every task step) and the
flow's inverse (every skill).

    .venv/bin/python benchmarks/rl_throughput.py [--task slippery_push] [--iterations 4] \
        [--runs "reskill_sac" "reskill_sac, RLlib's Q" spirl ...]

``--runs`` also takes any registered method's name (``spirl``, ``parrot``, ``reskill_no_prior``,
...): its trial as the sweep builds it. With the hierarchy in the run, every method's time per
task step is printed against it: the figures behind ``Method.relative_cost``, which the sweep's
order and ``python -m stages.rl --plan`` use.

Prints a table and writes ``benchmarks/results/rl_throughput.json``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import statistics
import sys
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
from pipeline.rl.agents import HIGH, RESIDUAL
from pipeline.rl.algorithms.ppo import ReSkillPPO
from pipeline.rl.envs.callbacks import TASK_STEPS, make_callbacks
from pipeline.rl.envs.hierarchy import ReSkillEnv
from pipeline.rl.methods import METHODS, get_method
from pipeline.rl.learners.sac import FiniteSACLearner, ReSkillSACLearner
from pipeline.rl.envs.skill_policy import FrozenSkills
from pipeline.rl.envs.task_env import FlatTaskEnv
from pipeline.rl.trial import Trial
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
RESKILL_SAC_MULTI_STREAM = "reskill_sac, RLlib's Q"
HAC_METHOD = "hac"
HAC_MULTI_STREAM = "hac, RLlib's Q"
SB3_PPO = "SB3 PPO"
PPO_FLOOR, HIERARCHY_FLOOR = "PPO floor", "hierarchy floor"
RESKILL_SAC_FLOOR = "reskill_sac floor"
RUNS = (RLLIB_PPO, PPO_METHOD, HIERARCHY, SAC_METHOD, SAC_FRAGMENT_1, SAC_RLLIB_UPDATES,
        SAC_MULTI_STREAM, RESKILL_SAC, RESKILL_SAC_RLLIB_UPDATES, RESKILL_SAC_MULTI_STREAM,
        HAC_METHOD, HAC_MULTI_STREAM, SB3_PPO)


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


class SB3Run:
    """Stable-Baselines3's PPO with the library's PPO sizes; ``train()`` is one rollout of
    ``task_steps_per_iteration`` task steps and its update, as one RLlib iteration."""

    def __init__(self, params, env_config: dict, envs_per_runner: int, seed: int):
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import DummyVecEnv

        rl, level = params.rl, params.rl.ppo
        self.steps_per_rollout = rl.task_steps_per_iteration
        envs = DummyVecEnv([lambda i=i: FlatTaskEnv({**env_config, "seed": seed + i})
                            for i in range(envs_per_runner)])
        self.model = PPO(
            "MlpPolicy", envs, n_steps=self.steps_per_rollout // envs_per_runner,
            batch_size=level.minibatch_size, n_epochs=level.num_epochs, learning_rate=level.lr,
            gamma=level.gamma, gae_lambda=level.gae_lambda, clip_range=level.clip_param,
            policy_kwargs={"net_arch": {"pi": list(level.hidden), "vf": list(level.hidden)},
                           "activation_fn": torch.nn.Tanh},
            seed=seed, device="cpu", verbose=0)
        self.steps = 0.0

    def train(self) -> dict:
        self.model.learn(self.steps_per_rollout, reset_num_timesteps=False)
        self.steps = float(self.model.num_timesteps)
        return {"env_runners": {TASK_STEPS: self.steps}}

    def stop(self) -> None:
        self.model.env.close()


def physics_ceiling(env_id: str, steps: int = 2000, seed: int = 0) -> float:
    """Task env steps/s of nothing but the task's physics (``benchmarks/env_throughput.py``)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from env_throughput import ceiling_steps_per_s

    env = pipeline.envs.make_env(env_id)
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, *env.action_space.shape))
    try:
        return ceiling_steps_per_s(env, actions.astype(np.float32), seed)
    finally:
        env.close()


def env_steps_per_s(env_config: dict, steps: int = 2000, seed: int = 0) -> float:
    """Task env steps/s of the flat methods' env (``FlatTaskEnv``) alone, random actions."""
    env = FlatTaskEnv({**env_config, "seed": seed})
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, *env.action_space.shape))
    env.reset()
    start = time.perf_counter()
    for action in actions.astype(np.float32):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    seconds = time.perf_counter() - start
    env.close()
    return steps / seconds


def ppo_update_seconds(obs_dim: int, act_dim: int, level, rows: int, repeats: int = 3,
                       seed: int = 0) -> float:
    """Seconds of one iteration's PPO updates of one level in plain torch: ``level.num_epochs``
    passes over ``rows`` random samples in minibatches of ``level.minibatch_size``, each the
    clipped surrogate, the KL penalty and the value loss, one backward, multi-tensor Adam steps of
    the policy and the value net (the median of ``repeats``)."""
    generator = torch.Generator().manual_seed(seed)

    def mlp(out: int) -> torch.nn.Sequential:
        layers, width = [], obs_dim
        for hidden in level.hidden:
            layers += [torch.nn.Linear(width, hidden), torch.nn.Tanh()]
            width = hidden
        return torch.nn.Sequential(*layers, torch.nn.Linear(width, out))

    pi, vf = mlp(act_dim), mlp(1)
    log_std = torch.nn.Parameter(torch.zeros(act_dim))
    optimizers = [torch.optim.Adam([*pi.parameters(), log_std], lr=level.lr, foreach=True),
                  torch.optim.Adam(vf.parameters(), lr=level.vf_lr, foreach=True)]
    obs, actions = (torch.randn(rows, obs_dim, generator=generator),
                    torch.randn(rows, act_dim, generator=generator))
    old_mean, old_logp, advantages, targets = (torch.randn(rows, act_dim, generator=generator),
                                               *torch.randn(3, rows, generator=generator))
    clip, minibatch = level.clip_param, level.minibatch_size

    def update(idx: torch.Tensor) -> None:
        mean, std = pi(obs[idx]), log_std.exp()
        logp = (-0.5 * ((actions[idx] - mean) / std) ** 2 - log_std).sum(-1)
        ratio = torch.exp(logp - old_logp[idx])
        surrogate = torch.min(advantages[idx] * ratio,
                              advantages[idx] * ratio.clamp(1 - clip, 1 + clip))
        kl = (log_std + (1 + (old_mean[idx] - mean) ** 2) / (2 * std ** 2) - 0.5).sum(-1)
        value_loss = (vf(obs[idx]).squeeze(-1) - targets[idx]).pow(2)
        loss = (-surrogate.mean() + level.kl_coeff * kl.mean()
                + level.vf_loss_coeff * value_loss.mean())
        for optimizer in optimizers:
            optimizer.zero_grad(set_to_none=True)
        loss.backward()
        for optimizer in optimizers:
            optimizer.step()

    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(level.num_epochs):
            order = torch.randperm(rows, generator=generator)
            for first in range(0, rows, minibatch):
                update(order[first:first + minibatch])
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def sac_update_seconds(obs_dim: int, act_dim: int, section, updates: int = 20,
                       seed: int = 0) -> float:
    """Seconds of one SAC update in plain torch (the median of ``updates`` after a warm-up):
    ``section.batch_size`` random transitions; the twin critics' targets from the actor's
    tanh-squashed sample at s' and the target critics; both critics, the actor (reparameterised,
    through the critics) and the temperature each one Adam step; the targets' Polyak update in
    place. ``section.hidden`` layers, ReLU, each critic one MLP on [s, a] (``q_network:
    concat``)."""
    generator = torch.Generator().manual_seed(seed)

    def mlp(width: int, out: int) -> torch.nn.Sequential:
        layers = []
        for hidden in section.hidden:
            layers += [torch.nn.Linear(width, hidden), torch.nn.ReLU()]
            width = hidden
        return torch.nn.Sequential(*layers, torch.nn.Linear(width, out))

    actor = mlp(obs_dim, 2 * act_dim)
    critics = [mlp(obs_dim + act_dim, 1) for _ in range(2)]
    targets = [mlp(obs_dim + act_dim, 1) for _ in range(2)]
    for target, critic in zip(targets, critics):
        target.load_state_dict(critic.state_dict())
    log_alpha = torch.nn.Parameter(torch.zeros(()))
    critic_opt = torch.optim.Adam([p for c in critics for p in c.parameters()],
                                  lr=section.critic_lr, foreach=True)
    actor_opt = torch.optim.Adam(actor.parameters(), lr=section.actor_lr, foreach=True)
    alpha_opt = torch.optim.Adam([log_alpha], lr=section.alpha_lr)
    n = section.batch_size
    obs, next_obs = (torch.randn(n, obs_dim, generator=generator) for _ in range(2))
    actions = torch.rand(n, act_dim, generator=generator) * 2 - 1
    rewards, dones = torch.rand(n, generator=generator), torch.zeros(n)

    def act(states: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = actor(states).chunk(2, dim=-1)
        std = log_std.clamp(-20, 2).exp()
        raw = mean + std * torch.randn(mean.shape, generator=generator)
        action = torch.tanh(raw)
        logp = (-0.5 * ((raw - mean) / std) ** 2 - std.log() - 0.5 * np.log(2 * np.pi)
                - torch.log(1 - action ** 2 + 1e-6)).sum(-1)
        return action, logp

    def q(nets, states, acts) -> torch.Tensor:
        pair = torch.cat([states, acts], dim=-1)
        return torch.min(*(net(pair).squeeze(-1) for net in nets))

    def update() -> None:
        alpha = log_alpha.exp().detach()
        with torch.no_grad():
            next_action, next_logp = act(next_obs)
            target = rewards + section.gamma * (1 - dones) * (
                q(targets, next_obs, next_action) - alpha * next_logp)
        pair = torch.cat([obs, actions], dim=-1)
        critic_loss = sum(((c(pair).squeeze(-1) - target) ** 2).mean() for c in critics)
        critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        critic_opt.step()
        action, logp = act(obs)
        actor_loss = (alpha * logp - q(critics, obs, action)).mean()
        actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        actor_opt.step()
        alpha_loss = -(log_alpha * (logp.detach() - act_dim)).mean()
        alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.backward()
        alpha_opt.step()
        with torch.no_grad():
            for target_net, critic in zip(targets, critics):
                for t, c in zip(target_net.parameters(), critic.parameters()):
                    t.mul_(1 - section.tau).add_(c, alpha=section.tau)

    update()  # warm-up: the first call allocates
    times = []
    for _ in range(updates):
        start = time.perf_counter()
        update()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def floor_parts(params, flat_config: dict, flat_obs_dim: int, hierarchy_env, costs: dict,
                seed: int) -> dict[str, float]:
    """One measurement of the parts the floors are summed from, in seconds per task step: the
    flat env's own steps, flat PPO's updates, the skill model's calls, each level's PPO updates,
    and ``reskill_sac``'s SAC updates of its high level."""
    rl = params.rl
    steps = rl.task_steps_per_iteration
    horizon = hierarchy_env.skills.horizon

    def level_s(agent: str, level, rows: int) -> float:  # one level's updates, per task step
        return ppo_update_seconds(hierarchy_env.observation_spaces[agent].shape[0],
                                  hierarchy_env.action_spaces[agent].shape[0], level, rows,
                                  repeats=1, seed=seed) / steps

    sac = rl.reskill_sac
    return {
        "env": 1.0 / env_steps_per_s(flat_config, seed=seed),
        "ppo updates": ppo_update_seconds(flat_obs_dim, 4, rl.ppo, steps, repeats=1,
                                          seed=seed) / steps,
        "skill model": (costs["decode_us"] + costs["prior_inverse_us"] / horizon) * 1e-6,
        "high updates": level_s(HIGH, rl.high, -(-steps // horizon)),
        "residual updates": level_s(RESIDUAL, rl.residual, steps),
        # rl.reskill_sac.updates_per_decision SAC updates per decision, one per H task steps
        "reskill_sac high updates": sac_update_seconds(
            hierarchy_env.observation_spaces[HIGH].shape[0],
            hierarchy_env.action_spaces[HIGH].shape[0], sac, seed=seed)
        * sac.updates_per_decision / horizon,
    }


FLOOR_PARTS = {
    PPO_FLOOR: ("env", "ppo updates"),
    HIERARCHY_FLOOR: ("env", "skill model", "high updates", "residual updates"),
    RESKILL_SAC_FLOOR: ("env", "skill model", "residual updates", "reskill_sac high updates"),
}


def floors(seconds: dict[str, float]) -> dict[str, float]:
    """Task env steps/s of the ``PPO floor``, the ``hierarchy floor`` and the ``reskill_sac
    floor`` (module docstring) from their parts' seconds per task step (``floor_parts``)."""
    return {name: 1.0 / sum(seconds[part] for part in parts)
            for name, parts in FLOOR_PARTS.items()}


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


RATIOS = (  # (what it says, numerator run, denominator run, JSON key): where both ran
    ("hierarchy / RLlib PPO", HIERARCHY, RLLIB_PPO, "ratio_hierarchy_over_rllib_ppo"),
    ("hierarchy / ppo method", HIERARCHY, PPO_METHOD, "ratio_hierarchy_over_ppo_method"),
    ("sac at its rollout_fragment_length / fragment 1", SAC_METHOD, SAC_FRAGMENT_1,
     "ratio_sac_over_fragment_1"),
    ("sac method / sac with RLlib's update code", SAC_METHOD, SAC_RLLIB_UPDATES,
     "ratio_sac_over_rllib_updates"),
    ("sac with its q_network / with RLlib's multi-stream Q", SAC_METHOD, SAC_MULTI_STREAM,
     "ratio_sac_over_rllib_q"),
    ("PPO hierarchy / reskill_sac (reskill_sac's wall time per task step, x)", HIERARCHY,
     RESKILL_SAC, "reskill_sac_time_per_step_over_hierarchy"),
    ("reskill_sac / reskill_sac with RLlib's update code", RESKILL_SAC, RESKILL_SAC_RLLIB_UPDATES,
     "ratio_reskill_sac_over_rllib_updates"),
    ("reskill_sac with its q_network / with RLlib's multi-stream Q", RESKILL_SAC,
     RESKILL_SAC_MULTI_STREAM, "ratio_reskill_sac_over_rllib_q"),
    ("hac with its q_network / with RLlib's multi-stream Q", HAC_METHOD, HAC_MULTI_STREAM,
     "ratio_hac_over_rllib_q"),
    ("hierarchy / SB3 PPO", HIERARCHY, SB3_PPO, "ratio_hierarchy_over_sb3_ppo"),
    ("ppo method / SB3 PPO", PPO_METHOD, SB3_PPO, "ratio_ppo_method_over_sb3_ppo"),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="slippery_push")
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--envs-per-runner", type=int, default=None,
                        help="vectorised envs per env runner, for every run "
                             "(default: rl.num_envs_per_env_runner)")
    methods = tuple(m for m in METHODS if m not in RUNS)
    parser.add_argument("--runs", nargs="+", choices=RUNS + methods, default=list(RUNS),
                        metavar="RUN",
                        help=f"the runs to time (default: all): {', '.join(map(repr, RUNS))}; "
                             f"or any method's trial as the sweep builds it: {', '.join(methods)}")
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
        config = (get_method(method).build_config(Trial(run_params, args.task, args.seed, blob))
                  .env_runners(num_envs_per_env_runner=envs, **env_runners))
        if learner_class is not None:
            config = config.learners(learner_class=learner_class)
        return config.build_algo()

    def multi_stream(section: str):
        own = getattr(params.rl, section).model_copy(update={"q_network": "multi_stream"})
        return params.model_copy(update={"rl": params.rl.model_copy(update={section: own})})

    flat_config = get_method("ppo").env_config(Trial(params, args.task, args.seed, blob))
    builders = {
        RLLIB_PPO: lambda: rllib_ppo(params, flat_config, envs, args.seed),
        PPO_METHOD: lambda: library("ppo"),
        HIERARCHY: lambda: library("reskill"),
        SAC_METHOD: lambda: library("sac"),
        SAC_FRAGMENT_1: lambda: library("sac", rollout_fragment_length=1),
        SAC_RLLIB_UPDATES: lambda: library("sac", learner_class=RLlibUpdatesSACLearner),
        SAC_MULTI_STREAM: lambda: library("sac", run_params=multi_stream("sac")),
        RESKILL_SAC: lambda: library("reskill_sac"),
        RESKILL_SAC_RLLIB_UPDATES: lambda: library(
            "reskill_sac", learner_class=RLlibUpdatesReSkillSACLearner),
        RESKILL_SAC_MULTI_STREAM: lambda: library("reskill_sac",
                                                  run_params=multi_stream("reskill_sac")),
        HAC_METHOD: lambda: library("hac"),
        HAC_MULTI_STREAM: lambda: library("hac", run_params=multi_stream("hac")),
        SB3_PPO: lambda: SB3Run(params, flat_config, envs, args.seed),
        **{m: (lambda m=m: library(m)) for m in methods},
    }
    runs = list(args.runs)
    if SB3_PPO in runs and importlib.util.find_spec("stable_baselines3") is None:
        print(f"{SB3_PPO}: skipped, Stable-Baselines3 is not installed (pip install -e '.[bench]')")
        runs.remove(SB3_PPO)
    hierarchy_env = ReSkillEnv(get_method("reskill").env_config(Trial(params, args.task,
                                                                       args.seed, blob)))
    flat_env = FlatTaskEnv({**flat_config, "seed": args.seed})
    flat_obs_dim = flat_env.observation_space.shape[0]
    flat_env.close()
    algos = {name: builders[name]() for name in RUNS + methods if name in runs}
    rates: dict[str, list[float]] = {name: [] for name in algos}
    last_steps = {name: 0.0 for name in algos}
    ceilings, rounds = [], []  # the ceiling and the floors' parts, one measurement per round
    for iteration in range(args.iterations + 1):  # the first iteration is a warm-up
        for name, algo in algos.items():
            start = time.perf_counter()
            steps = float(task_steps(algo.train()))
            seconds = time.perf_counter() - start
            if iteration > 0:
                rates[name].append((steps - last_steps[name]) / seconds)
            last_steps[name] = steps
        if iteration > 0:  # in the same rounds as the runs, so the same noise hits them
            ceilings.append(physics_ceiling(env_id, seed=args.seed))
            rounds.append(floor_parts(params, flat_config, flat_obs_dim, hierarchy_env, costs,
                                      args.seed))
    for algo in algos.values():
        algo.stop()
    ceiling = statistics.median(ceilings)
    floor_seconds = {part: statistics.median(r[part] for r in rounds) for part in rounds[0]}
    floor = floors(floor_seconds)
    floor_parts_us = {part: s * 1e6 for part, s in floor_seconds.items()}

    medians = {name: statistics.median(r) for name, r in rates.items()}
    print(f"{'run':>28} | task env steps/s (median, sample + learn) | of the physics | per iteration")
    print(f"{'physics ceiling':>28} | {ceiling:41.0f} | {1:14.2f} |")
    for name, rate in floor.items():
        print(f"{name:>28} | {rate:41.0f} | {rate / ceiling:14.2f} |")
    for name, values in rates.items():
        print(f"{name:>28} | {medians[name]:41.0f} | {medians[name] / ceiling:14.2f} | "
              + ", ".join(f"{v:.0f}" for v in values))
    ratios = {}
    for label, numerator, denominator, key in RATIOS:
        if numerator in medians and denominator in medians:
            ratios[key] = medians[numerator] / medians[denominator]
            print(f"{label}: {ratios[key]:.2f}x")
    floor_of = {PPO_METHOD: PPO_FLOOR, SB3_PPO: PPO_FLOOR, RLLIB_PPO: PPO_FLOOR,
                HIERARCHY: HIERARCHY_FLOOR, RESKILL_SAC: RESKILL_SAC_FLOOR}
    if HIERARCHY in medians:  # the sweep's cost model (Method.relative_cost): time per step
        relative = {name: medians[HIERARCHY] / rate for name, rate in medians.items()
                    if name in methods or name in (PPO_METHOD, RESKILL_SAC, HAC_METHOD, SAC_METHOD)}
        print("time per task step / the hierarchy's: "
              + ", ".join(f"{name} {value:.2f}" for name, value in relative.items()))
    of_floor = {name: medians[name] / floor[floor_of[name]] for name in medians if name in floor_of}
    for name, share in of_floor.items():
        print(f"{name} / {floor_of[name]}: {share:.2f}")
    headroom = {}  # what a trainer that did nothing but its floor's work would reach
    for floor_name, run in ((PPO_FLOOR, SB3_PPO), (HIERARCHY_FLOOR, SB3_PPO)):
        if run in medians:
            headroom[f"{floor_name} / {run}"] = floor[floor_name] / medians[run]
    headroom[f"{RESKILL_SAC_FLOOR} time per step / {HIERARCHY_FLOOR}'s"] = (
        floor[HIERARCHY_FLOOR] / floor[RESKILL_SAC_FLOOR])
    if HIERARCHY in medians:
        headroom[f"{RESKILL_SAC_FLOOR} time per step / {HIERARCHY}'s"] = (
            medians[HIERARCHY] / floor[RESKILL_SAC_FLOOR])
    for label, value in headroom.items():
        print(f"headroom: {label}: {value:.2f}x")
    print("the floors' parts, us per task step (medians of the rounds): "
          + ", ".join(f"{part} {us:.0f}" for part, us in floor_parts_us.items()))
    print(f"skill model per call: decoder {costs['decode_us']:.0f} us, "
          f"flow inverse {costs['prior_inverse_us']:.0f} us")
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps({
        "task": args.task, "task_steps_per_iteration": params.rl.task_steps_per_iteration,
        "envs_per_runner": envs, "steps_per_s": medians, "all": rates,
        "physics_ceiling_steps_per_s": ceiling,
        "share_of_physics": {name: rate / ceiling for name, rate in medians.items()},
        "floors_steps_per_s": floor, "share_of_floor": of_floor, "headroom": headroom,
        "floor_parts_us_per_task_step": floor_parts_us,
        "time_per_step_over_hierarchy": relative if HIERARCHY in medians else {},
        "sac_rollout_fragment_length": params.rl.sac.rollout_fragment_length,
        "sac_q_network": params.rl.sac.q_network,
        "reskill_sac_q_network": params.rl.reskill_sac.q_network,
        "hac_q_network": params.rl.hac.q_network,
        **ratios,
        "skill_model_us_per_call": costs,
    }, indent=2))


if __name__ == "__main__":
    main()
