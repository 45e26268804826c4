"""The flat SAC methods' replay buffer: RLlib's ``EpisodeReplayBuffer``, sampling faster.

RLlib 2.60 samples a SAC batch one transition at a time: it slices the stored episode
(``SingleAgentEpisode.slice``, which copies every buffer of the episode around the step), builds
a second one-step episode from the slice, runs a one-element IIR filter for the reward and hashes
the step with SHA-256 for a metric. That is ~0.1 s per 256-transition batch here, close to half
of a flat SAC trial's wall time (``benchmarks/replay_sampling.py``).

``FastEpisodeReplayBuffer`` builds the same one-step episodes straight from the stored one, for
the case SAC uses (single transitions, ``n_step`` 1, no sequences, no extra model outputs): the
same random draws in the same order, so the same transitions, the same episodes (ids, steps,
observations, actions, rewards, infos, done flags, ``n_step`` and ``weights``) and the same
sample metrics (``tests/test_rl_replay.py`` compares them with RLlib's). Any other request goes
to RLlib's own code.

The two-level SAC method's buffer (``reskill_sac``): RLlib's ``MultiAgentEpisodeReplayBuffer``,
sampling faster. Its independent sampling (``_sample_independent``, Ray 2.60) does not slice, but
builds each one-step ``SingleAgentEpisode`` through the constructor (six
``InfiniteLookbackBuffer``s, each deriving its space's structure, and a ``validate()``), runs a
one-element IIR filter for the reward and hashes two strings with SHA-256 for the metrics: ~35 ms
of work per batch of 256 transitions per level beside a ``make run``, ~25% of a ``reskill_sac``
iteration in a profile (its list ``index`` of the env step is under 1% of that).
``FastMultiAgentEpisodeReplayBuffer``, for the request SAC's ``training_step`` makes
(independent replay, ``n_step`` 1, no infos, no extra model outputs), puts the same slots and
buffers in place directly and counts the unique steps by the strings RLlib hashes: the same
random draws in the same order, so the same episodes (ids, agent and module ids, steps,
observations, actions, rewards, infos, done flags, ``n_step`` and ``weights``, slot by slot)
and the same sample metrics, RLlib's quirks included (its mean n-step sums the modules' n-steps
but divides by one module's batch, 2.0 for two levels; its per-agent step count goes to the last
agent drawn for each module). ``tests/test_rl_reskill_sac.py`` compares them on a real env
runner's episodes. It returns as many objects as RLlib's, which keep Python's garbage collector
busy either way (``benchmarks/replay_sampling.py``: ~4x less work per batch, ~2x less time once
the collector's passes are counted). Any other request goes to RLlib's own code.
"""

from __future__ import annotations

from collections import defaultdict

import gymnasium as gym
import numpy as np
from ray.rllib.connectors.common import (
    AddObservationsFromEpisodesToBatch,
    AddStatesFromEpisodesToBatch,
    AddTimeDimToBatchAndZeroPad,
    AgentToModuleMapping,
    BatchIndividualItems,
    NumpyToTensor,
)
from ray.rllib.connectors.learner import (
    AddColumnsFromEpisodesToTrainBatch,
    AddNextObservationsFromEpisodesToTrainBatch,
)
from ray.rllib.core import ALL_MODULES, DEFAULT_MODULE_ID
from ray.rllib.core.columns import Columns
from ray.rllib.env.multi_agent_episode import MultiAgentEpisode
from ray.rllib.env.single_agent_episode import _REWARDS_BOX_SPACE, SingleAgentEpisode
from ray.rllib.env.utils.infinite_lookback_buffer import InfiniteLookbackBuffer
from ray.rllib.policy.sample_batch import MultiAgentBatch, SampleBatch
from ray.rllib.utils.metrics import (
    CONNECTOR_PIPELINE_TIMER,
    LEARNER_CONNECTOR,
    LEARNER_CONNECTOR_SUM_EPISODES_LENGTH_IN,
    LEARNER_CONNECTOR_SUM_EPISODES_LENGTH_OUT,
)
from ray.rllib.utils.replay_buffers.episode_replay_buffer import EpisodeReplayBuffer
from ray.rllib.utils.replay_buffers.multi_agent_episode_buffer import (
    MultiAgentEpisodeReplayBuffer,
)
from ray.rllib.utils.spaces.space_utils import get_base_struct_from_space

