"""PPO trials as RLlib configurations: the ReSkill hierarchy (two agents, two modules, per-level
settings) and a flat PPO on the bare task.

``build_ppo_config`` (the hierarchy methods, ``pipeline.rl.methods.reskill``) and
``build_flat_ppo_config`` (``pipeline.rl.methods.ppo``) are where params become RLlib settings;
both share one policy module, learner and set of loss settings per level.

``ReSkillSAC`` is RLlib's SAC for the off-policy methods; for ``reskill_sac`` with a PPO residual
(``ReSkillSACConfig.residual_ppo``, built by ``residual_ppo_config`` from the same pieces as
``build_ppo_config``'s residual) it also drives a second, PPO learner group on the episodes it
samples.
"""

from __future__ import annotations

import math
import tempfile
from typing import Any

import gymnasium as gym
import numpy as np

from ray.rllib.algorithms.ppo import PPO, PPOConfig
from ray.rllib.algorithms.sac import SAC, SACConfig
from ray.rllib.connectors.module_to_env import NormalizeAndClipActions
from ray.rllib.core import ALL_MODULES, COMPONENT_LEARNER, COMPONENT_RL_MODULE
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.utils.metrics import (
    ENV_RUNNER_RESULTS,
    LEARNER_RESULTS,
    NUM_ENV_STEPS_SAMPLED_LIFETIME,
    NUM_MODULE_STEPS_TRAINED_LIFETIME,
    TIMERS,
)

