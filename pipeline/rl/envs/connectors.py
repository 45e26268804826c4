"""The env runners' connectors: RLlib's default env-to-module and module-to-env pipelines, one
pass each, for the stateless modules of this package.

RLlib's default pipelines run six connector pieces from the episodes to the module and seven
from the module to the env at every sampling step, each timed into the metrics under its
snake-cased class name, each walking the episodes or the batch again. For the hierarchy that was
the largest cost outside the physics: 150 us of a profiled task step of 1,000
(``benchmarks/profile_trial.py``), more than the learner's epochs. The steps themselves are
few: take each acting agent's last observation, stack them per module, run the module, sample
the action distribution, hand each agent its row, clip or unsquash. ``ObservationsToModule``
and ``ActionsToEnv`` do exactly that, in that order, and write the same batch the defaults
write, the same dtypes and shapes, the same rows of the same torch samples (a module's rows
are sampled in one call, as ``GetActions`` does); ``tests/test_rl_connectors.py`` compares both
pipelines' outputs and the episodes of a whole sample.

They are RLlib's extension point for sampling (``config.env_runners(env_to_module_connector=,
module_to_env_connector=)``, with the defaults switched off; ``one_pass_connectors``). They serve
modules without recurrent state; a method with a stateful module would keep RLlib's defaults
(``ObservationsToModule`` refuses it).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModule
from ray.rllib.env.multi_agent_episode import MultiAgentEpisode
from ray.rllib.utils.numpy import convert_to_numpy
from ray.rllib.utils.spaces.space_utils import (
    batch as batch_items,
    clip_action,
    get_base_struct_from_space,
    unsquash_action,
)

ROWS = "one_pass_rows"
"""``shared_data`` key: per module, the (env index, agent id) of each row of the module's batch."""


class ObservationsToModule(ConnectorV2):
    """Each acting agent's latest observation, stacked per module into a torch batch: what
    RLlib's ``AddObservationsFromEpisodesToBatch``, ``AgentToModuleMapping``,
    ``BatchIndividualItems`` and ``NumpyToTensor`` give a stateless module."""

    _checked = False

    def __call__(self, *, rl_module, batch, episodes, explore=None, shared_data=None, **kwargs):
        if not self._checked:
            _refuse_stateful(rl_module)
            self._checked = True
        if Columns.OBS in batch or not episodes:
            return batch
        if not isinstance(episodes[0], MultiAgentEpisode):
            observations = [episode.get_observations(-1) for episode in episodes]
            return {Columns.OBS: torch.from_numpy(np.stack(observations))}
        rows: dict[Any, list[tuple[int, Any]]] = {}
        items: dict[Any, list[np.ndarray]] = {}
        for env_index, episode in enumerate(episodes):
            if not episode.is_reset:  # a fresh episode: its sub-env resets at the next step
                continue
            latest = episode.get_observations(-1)
            # the set MultiAgentEpisode.get_agents_to_act builds, so its order too
            for agent_id in {a for a in latest if not episode.agent_episodes[a].is_done}:
                module_id = episode.module_for(agent_id)
                rows.setdefault(module_id, []).append((env_index, agent_id))
                items.setdefault(module_id, []).append(latest[agent_id])
        if shared_data is not None:
            shared_data[ROWS] = rows
        return {module_id: {Columns.OBS: torch.from_numpy(np.stack(obs))}
                for module_id, obs in items.items()}