from pipeline.rl.rllib_overrides import check_rllib

check_rllib()  # this module overrides private RLlib methods: fail on an unchecked Ray

OBS, NEXT_OBS, ACTIONS, REWARDS = Columns.OBS, Columns.NEXT_OBS, Columns.ACTIONS, Columns.REWARDS
TERMINATEDS, TRUNCATEDS = Columns.TERMINATEDS, Columns.TRUNCATEDS


class FastEpisodeReplayBuffer(EpisodeReplayBuffer):
    def _sample_episodes(self, num_items=None, *, batch_size_B=None, batch_length_T=None,
                         n_step=None, gamma=0.99, include_infos=False,
                         include_extra_model_outputs=False, to_numpy=False, lookback=1,
                         min_batch_length_T=0, **kwargs):
        if (batch_length_T or min_batch_length_T or n_step != 1 or include_extra_model_outputs
                or isinstance(n_step, tuple)):
            return super()._sample_episodes(
                num_items, batch_size_B=batch_size_B, batch_length_T=batch_length_T,
                n_step=n_step, gamma=gamma, include_infos=include_infos,
                include_extra_model_outputs=include_extra_model_outputs, to_numpy=to_numpy,
                lookback=lookback, min_batch_length_T=min_batch_length_T, **kwargs)
        batch_size_B = num_items if num_items is not None else (batch_size_B or self.batch_size_B)
        self._last_sampled_indices = []
        sampled, steps, episode_indices = OneStepEpisodes(), set(), set()
        rows = {OBS: [], NEXT_OBS: [], ACTIONS: [], REWARDS: [], TERMINATEDS: [], TRUNCATEDS: []}
        structs = {}  # id(space) -> (space, its structure): RLlib derives it per episode
        draw, indices, stored = self.rng.integers, self._indices, self.episodes
        for _ in range(batch_size_B):
            # RLlib's draw, one per transition
            index_tuple = indices[draw(len(indices))]
            episode_idx, ts = index_tuple[0] - self._num_episodes_evicted, index_tuple[1]
            episode = stored[episode_idx]
            at_end = ts + 1 == len(episode)  # the slice keeps the episode's done flags
            observation, next_observation = (_item(episode.observations, ts),
                                             _item(episode.observations, ts + 1))
            action = _item(episode.actions, ts)
            # a one-step discounted sum is the reward itself (RLlib: scipy's lfilter)
            reward = np.float64(_item(episode.rewards, ts))
            terminated, truncated = at_end and episode.is_terminated, at_end and episode.is_truncated
            # The episode SingleAgentEpisode(...) makes of these (len_lookback_buffer=0,
            # t_started=ts), its buffers put in place directly.
            observation_space, action_space = episode.observation_space, episode.action_space
            one_step = SingleAgentEpisode.__new__(SingleAgentEpisode)
            one_step.id_ = episode.id_
            one_step.agent_id = episode.agent_id
            one_step.module_id = episode.module_id
            one_step.multi_agent_episode_id = None
            one_step._observation_space = observation_space
            one_step.observations = _buffer([observation, next_observation], observation_space,
                                            _struct(structs, observation_space))
            one_step.infos = _buffer([_item(episode.infos, ts), _item(episode.infos, ts + 1)],
                                     None, None)
            one_step._action_space = action_space
            one_step.actions = _buffer([action], action_space, _struct(structs, action_space))
            one_step.rewards = _buffer([reward], _REWARDS_BOX_SPACE,
                                       _struct(structs, _REWARDS_BOX_SPACE))
            one_step.is_terminated = terminated
            one_step.is_truncated = truncated
            one_step.extra_model_outputs = {
                "n_step": _buffer(np.full((1 + lookback,), 1), None, None, lookback),
                "weights": _buffer(np.ones((1 + lookback,)), None, None, lookback)}
            _set_bookkeeping(one_step, ts)
            sampled.append(one_step)
            for column, value in ((OBS, observation), (NEXT_OBS, next_observation),
                                  (ACTIONS, action), (REWARDS, reward),
                                  (TERMINATEDS, terminated), (TRUNCATEDS, truncated)):
                rows[column].append(value)
            steps.add((episode.id_, ts))
            episode_indices.add(episode_idx)
        if batch_size_B and lookback == 0 and all(isinstance(space, gym.spaces.Box)
                                                  for space, _ in structs.values()):
            sampled.columns = {DEFAULT_MODULE_ID: _columns(rows)}
        self.sampled_timesteps += batch_size_B
        self._log_sample_metrics(batch_size_B, len(episode_indices), len(steps))
        return sampled

    def _log_sample_metrics(self, sampled: int, episodes: int, unique_steps: int) -> None:
        """The metrics RLlib's ``_sample_episodes`` logs, with the same values."""
        from ray.rllib.core import DEFAULT_AGENT_ID, DEFAULT_MODULE_ID

        self._update_sample_metrics(
            num_env_steps_sampled=sampled, num_episodes_per_sample=episodes,
            num_env_steps_per_sample=unique_steps, sampled_n_step=1.0, num_resamples=0,
            agent_to_num_steps_sampled={DEFAULT_AGENT_ID: sampled},
            agent_to_num_episodes_per_sample={DEFAULT_AGENT_ID: episodes},
            agent_to_num_steps_per_sample={DEFAULT_AGENT_ID: unique_steps},
            agent_to_sampled_n_step={DEFAULT_AGENT_ID: 1.0},
            agent_to_num_resamples={DEFAULT_AGENT_ID: 0},
            module_to_num_steps_sampled={DEFAULT_MODULE_ID: sampled},
            module_to_num_episodes_per_sample={DEFAULT_MODULE_ID: episodes},
            module_to_num_steps_per_sample={DEFAULT_MODULE_ID: unique_steps},
            module_to_sampled_n_step={DEFAULT_MODULE_ID: 1.0},
            module_to_num_resamples={DEFAULT_MODULE_ID: 0},
        )