from pipeline.rl.callbacks import make_callbacks
from pipeline.rl.env_runner import FlatEnvRunner, ReSkillEnvRunner
from pipeline.rl.gate import residual_weight
from pipeline.rl.hierarchy import HIGH, RESIDUAL, ReSkillEnv
from pipeline.rl.learner import (KL_EARLY_STOP, MINIBATCH_SIZE, NUM_EPOCHS, VALUE_LR,
                                 TwoRatePPOLearner)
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

    With ``config.residual_ppo`` (``ReSkillSACConfig``; ``reskill_sac``'s PPO residual) it also
    drives a PPO learner group for those modules: SAC's learner group and replay buffer hold
    only the other modules, every sampled episode also goes to one PPO update per iteration,
    whose weights go to the env runners; that learner group is part of the checkpoint
    (``residual_learner_group``) and its stats of the iteration's results.
    """

    _setup_logdir = ReSkillPPO._setup_logdir

    residual_learner_group = None
    """The PPO learner group of the modules SAC does not train (``ReSkillSACConfig.residual_ppo``:
    ``reskill_sac``'s residual), or None: SAC trains every module."""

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
        ppo = getattr(self.config, "residual_ppo", None)
        if ppo is None:
            return
        if not isinstance(buffer, SortedModuleReplayBuffer):
            raise TypeError("a PPO residual needs the multi-agent episode buffer, got "
                            f"{type(buffer).__name__}")
        # The SAC learner group holds only the SAC modules (ReSkillSACLearner), the buffer only
        # their transitions; every sampled episode is also kept whole for the PPO update.
        buffer.keep_only(set(self.config.policies) - set(ppo.policies))
        self.residual_learner_group = ppo.build_learner_group(
            rl_module_spec=ppo.get_multi_rl_module_spec(spaces=self.spaces, inference_only=False))
        self._sync_residual()

    # -- the PPO residual (reskill_sac, residual_learner: ppo) ---------------------------------

    def training_step(self) -> None:
        # RLlib's SAC training step: sample whole episodes into the buffer (which keeps them
        # whole for the residual too), update the SAC modules. Once the episodes sampled since
        # the residual's last update hold an iteration's RLlib env steps, the residual takes
        # one PPO update on all of them, as reskill's PPO trains on each iteration's batch.
        # RLlib ends an iteration at the first training step that has sampled
        # min_sample_timesteps_per_iteration (min_time_s_per_iteration is 0): that is this step,
        # so the residual's stats join the iteration's (result["learners"][<module>]) before
        # RLlib compiles them, at the end of its _run_one_training_iteration.
        super().training_step()
        if self.residual_learner_group is not None and (
                sum(e.env_steps() for e in self.local_replay_buffer.added)
                >= self.config.min_sample_timesteps_per_iteration):
            self._train_residual()

    def _train_residual(self) -> None:
        ppo = self.config.residual_ppo
        modules = set(ppo.policies)
        # Each agent's own episode (a SingleAgentEpisode with its agent and module id): a
        # learner group holding only the residual module cannot take the multi-agent episodes
        # whole (RLlib's GAE connector looks up every module of the batch in the learner's
        # MultiRLModule: KeyError 'high').
        episodes = [agent_episode for episode in self.local_replay_buffer.take_added()
                    for agent_id, agent_episode in episode.agent_episodes.items()
                    if episode.module_for(agent_id) in modules]
        if not episodes:
            return
        with self.metrics.log_time((TIMERS, RESIDUAL_UPDATE_TIMER)):
            # as RLlib's PPO training_step calls it
            results = self.residual_learner_group.update(
                episodes=episodes,
                timesteps={
                    NUM_ENV_STEPS_SAMPLED_LIFETIME: self.metrics.peek(
                        (ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME), default=0),
                    NUM_MODULE_STEPS_TRAINED_LIFETIME: sum(self.metrics.peek(
                        (LEARNER_RESULTS, m, NUM_MODULE_STEPS_TRAINED_LIFETIME), default=0)
                        for m in modules),
                },
                num_epochs=ppo.num_epochs,
                minibatch_size=ppo.minibatch_size,
                shuffle_batch_per_epoch=ppo.shuffle_batch_per_epoch,
            )
        # The per-module stats only: the learners' __all_modules__ counts stay the SAC learner's.
        self.metrics.aggregate([{k: v for k, v in r.items() if k != ALL_MODULES} for r in results],
                               key=LEARNER_RESULTS)
        self._sync_residual()

    def _sync_residual(self) -> None:
        """The PPO learner group's weights to every env runner's residual module."""
        state = self.residual_learner_group.get_state(
            components=f"{COMPONENT_LEARNER}/{COMPONENT_RL_MODULE}", inference_only=True,
        )[COMPONENT_LEARNER]
        # Without the learner's weights sequence number: an env runner ignores weights numbered
        # below the last it took, and the SAC learner's numbers (one per update) run ahead.
        weights = {COMPONENT_RL_MODULE: state[COMPONENT_RL_MODULE]}
        self.env_runner_group.foreach_env_runner(lambda runner: runner.set_state(weights),
                                                 local_env_runner=True)

    # The PPO learner group is one more checkpointed component (weights and optimisers).

    def get_checkpointable_components(self):
        components = super().get_checkpointable_components()
        if self.residual_learner_group is not None:
            components.append((RESIDUAL_LEARNER_GROUP, self.residual_learner_group))
        return components

    def get_state(self, components=None, *, not_components=None, **kwargs):
        state = super().get_state(components, not_components=not_components, **kwargs)
        if (self.residual_learner_group is not None
                and self._check_component(RESIDUAL_LEARNER_GROUP, components, not_components)):
            state[RESIDUAL_LEARNER_GROUP] = self.residual_learner_group.get_state(
                components=self._get_subcomponents(RESIDUAL_LEARNER_GROUP, components),
                not_components=self._get_subcomponents(RESIDUAL_LEARNER_GROUP, not_components),
                **kwargs,
            )
        return state

    def set_state(self, state) -> None:
        super().set_state(state)
        if self.residual_learner_group is not None and RESIDUAL_LEARNER_GROUP in state:
            self.residual_learner_group.set_state(state[RESIDUAL_LEARNER_GROUP])
            self._sync_residual()

    def restore_from_path(self, path, *args, **kwargs):
        # RLlib restores each component from its folder, then syncs the SAC learner group's
        # weights to the env runners; the residual's come from its own learner group.
        super().restore_from_path(path, *args, **kwargs)
        if self.residual_learner_group is not None:
            self._sync_residual()

    def cleanup(self) -> None:
        super().cleanup()
        if self.residual_learner_group is not None:
            self.residual_learner_group.shutdown()


RESIDUAL_LEARNER_GROUP = "residual_learner_group"
"""``ReSkillSAC``'s checkpoint component (folder) of the PPO residual's learner group."""
RESIDUAL_UPDATE_TIMER = "residual_learner_update_timer"


class ReSkillSACConfig(SACConfig):
    """RLlib's SAC config, plus ``residual_ppo``: a ``PPOConfig`` (``residual_ppo_config``) whose
    ``policies`` are the modules PPO trains beside SAC (``ReSkillSAC``), or None (SAC trains
    every module). Those modules' sampled actions reach the env as they are, the SAC modules'
    through RLlib's ``normalize_actions`` (``NormalizeSquashedActions``)."""

    def __init__(self, algo_class=None):
        super().__init__(algo_class=algo_class)
        self.residual_ppo: PPOConfig | None = None

    def build_module_to_env_connector(self, env=None, spaces=None):
        pipeline = super().build_module_to_env_connector(env=env, spaces=spaces)
        if self.residual_ppo is None or not self.normalize_actions:
            return pipeline
        for piece in pipeline.connectors:
            if type(piece) is NormalizeAndClipActions:
                piece.__class__ = NormalizeSquashedActions
                # agent ids: each agent is its own module (agent_is_module)
                piece.raw_agents = frozenset(self.residual_ppo.policies)
                piece.recompute_output_action_space(piece.input_observation_space,
                                                    piece.input_action_space)
        return pipeline


class NormalizeSquashedActions(NormalizeAndClipActions):
    """RLlib's ``normalize_actions`` (u in [-1, 1] mapped onto each agent's action bounds) for
    the SAC modules' squashed actions only; the agents in ``raw_agents`` (the PPO residual) send
    their sampled actions to the env unchanged, as ``reskill``'s ``normalize_actions=False,
    clip_actions=False`` does (the env clips the executed action, not the residual's da)."""

    raw_agents: frozenset = frozenset()

    def recompute_output_action_space(self, input_observation_space, input_action_space):
        space = super().recompute_output_action_space(input_observation_space, input_action_space)
        struct = self._action_space_struct
        if isinstance(struct, dict):
            for agent in self.raw_agents & set(struct):
                # RLlib's unsquash_action and clip_action leave an unbounded Box's actions alone
                struct[agent] = gym.spaces.Box(-np.inf, np.inf, struct[agent].shape,
                                               struct[agent].dtype)
        return space


REPLAY_STREAM = 7  # the replay buffer's stream of a trial seed (SeedSequence entropy word)


def module_spec(level, init_policy: dict | None = None, prior: dict | None = None) -> RLModuleSpec:
    """The RLModule of one level (``rl.high``, ``rl.residual``, a flat method's section);
    ``init_policy``: weights of its mean network to start from; ``prior``: the high level's mean
    lives in the skill space and goes through this prior (``LatentMeanPolicyModule``). The
    residual's (``ResidualPPOParams``) takes its noise from the env when it is correlated."""
    held_noise = getattr(level, "noise_correlation", None) is not None
    return RLModuleSpec(
        module_class=GaussianPolicyModule if prior is None else LatentMeanPolicyModule,
        model_config={
            "hidden": list(level.hidden),
            "log_std_init": level.log_std_init,
            "mean_init_scale": level.mean_init_scale,
            "init_policy": init_policy,
            **({"held_noise": True} if held_noise else {}),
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
        "time_limit": rl.time_limit,
        "seed": seed,
        "residual_weight": residual_weight(0, rl.gate.centre, rl.gate.growth, rl.gate.from_zero),
        "residual_noise_correlation": rl.residual.noise_correlation if uses_residual else None,
    }


def rllib_batch_size(task_steps: int, horizon: int, uses_residual: bool) -> int:
    """RLlib env steps that hold ``task_steps`` task steps.

    With a residual, every task step is a multi-agent step and each skill adds one high-level
    decision step; without one, a multi-agent step is a whole skill of ``horizon`` task steps.
    """
    decisions = math.ceil(task_steps / horizon)
    return task_steps + decisions if uses_residual else decisions


def build_ppo_config(params, task: str, method, seed: int, skills_blob: dict) -> PPOConfig:
    """The PPO configuration of one hierarchy trial (task x method x seed) of ``method``, a
    ``ReSkillMethod``."""
    rl = params.rl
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


def residual_ppo_config(params, seed: int) -> PPOConfig:
    """``reskill``'s residual on its own, for a PPO learner group beside another algorithm
    (``reskill_sac``): ``build_ppo_config``'s module, learner and loss settings of the residual
    (``rl.residual``), as its own (``build_ppo_config`` applies them over the high level's
    through ``algorithm_config_overrides_per_module``: the same per-module config)."""
    rl, level = params.rl, params.rl.residual
    batch = rl.task_steps_per_iteration  # at least this many residual steps per iteration
    return (
        PPOConfig(algo_class=ReSkillPPO)
        .multi_agent(policies=[RESIDUAL], policy_mapping_fn=agent_is_module)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={RESIDUAL: module_spec(level)}))
        .training(train_batch_size_per_learner=batch,
                  minibatch_size=min(level.minibatch_size, batch), num_epochs=level.num_epochs,
                  **_loss_settings(level))
        .learners(learner_class=TwoRatePPOLearner, learner_config_dict=learner_settings(level))
        .debugging(seed=seed)
    )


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
