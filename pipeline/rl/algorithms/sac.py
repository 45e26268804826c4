"""RLlib's SAC for the off-policy methods (``sac``, ``parrot``, ``reskill_sac``, ``spirl``,
``hac``): seeded replay, and for ``reskill_sac`` with a PPO residual (``ReSkillSACConfig.residual_ppo``,
built by ``pipeline.rl.methods.reskill.residual_ppo_config``) a second, PPO learner group that it
drives on the episodes it samples.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.algorithms.sac import SAC, SACConfig
from ray.rllib.connectors.module_to_env import NormalizeAndClipActions
from ray.rllib.core import ALL_MODULES, COMPONENT_LEARNER, COMPONENT_RL_MODULE
from ray.rllib.utils.metrics import (
    ENV_RUNNER_RESULTS,
    LEARNER_RESULTS,
    NUM_ENV_STEPS_SAMPLED_LIFETIME,
    NUM_MODULE_STEPS_TRAINED_LIFETIME,
    TIMERS,
)

from pipeline.rl.algorithms.ppo import ReSkillPPO, remove_temp_logdir
from pipeline.rl.replay.episodes import (
    FastEpisodeReplayBuffer,
    SortedModuleReplayBuffer,
)
from pipeline.rl.rllib_overrides import check_rllib

check_rllib()  # this module overrides private RLlib methods: fail on an unchecked Ray


class ReSkillSAC(SAC):
    """RLlib's SAC, with its log dir in the system temp dir (as ``ReSkillPPO``) and a replay
    buffer that samples the same transitions for the same trial seed.

    RLlib's episode replay buffers draw from ``np.random.default_rng(seed=None)`` (Ray 2.60):
    fresh entropy in every process, whatever ``debugging(seed=...)`` says, so no SAC trial
    repeated. Here the buffer's generator is seeded from the trial's seed; for two levels the
    buffer also visits the modules in a fixed order
    (``pipeline.rl.replay.episodes.SortedModuleReplayBuffer``) and builds its one-step episodes
    without RLlib's per-transition constructor
    (``pipeline.rl.replay.episodes.FastMultiAgentEpisodeReplayBuffer``: the same episodes, ~2x faster
    per batch, ~4x without the garbage collector's share, in ``benchmarks/replay_sampling.py``
    beside a ``make run``); a single-agent one samples its transitions without slicing
    episodes (``pipeline.rl.replay.episodes.FastEpisodeReplayBuffer``: the same transitions, 13.8x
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
        from ray.rllib.utils.replay_buffers.episode_replay_buffer import (
            EpisodeReplayBuffer,
        )
        from ray.rllib.utils.replay_buffers.multi_agent_episode_buffer import (
            MultiAgentEpisodeReplayBuffer,
        )

        super().setup(config)
        buffer = self.local_replay_buffer
        buffer.rng = np.random.default_rng([int(self.config.seed or 0), REPLAY_STREAM])
        # RLlib 2.60's SACConfig.validate accepts only the names of RLlib's own episode buffers
        # on the new API stack (a class is refused: tests/test_rllib_overrides.py), so the
        # subclass (the same state, faster or sorted sampling: tests/test_rl_replay.py pins it
        # to RLlib's draws) is put in place once the empty buffer is built.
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
        remove_temp_logdir(self)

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
                # RLlib 2.60 builds this connector inside build_module_to_env_connector with no
                # hook for its class; the subclass only narrows which agents it maps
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