class FastMultiAgentEpisodeReplayBuffer(MultiAgentEpisodeReplayBuffer):
    """RLlib's multi-agent episode buffer, its one-step episodes put together directly (see
    above)."""

    def _sample_independent(self, batch_size_B, batch_length_T, n_step, gamma, include_infos,
                            include_extra_model_outputs, modules_to_sample):
        if (type(n_step) is not int or n_step != 1 or include_infos or include_extra_model_outputs
                or not batch_size_B or batch_size_B < 1):
            return super()._sample_independent(
                batch_size_B=batch_size_B, batch_length_T=batch_length_T, n_step=n_step,
                gamma=gamma, include_infos=include_infos,
                include_extra_model_outputs=include_extra_model_outputs,
                modules_to_sample=modules_to_sample)
        # RLlib's loop (batch_length_T plays no part in it), each step as it does it, n = 1.
        sampled = []
        num_env_steps_sampled = 0
        agent_to_num_steps_sampled, module_to_num_steps_sampled = defaultdict(int), defaultdict(int)
        env_steps = set()
        agent_to_steps, module_to_steps = defaultdict(set), defaultdict(set)
        episode_idxs = set()
        agent_to_episodes, module_to_episodes = defaultdict(set), defaultdict(set)
        n_steps, agent_to_n_steps, module_to_n_steps = [], defaultdict(list), defaultdict(list)
        num_resamples = 0
        agent_to_num_resamples, module_to_num_resamples = defaultdict(int), defaultdict(int)
        structs = {}  # id(space) -> (space, its structure): RLlib derives it per buffer
        rewards_struct = get_base_struct_from_space(_REWARDS_BOX_SPACE)
        modules_to_sample = modules_to_sample or set(self._module_to_indices.keys())
        draw, episodes, evicted = self.rng.integers, self.episodes, self._num_episodes_evicted
        rows = {}  # per module, for the columns of the sample (one_step_train_batch)
        for module_id in modules_to_sample:
            module_rows = rows[module_id] = defaultdict(list)  # per (episode, agent): below
            module_indices = self._module_to_indices[module_id]
            B = 0
            while B < batch_size_B:
                index_tuple = module_indices[draw(len(module_indices))]
                ma_episode_idx, agent_id, ts = (index_tuple[0] - evicted, index_tuple[1],
                                                index_tuple[2])
                ma_episode = episodes[ma_episode_idx]
                sa_episode = ma_episode.agent_episodes[agent_id]
                length = sa_episode.t - sa_episode.t_started  # len(sa_episode)
                if ts + 1 > length:
                    num_resamples += 1
                    agent_to_num_resamples[agent_id] += 1
                    module_to_num_resamples[module_id] += 1
                    continue
                # a one-step discounted sum is the reward itself (RLlib: scipy's lfilter)
                reward = np.float64(_item(sa_episode.rewards, ts))
                at_end = ts + 1 >= length
                observation, next_observation = (_item(sa_episode.observations, ts),
                                                 _item(sa_episode.observations, ts + 1))
                action = _item(sa_episode.actions, ts)
                terminated = at_end and sa_episode.is_terminated
                truncated = at_end and sa_episode.is_truncated
                module_rows[(ma_episode.id_, agent_id)].append(
                    (observation, next_observation, action, reward, terminated, truncated))
                for space in (sa_episode.observation_space, sa_episode.action_space):
                    _struct(structs, space)  # the spaces' structures, for the columns below
                sampled.append((ma_episode.id_, sa_episode, ts, observation, next_observation,
                                action, reward, terminated, truncated))
                episode_idxs.add(ma_episode_idx)
                agent_to_episodes[sa_episode.agent_id].add(sa_episode.id_)
                module_to_episodes[module_id].add(sa_episode.id_)
                # RLlib counts the SHA-256 hashes of these strings: as many as the strings
                env_t = ma_episode.env_t_to_agent_t[agent_id].data.index(ts)
                env_steps.add(f"{ma_episode.id_}-{env_t}")
                agent_step = f"{sa_episode.id_}-{ts}"
                agent_to_steps[agent_id].add(agent_step)
                module_to_steps[module_id].add(agent_step)
                n_steps.append(1)
                agent_to_n_steps[agent_id].append(1)
                module_to_n_steps[module_id].append(1)
                B += 1
            self.sampled_timesteps_per_module[module_id] += B
            num_env_steps_sampled += B
            agent_to_num_steps_sampled[agent_id] += B  # RLlib's: the last agent drawn
            module_to_num_steps_sampled[module_id] += B
        self.sampled_timesteps += batch_size_B
        self._update_sample_metrics(
            num_env_steps_sampled=num_env_steps_sampled,
            num_episodes_per_sample=len(episode_idxs),
            num_env_steps_per_sample=len(env_steps),
            sampled_n_step=sum(n_steps) / batch_size_B,  # RLlib's: over one module's batch
            num_resamples=num_resamples,
            agent_to_num_steps_sampled=agent_to_num_steps_sampled,
            agent_to_num_episodes_per_sample={a: len(s) for a, s in agent_to_episodes.items()},
            agent_to_num_steps_per_sample={a: len(s) for a, s in agent_to_steps.items()},
            agent_to_sampled_n_step={a: sum(n) / len(n) for a, n in agent_to_n_steps.items()},
            agent_to_num_resamples=agent_to_num_resamples,
            module_to_num_steps_sampled=module_to_num_steps_sampled,
            module_to_num_episodes_per_sample={m: len(s) for m, s in module_to_episodes.items()},
            module_to_num_steps_per_sample={m: len(s) for m, s in module_to_steps.items()},
            module_to_sampled_n_step={m: sum(n) / len(n) for m, n in module_to_n_steps.items()},
            module_to_num_resamples=module_to_num_resamples,
        )
        draws = sampled
        sampled = OneStepEpisodes.deferred(
            len(draws), lambda: [_multi_agent_one_step(draw, structs, rewards_struct)
                                 for draw in draws])
        if all(isinstance(space, gym.spaces.Box) for space, _ in structs.values()):
            sampled.columns = {module_id: _columns(_grouped_rows(module_rows))
                               for module_id, module_rows in rows.items()}
        return sampled