class ActionsToEnv(ConnectorV2):
    """Actions sampled from each module's distribution and handed to their agents and sub-envs:
    what RLlib's ``GetActions``, ``TensorToNumpy``, ``UnBatchToIndividualItems``,
    ``ModuleToAgentUnmapping``, ``NormalizeAndClipActions`` and ``ListifyDataForVectorEnv``
    give the env runner. ``raw_agents``: agents whose sampled actions reach the env unchanged
    whatever ``normalize_actions`` says (``reskill_sac``'s PPO residual beside its SAC high level,
    as ``pipeline.rl.algorithms.sac.NormalizeSquashedActions`` does in RLlib's pipeline)."""

    def __init__(self, *args, normalize_actions: bool, clip_actions: bool,
                 raw_agents: frozenset = frozenset(), **kwargs):
        super().__init__(*args, **kwargs)
        self.normalize_actions = bool(normalize_actions)
        self.clip_actions = bool(clip_actions)
        self.raw_agents = frozenset(raw_agents)
        self._structs: dict = {}

    def __call__(self, *, rl_module, batch, episodes, explore=None, shared_data=None, **kwargs):
        if not isinstance(episodes[0], MultiAgentEpisode):
            columns = convert_to_numpy(_sample_actions(batch, rl_module, explore))
            out = {column: list(values) for column, values in columns.items()}
            out[Columns.ACTIONS] = batch_items(out[Columns.ACTIONS])
            if self.normalize_actions or self.clip_actions:
                struct = self._struct(None)
                out[Columns.ACTIONS_FOR_ENV] = batch_items(
                    [self._for_env(action, struct) for action in columns[Columns.ACTIONS]])
            return out
        rows = shared_data[ROWS]
        out: dict[str, list[dict]] = {}
        for module_id, module_batch in batch.items():
            columns = convert_to_numpy(_sample_actions(module_batch, rl_module[module_id],
                                                       explore))
            for column, values in columns.items():
                per_env = out.setdefault(column, [{} for _ in episodes])
                for row, (env_index, agent_id) in enumerate(rows[module_id]):
                    per_env[env_index][agent_id] = values[row]
        if (self.normalize_actions or self.clip_actions) and Columns.ACTIONS in out:
            out[Columns.ACTIONS_FOR_ENV] = [
                {agent_id: (np.array(action, copy=True) if agent_id in self.raw_agents
                            else self._for_env(action, self._struct(agent_id)))
                 for agent_id, action in actions.items()}
                for actions in out[Columns.ACTIONS]]
        return out

    def _struct(self, agent_id):
        if agent_id not in self._structs:
            space = self.input_action_space
            self._structs[agent_id] = get_base_struct_from_space(
                space if agent_id is None else space[agent_id])
        return self._structs[agent_id]

    def _for_env(self, action, struct):
        # NormalizeAndClipActions deep-copies the actions before changing them: the episode
        # keeps the sampled action, the env gets the unsquashed or clipped one
        action = np.array(action, copy=True)
        return unsquash_action(action, struct) if self.normalize_actions else clip_action(action, struct)


def _sample_actions(batch: dict, module, explore: bool) -> dict:
    """``GetActions``: sample the module's action distribution unless the module acted."""
    if Columns.ACTIONS in batch or Columns.ACTION_DIST_INPUTS not in batch:
        return batch
    cls = (module.get_exploration_action_dist_cls() if explore
           else module.get_inference_action_dist_cls())
    dist = cls.from_logits(batch[Columns.ACTION_DIST_INPUTS])
    if not explore:
        dist = dist.to_deterministic()
    actions = dist.sample()
    batch[Columns.ACTIONS] = actions
    if Columns.ACTION_LOGP not in batch:
        batch[Columns.ACTION_LOGP] = dist.logp(actions)
    return batch


def _refuse_stateful(rl_module) -> None:
    modules = rl_module.values() if isinstance(rl_module, MultiRLModule) else [rl_module]
    stateful = [type(m).__name__ for m in modules if m.is_stateful()]
    if stateful:
        raise ValueError(f"ObservationsToModule serves stateless modules only, got {stateful}: "
                         "sample a recurrent module through RLlib's default pipelines")


def one_pass_connectors(config, raw_agents=()):
    """``config`` (an ``AlgorithmConfig``) sampling through ``ObservationsToModule`` and
    ``ActionsToEnv`` (``raw_agents``: see there) instead of RLlib's default pipelines. Call it
    after the config's ``normalize_actions`` / ``clip_actions`` are set: the connector keeps them."""
    module_to_env = _ModuleToEnv(config.normalize_actions, config.clip_actions,
                                 frozenset(raw_agents))
    return config.env_runners(
        env_to_module_connector=_EnvToModule(),
        module_to_env_connector=module_to_env,
        add_default_connectors_to_env_to_module_pipeline=False,
        add_default_connectors_to_module_to_env_pipeline=False,
    )


class _EnvToModule:
    """Picklable factory (the config travels to Ray workers)."""

    def __call__(self, env=None, spaces=None, device=None):
        return ObservationsToModule()


class _ModuleToEnv:
    def __init__(self, normalize_actions: bool, clip_actions: bool, raw_agents: frozenset):
        self.normalize_actions, self.clip_actions = normalize_actions, clip_actions
        self.raw_agents = raw_agents

    def __call__(self, env=None, spaces=None):
        return ActionsToEnv(normalize_actions=self.normalize_actions,
                            clip_actions=self.clip_actions, raw_agents=self.raw_agents)
