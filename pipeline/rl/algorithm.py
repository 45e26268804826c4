"""PPO trials as RLlib configurations: the ReSkill hierarchy (two agents, two modules, per-level
settings) and a flat PPO on the bare task.

``build_ppo_config`` (the hierarchy methods, ``pipeline.rl.methods.reskill``) and
``build_flat_ppo_config`` (``pipeline.rl.methods.ppo``) are where params become RLlib settings;
both share one policy module, learner and set of loss settings per level.
"""

from __future__ import annotations

import math
import tempfile
from typing import Any

import numpy as np

from ray.rllib.algorithms.ppo import PPO, PPOConfig
from ray.rllib.algorithms.sac import SAC
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec

from pipeline.rl.callbacks import make_callbacks
from pipeline.rl.env_runner import FlatEnvRunner, ReSkillEnvRunner
from pipeline.rl.gate import residual_weight
from pipeline.rl.hierarchy import HIGH, RESIDUAL, ReSkillEnv
from pipeline.rl.learner import (KL_EARLY_STOP, MINIBATCH_SIZE, NUM_EPOCHS, VALUE_LR,
                                 TwoRatePPOLearner)
from pipeline.rl.methods import get_method
from pipeline.rl.modules import GaussianPolicyModule, LatentMeanPolicyModule
from pipeline.rl.task_env import FlatTaskEnv
from pipeline.rl.rllib_overrides import check_rllib

check_rllib()  # this module overrides private RLlib methods: fail on an unchecked Ray


class ReSkillPPO(PPO):
    """RLlib's PPO, with its log dir in the system temp dir when no Tune storage is given.

    An Algorithm built outside Tune's own trainable wrapper (as in our Tune function trials and
    in tests) otherwise creates a dir under a hard-coded ``~/ray_results``
    (``ray.train.constants.DEFAULT_STORAGE_PATH``); we write nothing outside the repo and temp.
    """

    def _setup_logdir(self):
        if self._storage:
            return super()._setup_logdir()
        self._logdir = tempfile.mkdtemp(prefix="reskill-rllib-")


class ReSkillSAC(SAC):
    """RLlib's SAC, with its log dir in the system temp dir (as ``ReSkillPPO``) and a replay
    buffer that samples the same transitions for the same trial seed.

    RLlib's episode replay buffers draw from ``np.random.default_rng(seed=None)`` (Ray 2.60):
    fresh entropy in every process, whatever ``debugging(seed=...)`` says, so no SAC trial
    repeated. Here the buffer's generator is seeded from the trial's seed; for two levels the
    buffer also visits the modules in a fixed order
    (``pipeline.rl.sac_modules.SortedModuleReplayBuffer``) and builds its one-step episodes
    without RLlib's per-transition constructor
    (``pipeline.rl.replay.FastMultiAgentEpisodeReplayBuffer``: the same episodes, ~2x faster
    per batch, ~4x without the garbage collector's share, in ``benchmarks/replay_sampling.py``
    beside a ``make run``); a single-agent one samples its transitions without slicing
    episodes (``pipeline.rl.replay.FastEpisodeReplayBuffer``: the same transitions, 13.8x
    faster per batch in ``benchmarks/replay_sampling.py``).
    """

    _setup_logdir = ReSkillPPO._setup_logdir

    def setup(self, config) -> None:
        from ray.rllib.utils.replay_buffers.multi_agent_episode_buffer import (
            MultiAgentEpisodeReplayBuffer,
        )

        from ray.rllib.utils.replay_buffers.episode_replay_buffer import EpisodeReplayBuffer

        from pipeline.rl.replay import FastEpisodeReplayBuffer
        from pipeline.rl.sac_modules import SortedModuleReplayBuffer

        super().setup(config)
        buffer = self.local_replay_buffer
        buffer.rng = np.random.default_rng([int(self.config.seed or 0), REPLAY_STREAM])
        # SAC's config accepts only RLlib's own buffer names, so the subclass (one method
        # more, no state of its own) is put in place once the empty buffer is built.
        if type(buffer) is MultiAgentEpisodeReplayBuffer:
            buffer.__class__ = SortedModuleReplayBuffer
        elif type(buffer) is EpisodeReplayBuffer:
            buffer.__class__ = FastEpisodeReplayBuffer


REPLAY_STREAM = 7  # the replay buffer's stream of a trial seed (SeedSequence entropy word)


def module_spec(level, init_policy: dict | None = None, prior: dict | None = None) -> RLModuleSpec:
    """The RLModule of one level (``rl.high``, ``rl.residual``, a flat method's section);
    ``init_policy``: weights of its mean network to start from; ``prior``: the high level's mean
    lives in the skill space and goes through this prior (``LatentMeanPolicyModule``)."""
    return RLModuleSpec(
        module_class=GaussianPolicyModule if prior is None else LatentMeanPolicyModule,
        model_config={
            "hidden": list(level.hidden),
            "log_std_init": level.log_std_init,
            "mean_init_scale": level.mean_init_scale,
            "init_policy": init_policy,
            **({"prior": prior} if prior is not None else {}),
        },
    )


def learner_settings(level) -> dict[str, Any]:
    """``learner_config_dict`` of one level for ``TwoRatePPOLearner``."""
    return {VALUE_LR: level.vf_lr, MINIBATCH_SIZE: level.minibatch_size,
            NUM_EPOCHS: level.num_epochs, KL_EARLY_STOP: level.kl_early_stop}