def _multi_agent_one_step(draw: tuple, structs: dict, rewards_struct) -> SingleAgentEpisode:
    """The one-step episode RLlib's multi-agent buffer makes of one draw (n = 1, no infos)."""
    (ma_episode_id, sa_episode, ts, observation, next_observation, action, reward, terminated,
     truncated) = draw
    one_step = SingleAgentEpisode.__new__(SingleAgentEpisode)
    one_step.id_ = sa_episode.id_
    one_step.agent_id = sa_episode.agent_id
    one_step.module_id = sa_episode.module_id
    one_step.multi_agent_episode_id = ma_episode_id
    observation_space, action_space = sa_episode.observation_space, sa_episode.action_space
    one_step._observation_space = observation_space
    one_step.observations = _buffer([observation, next_observation], observation_space,
                                    _struct(structs, observation_space))
    one_step.infos = _buffer([{}, {}], None, None)
    one_step._action_space = action_space
    one_step.actions = _buffer([action], action_space, _struct(structs, action_space))
    one_step.rewards = _buffer([reward], _REWARDS_BOX_SPACE, rewards_struct)
    one_step.is_terminated = terminated
    one_step.is_truncated = truncated
    one_step.extra_model_outputs = {"weights": _buffer([1.0], None, None),
                                    "n_step": _buffer([1], None, None)}
    _set_bookkeeping(one_step, ts)
    return one_step


def _set_bookkeeping(one_step: SingleAgentEpisode, ts: int) -> None:
    """The rest of what ``SingleAgentEpisode(..., t_started=ts, len_lookback_buffer=0)`` sets
    on a one-step episode built without its constructor."""
    one_step.t_started = ts
    one_step.t = ts + 1
    one_step._custom_data = {}
    one_step._start_time = None
    one_step._last_step_time = None
    one_step._last_added_observation = None
    one_step._last_added_infos = None


def _item(buffer: InfiniteLookbackBuffer, index: int):
    """``buffer.get(index)`` for an index >= 0 (for a numpy buffer, its own fast path inlined)."""
    if buffer.finalized and isinstance(buffer.data, np.ndarray):
        return buffer.data[buffer.lookback + index]
    return buffer.get(index)


def _struct(structs: dict, space):
    """``get_base_struct_from_space(space)``, derived once per space and batch."""
    known = structs.get(id(space))
    if known is None or known[0] is not space:
        known = structs[id(space)] = (space, get_base_struct_from_space(space))
    return known[1]


def _buffer(data, space, struct, lookback: int = 0) -> InfiniteLookbackBuffer:
    """``InfiniteLookbackBuffer(data, lookback=lookback, space=space)``, its space's structure
    given."""
    made = InfiniteLookbackBuffer.__new__(InfiniteLookbackBuffer)
    made.data = data
    made.lookback = min(lookback, len(data))
    made.finalized = not isinstance(data, list)
    made._space = space
    made._space_struct = struct
    return made


def _grouped_rows(by_agent_episode: dict) -> dict:
    """A module's sampled transitions, (obs, next obs, action, reward, terminated, truncated)
    per (multi-agent episode, agent), as rows in the order RLlib's multi-agent learner
    connector batches them: grouped by the episode and agent they came from, the groups in the
    order each was first drawn, each group in its draws' order."""
    columns = (OBS, NEXT_OBS, ACTIONS, REWARDS, TERMINATEDS, TRUNCATEDS)
    rows = {column: [] for column in columns}
    for transitions in by_agent_episode.values():  # a dict keeps first-insertion order
        for transition in transitions:
            for column, value in zip(columns, transition):
                rows[column].append(value)
    return rows


def _columns(rows: dict) -> dict:
    """The columns RLlib's learner connector pieces before ``NumpyToTensor`` make of one-step
    episodes of Box spaces (n_step 1, no lookback): each step's values stacked, in RLlib's
    dtypes (the rewards and weights float64, as its one-step episodes hold them)."""
    count = len(rows[OBS])
    return {
        OBS: np.stack(rows[OBS]),
        NEXT_OBS: np.stack(rows[NEXT_OBS]),
        ACTIONS: np.stack(rows[ACTIONS]),
        REWARDS: np.array(rows[REWARDS], dtype=np.float64),
        TERMINATEDS: np.array(rows[TERMINATEDS], dtype=bool),
        TRUNCATEDS: np.array(rows[TRUNCATEDS], dtype=bool),
        "n_step": np.full((count,), 1),
        "weights": np.ones((count,)),
    }