def _loss_settings(level) -> dict[str, Any]:
    return {
        "lr": level.lr,
        "clip_param": level.clip_param,
        "gamma": level.gamma,
        "lambda_": level.gae_lambda,
        "entropy_coeff": level.entropy_coeff,
        "vf_loss_coeff": level.vf_loss_coeff,
        "vf_clip_param": math.inf if level.vf_clip_param is None else level.vf_clip_param,
        "kl_coeff": level.kl_coeff,
        "kl_target": level.kl_target,
    }


def env_config(params, task: str, uses_prior: bool, uses_residual: bool, seed: int,
               skills_blob: dict, prior: str = "flow") -> dict[str, Any]:
    """The ``ReSkillEnv`` config of one trial."""
    rl = params.rl
    return {
        "task": rl.tasks[task].env,
        "envs_params": params.envs.model_dump(),
        "uses_prior": uses_prior,
        "prior": prior,
        "uses_residual": uses_residual,
        "skills": skills_blob,
        "high_action_limit": rl.high_action_limit,
        "normalize_observations": rl.normalize_observations,
        "time_aware": rl.time_aware,
        "seed": seed,
        "residual_weight": residual_weight(0, rl.gate.centre, rl.gate.growth, rl.gate.from_zero),
    }


def rllib_batch_size(task_steps: int, horizon: int, uses_residual: bool) -> int:
    """RLlib env steps that hold ``task_steps`` task steps.

    With a residual, every task step is a multi-agent step and each skill adds one high-level
    decision step; without one, a multi-agent step is a whole skill of ``horizon`` task steps.
    """
    decisions = math.ceil(task_steps / horizon)
    return task_steps + decisions if uses_residual else decisions


def build_ppo_config(params, task: str, method, seed: int, skills_blob: dict) -> PPOConfig:
    """The PPO configuration of one hierarchy trial (task x method x seed); ``method`` is a
    ``ReSkillMethod`` or its name."""
    rl = params.rl
    method = get_method(method) if isinstance(method, str) else method
    uses_residual = method.uses_residual
    horizon = int(skills_blob["config"]["horizon"])
    batch = rllib_batch_size(rl.task_steps_per_iteration, horizon, uses_residual)
    agents = [HIGH, RESIDUAL] if uses_residual else [HIGH]
    levels = {HIGH: rl.high, RESIDUAL: rl.residual}
    priors = ({HIGH: {"skills": skills_blob, "obs_normalised": rl.normalize_observations}}
              if method.uses_prior and rl.high_mean_space == "latent" else {})
    config = (
        PPOConfig(algo_class=ReSkillPPO)
        # Raw Gaussian actions reach the env, which clips them: RLlib's action normalisation
        # would squash g into [-1, 1] and rescale it, distorting the prior's N(0, I) base space.
        .environment(
            ReSkillEnv,
            env_config=method.env_config(params, task, seed, skills_blob),
            normalize_actions=False,
            clip_actions=False,
        )
        .env_runners(
            env_runner_cls=ReSkillEnvRunner,
            num_env_runners=rl.num_env_runners,
            num_envs_per_env_runner=rl.num_envs_per_env_runner,
            rollout_fragment_length="auto",
        )
        .multi_agent(policies=list(agents), policy_mapping_fn=agent_is_module)
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(
                rl_module_specs={agent: module_spec(levels[agent], prior=priors.get(agent))
                                 for agent in agents}
            )
        )
        .training(
            train_batch_size_per_learner=batch,
            # Each level's own size applies (pipeline.rl.learner); RLlib checks this one.
            minibatch_size=min(max(levels[a].minibatch_size for a in agents), batch),
            num_epochs=max(levels[a].num_epochs for a in agents),
            **_loss_settings(rl.high),
        )
        .learners(learner_class=TwoRatePPOLearner, learner_config_dict=learner_settings(rl.high))
        .callbacks(make_callbacks(rl.gate, success_window=100))
        .debugging(seed=seed)
        .reporting(metrics_num_episodes_for_smoothing=100)
    )
    # Per-level PPO and learner settings: RLlib applies these over the shared ones per module.
    config.algorithm_config_overrides_per_module = {
        agent: {**_loss_settings(levels[agent]),
                "learner_config_dict": learner_settings(levels[agent])}
        for agent in agents
    }
    return config


def agent_is_module(agent_id, episode, **kwargs):
    """Policy mapping of the hierarchy: each agent (``high``, ``residual``) is its own module."""
    return agent_id


def build_flat_ppo_config(params, level, flat_env_config: dict, seed: int,
                          init_policy: dict | None = None) -> PPOConfig:
    """PPO on the bare task (``FlatTaskEnv``) with one level's settings (``rl.ppo``): the same
    module, learner and loss settings as a level of the hierarchy, one action per task step;
    ``init_policy``: the mean network's starting weights (``bc_finetune``)."""
    rl = params.rl
    batch = rl.task_steps_per_iteration
    return (
        PPOConfig(algo_class=ReSkillPPO)
        .environment(FlatTaskEnv, env_config=flat_env_config, normalize_actions=False,
                     clip_actions=True)
        .env_runners(env_runner_cls=FlatEnvRunner, num_env_runners=rl.num_env_runners,
                     num_envs_per_env_runner=rl.num_envs_per_env_runner,
                     rollout_fragment_length="auto")
        .rl_module(rl_module_spec=module_spec(level, init_policy))
        .training(train_batch_size_per_learner=batch,
                  minibatch_size=min(level.minibatch_size, batch), num_epochs=level.num_epochs,
                  **_loss_settings(level))
        .learners(learner_class=TwoRatePPOLearner, learner_config_dict=learner_settings(level))
        .callbacks(make_callbacks(None, success_window=100))
        .debugging(seed=seed)
        .reporting(metrics_num_episodes_for_smoothing=100)
    )