class OneStepEpisodes(list):
    """A fast buffer's sample: the one-step episodes RLlib's buffer returns, and (for Box
    spaces) ``columns``, per module the same transitions as the numpy columns RLlib's learner
    connector would make of them, for ``one_step_train_batch``.

    ``deferred(count, build)``: a sample whose episodes are built by ``build()`` only when
    something reads them; the SAC learners' fast path reads only ``columns`` and ``len``, so a
    training step builds none (RLlib's own path, and the tests that compare the episodes with
    RLlib's, read them and get them)."""

    columns: dict | None = None
    _build = None
    _count = 0

    @classmethod
    def deferred(cls, count: int, build) -> OneStepEpisodes:
        sample = cls()
        sample._build, sample._count = build, count
        return sample

    def _built(self) -> OneStepEpisodes:
        if self._build is not None:
            build, self._build = self._build, None
            super().extend(build())
        return self

    def __len__(self) -> int:
        return self._count if self._build is not None else super().__len__()

    def __bool__(self) -> bool:
        return len(self) > 0

    def __iter__(self):
        return super(OneStepEpisodes, self._built()).__iter__()

    def __reversed__(self):
        return super(OneStepEpisodes, self._built()).__reversed__()

    def __getitem__(self, index):
        return super(OneStepEpisodes, self._built()).__getitem__(index)

    def __contains__(self, item) -> bool:
        return super(OneStepEpisodes, self._built()).__contains__(item)

    def __eq__(self, other) -> bool:
        return super(OneStepEpisodes, self._built()).__eq__(other)

    __hash__ = None

    def __repr__(self) -> str:
        return super(OneStepEpisodes, self._built()).__repr__()

    def __reduce__(self):
        return (_one_step_episodes, (list(self), self.columns))

    def copy(self) -> list:
        return list(self)

    def index(self, *args) -> int:
        return super(OneStepEpisodes, self._built()).index(*args)

    def count(self, item) -> int:
        return super(OneStepEpisodes, self._built()).count(item)

    def __add__(self, other) -> list:
        return list(self) + list(other)


def _one_step_episodes(episodes: list, columns: dict | None) -> OneStepEpisodes:
    sample = OneStepEpisodes(episodes)
    sample.columns = columns
    return sample


SAC_LEARNER_CONNECTOR = (AddObservationsFromEpisodesToBatch,
                         AddNextObservationsFromEpisodesToTrainBatch,
                         AddNextObservationsFromEpisodesToTrainBatch,  # DQN's, then SAC's
                         AddColumnsFromEpisodesToTrainBatch, AddTimeDimToBatchAndZeroPad,
                         AddStatesFromEpisodesToBatch, BatchIndividualItems, NumpyToTensor)
"""The pieces of RLlib's default SAC learner connector (Ray 2.60, single agent)."""
MULTI_AGENT_SAC_LEARNER_CONNECTOR = SAC_LEARNER_CONNECTOR[:-2] + (
    AgentToModuleMapping, BatchIndividualItems, NumpyToTensor)
"""The same for a multi-agent module (``reskill_sac``, ``spirl``)."""


def one_step_train_batch(learner, training_data) -> MultiAgentBatch | None:
    """The train batch ``learner``'s connector makes of a fast buffer's sample (flat or
    multi-agent),
    made from the sample's ``columns``: the pipeline's last piece (``NumpyToTensor``) on them,
    the learner connector's episode-length metrics logged as it logs them, and its pipeline
    timer (not its per-piece timers). None, and RLlib's own path, for anything else: other
    training data, a connector other than RLlib's default SAC one, several or stateful modules.
    """
    episodes = training_data.episodes
    columns = getattr(episodes, "columns", None)
    connector = learner._learner_connector
    if (columns is None or training_data.batch is not None or connector is None
            or tuple(type(piece) for piece in connector.connectors) not in (
                SAC_LEARNER_CONNECTOR, MULTI_AGENT_SAC_LEARNER_CONNECTOR)
            or set(learner.module.keys()) != set(columns)
            or any(learner.module[module_id].is_stateful() for module_id in columns)):
        return None
    metrics, count = learner.metrics, len(episodes)  # each episode one step
    metrics.log_value((ALL_MODULES, LEARNER_CONNECTOR_SUM_EPISODES_LENGTH_IN), count)
    with metrics.log_time((ALL_MODULES, LEARNER_CONNECTOR, CONNECTOR_PIPELINE_TIMER)):
        batch = connector.connectors[-1](
            rl_module=learner.module,
            batch={module_id: dict(module_columns) for module_id, module_columns in columns.items()},
            episodes=episodes, shared_data={}, metrics=metrics)
    metrics.log_value((ALL_MODULES, LEARNER_CONNECTOR_SUM_EPISODES_LENGTH_OUT), count)
    return MultiAgentBatch({module_id: SampleBatch(data) for module_id, data in batch.items()},
                           env_steps=count)


AGENT_KEYED_EPISODE_STATE = ("_agent_to_module_mapping", "agent_t_started", "env_t_to_agent_t",
                             "_hanging_actions_end", "_hanging_extra_model_outputs_end",
                             "_hanging_rewards_end", "_hanging_rewards_begin")
"""The per-agent entries of ``MultiAgentEpisode.get_state()`` (Ray 2.60) besides
``agent_episodes``."""


def only_modules(episode: MultiAgentEpisode, modules) -> MultiAgentEpisode:
    """``episode`` with only the agents mapped to ``modules``, rebuilt through RLlib's own
    ``get_state`` / ``from_state`` with the other agents' entries left out: the same episode id,
    env steps and done flags, the kept agents' episodes as they were (the buffer deep-copies
    what it stores, as RLlib's does). ``reskill_sac``'s buffer with a PPO residual stores its
    episodes this way (``pipeline.rl.replay.episodes.SortedModuleReplayBuffer.keep_only``)."""
    kept = {agent for agent in episode.agent_episodes if episode.module_for(agent) in modules}
    state = episode.get_state()
    for key in AGENT_KEYED_EPISODE_STATE:
        entries = state[key]
        filtered = {agent: value for agent, value in entries.items() if agent in kept}
        state[key] = (defaultdict(entries.default_factory, filtered)
                      if isinstance(entries, defaultdict) else filtered)
    state["agent_episodes"] = [(agent, s) for agent, s in state["agent_episodes"] if agent in kept]
    return MultiAgentEpisode.from_state(state)


class SortedModuleReplayBuffer(FastMultiAgentEpisodeReplayBuffer):
    """RLlib's multi-agent episode buffer, sampling the modules in sorted order (see above), each
    module's transitions as RLlib does, without its per-transition episode constructor
    (``pipeline.rl.replay.episodes.FastMultiAgentEpisodeReplayBuffer``)."""

    _kept_modules: frozenset | None = None
    """The modules whose transitions are stored (``keep_only``); None: all of them."""
    _added: list | None = None

    def keep_only(self, modules) -> None:
        """From now on store only ``modules``' agents' transitions (the SAC levels), and keep every
        episode ``add`` is given whole until ``take_added`` (for the learner of the others: the
        PPO residual of ``reskill_sac``, ``pipeline.rl.algorithms.sac.ReSkillSAC``)."""
        self._kept_modules = frozenset(modules)
        self._added = []

    @property
    def added(self) -> list:
        """The episodes (whole) added since the last ``take_added``."""
        return self._added

    def take_added(self) -> list:
        """The episodes (whole) added since the last call."""
        added, self._added = self._added, []
        return added

    def add(self, episodes) -> None:
        if self._kept_modules is None:
            return super().add(episodes)
        episodes = episodes if isinstance(episodes, list) else [episodes]
        self._added.extend(episodes)
        return super().add([only_modules(episode, self._kept_modules) for episode in episodes])

    def sample(self, num_items=None, *, modules_to_sample=None, **kwargs):
        modules = sorted(modules_to_sample or self._module_to_indices)
        return super().sample(num_items, modules_to_sample=modules, **kwargs)
