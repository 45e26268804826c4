"""HAC's replay (method ``hac``): whole episodes of ``pipeline.rl.algorithms.hac.HACEnv`` in, relabelled
transitions out, per level, as the columns of RLlib's SAC train batch.

RLlib's SAC training step adds each sampled episode to its replay buffer and trains on the
buffer's samples; ``HindsightReplayBuffer`` is that buffer (installed by
``pipeline.rl.algorithms.hac.HAC``). It stores no episodes: ``add`` turns each into transitions (Levy et
al. 2019, section 4):

- the high level, per attempt k (s_k, its subgoal, the task reward summed over the attempt,
  s_{k+1}):
  - the *hindsight action* transition, whose action is the subgoal the low level reached
    (``SubgoalSpace.to_action`` of the achieved gripper and object positions), not the one
    proposed;
  - in a subgoal test whose subgoal was missed, the *penalty* transition: the proposed
    subgoal, reward ``-test_penalty``, terminal;
  - ``her_goals`` *hindsight goal* copies of the hindsight action transition with the task
    goal replaced by where the object was at the end of this or a later attempt (the last
    one always among them), each rewarded by that goal's own sparse reward (the object's xy
    within ``distance_threshold`` of it, the tasks' ``compute_reward``) summed over the attempt;
- the low level, per task step (its observation against its subgoal, the action, -1 or 0 when
  the subgoal is reached, terminal then):
  - the transition itself, and ``her_goals`` copies with the subgoal replaced by what was
    achieved after this or a later step of the same attempt (its last one always among them).

``sample`` draws each level's batch uniformly from its ring of transitions with the buffer's
seeded generator and hands the learner the columns RLlib's SAC connector would build
(``pipeline.rl.replay.episodes.one_step_train_batch``).
"""

from __future__ import annotations

from collections import Counter

import numpy as np
from ray.rllib.core.columns import Columns
from ray.rllib.utils.replay_buffers.multi_agent_episode_buffer import (
    MultiAgentEpisodeReplayBuffer,
)

from pipeline.envs.base import relabelling_reward
from pipeline.rl.agents import HIGH, LOW
from pipeline.rl.envs.hac_env import SubgoalSpace
from pipeline.rl.replay.episodes import OneStepEpisodes

COLUMNS = (Columns.OBS, Columns.NEXT_OBS, Columns.ACTIONS, Columns.REWARDS, Columns.TERMINATEDS)


class TransitionRing:
    """A fixed-capacity FIFO of transitions, one numpy array per column (allocated at the first
    ``extend``, when the widths are known)."""

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self.size = 0
        self._next = 0
        self._arrays: dict[str, np.ndarray] | None = None

    def extend(self, batch: dict[str, np.ndarray]) -> None:
        count = len(batch[Columns.REWARDS])
        if count == 0:
            return
        if self._arrays is None:
            self._arrays = {c: np.zeros((self.capacity,) + np.shape(batch[c])[1:],
                                        dtype=np.asarray(batch[c]).dtype) for c in COLUMNS}
        rows = (self._next + np.arange(count)) % self.capacity
        for column in COLUMNS:
            self._arrays[column][rows] = batch[column]
        self._next = int((self._next + count) % self.capacity)
        self.size = min(self.capacity, self.size + count)

    def sample(self, count: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """``count`` transitions drawn uniformly (with replacement), as RLlib's SAC train batch
        columns before its tensor conversion (rewards and weights float64, as its episodes)."""
        if self.size == 0:
            raise RuntimeError("HAC's replay holds no transition of a level yet: raise "
                               "rl.hac.learning_starts above one episode's task steps")
        rows = rng.integers(self.size, size=count)
        columns = {c: self._arrays[c][rows] for c in COLUMNS}
        columns[Columns.REWARDS] = columns[Columns.REWARDS].astype(np.float64)
        columns[Columns.TRUNCATEDS] = np.zeros(count, dtype=bool)
        columns["n_step"] = np.full((count,), 1)
        columns["weights"] = np.ones((count,))
        return columns


class HindsightReplayBuffer(MultiAgentEpisodeReplayBuffer):
    """RLlib's multi-agent episode buffer in name (SAC's config accepts only its own buffers;
    ``pipeline.rl.algorithms.hac.HAC`` puts this class in place), HAC's relabelled transitions inside."""

    def configure(self, *, space: dict, her_goals: int, test_penalty: float, goal: list[int],
                  goal_mean: list[float], goal_std: list[float], distance_threshold: float,
                  capacity: int) -> None:
        """``space``: the env's ``SubgoalSpace.to_config()``; ``goal``: [start, stop] of the task
        goal in the high level's (normalised) observation, ``goal_mean`` / ``goal_std`` its
        normalisation (0 and 1 without); ``capacity``: transitions kept per level."""
        self.space = SubgoalSpace.from_config(space)
        self.her_goals = int(her_goals)
        self.test_penalty = float(test_penalty)
        self.goal = slice(*goal)
        self.goal_mean = np.asarray(goal_mean, np.float32)
        self.goal_std = np.asarray(goal_std, np.float32)
        self.distance_threshold = float(distance_threshold)
        self.rings = {HIGH: TransitionRing(capacity), LOW: TransitionRing(capacity)}
        self.added_counts = Counter()
        """Transitions added so far, by kind (``high``, ``high_penalty``, ``high_her``, ``low``,
        ``low_her``)."""

    # -- episodes in ------------------------------------------------------------------------

    def add(self, episodes) -> None:
        for episode in episodes if isinstance(episodes, list) else [episodes]:
            agents = episode.agent_episodes
            if HIGH in agents and len(agents[HIGH]) > 0:
                self.rings[HIGH].extend(self.high_transitions(agents[HIGH]))
            if LOW in agents and len(agents[LOW]) > 0:
                self.rings[LOW].extend(self.low_transitions(agents[LOW]))

    def high_transitions(self, episode) -> dict[str, np.ndarray]:
        obs = np.asarray(episode.get_observations(), dtype=np.float32)
        actions = np.asarray(episode.get_actions(), dtype=np.float32)
        rewards = np.asarray(episode.get_rewards(), dtype=np.float64)
        infos = episode.get_infos()
        attempts = len(actions)
        terminal = np.zeros(attempts, dtype=bool)
        terminal[-1] = bool(episode.is_terminated)
        reached = np.stack([infos[k + 1]["achieved"] for k in range(attempts)])
        hindsight = self.space.to_action(reached)
        kinds = [_transitions(obs[:-1], obs[1:], hindsight, rewards, terminal)]
        self.added_counts["high"] += attempts

        missed = np.array([infos[k + 1]["tested"] and infos[k + 1]["missed"]
                           for k in range(attempts)], dtype=bool)
        if missed.any():
            kinds.append(_transitions(obs[:-1][missed], obs[1:][missed], actions[missed],
                                      np.full(int(missed.sum()), -self.test_penalty),
                                      np.ones(int(missed.sum()), dtype=bool)))
            self.added_counts["high_penalty"] += int(missed.sum())

        # hindsight goals: where the object ended an attempt, this one or a later one
        ends = reached[:, 3:]
        for k in range(attempts):
            path = np.asarray(infos[k + 1]["object_path"], dtype=np.float32)
            for j in self._future(k, attempts):
                goal = ends[j]
                reward = float(relabelling_reward(path, goal, self.distance_threshold).sum())
                kinds.append(_transitions(self._with_goal(obs[k], goal)[None],
                                          self._with_goal(obs[k + 1], goal)[None],
                                          hindsight[k][None], np.array([reward]),
                                          terminal[k][None]))
                self.added_counts["high_her"] += 1
        return _concatenate(kinds)

    def low_transitions(self, episode) -> dict[str, np.ndarray]:
        obs = np.asarray(episode.get_observations(), dtype=np.float32)
        actions = np.asarray(episode.get_actions(), dtype=np.float32)
        infos = episode.get_infos()
        steps = len(actions)
        state_dim = obs.shape[1] - 6 - 1
        states = obs[:, :state_dim]
        achieved = np.stack([info["achieved"] for info in infos])  # after each step: [t + 1]
        subgoals = np.stack([infos[t]["subgoal"] for t in range(steps)])
        episode_end = np.zeros(steps, dtype=bool)
        episode_end[-1] = bool(episode.is_terminated)

        def relabelled(goals: np.ndarray, rows: np.ndarray) -> dict[str, np.ndarray]:
            done = self.space.reached(achieved[rows + 1], goals)
            return _transitions(
                self.space.low_observation(states[rows], achieved[rows], goals, 0.0),
                self.space.low_observation(states[rows + 1], achieved[rows + 1], goals, 0.0),
                actions[rows], np.where(done, 0.0, -1.0), done | episode_end[rows])

        all_rows = np.arange(steps)
        kinds = [relabelled(subgoals, all_rows)]
        self.added_counts["low"] += steps
        # each step's attempt ends at the last step with the same attempt number
        attempt = np.array([infos[t]["attempt"] for t in range(steps)])
        last_of = np.searchsorted(attempt, attempt, side="right") - 1
        her_rows, her_goals = [], []
        for t in range(steps):
            for future in self._future(t, last_of[t] + 1):
                her_rows.append(t)
                her_goals.append(achieved[future + 1])
        if her_rows:
            kinds.append(relabelled(np.stack(her_goals), np.asarray(her_rows)))
            self.added_counts["low_her"] += len(her_rows)
        return _concatenate(kinds)

    def _future(self, k: int, end: int) -> list[int]:
        """``her_goals`` indices in [k, end): the last always, the others drawn at random."""
        if self.her_goals == 0:
            return []
        chosen = [end - 1]
        if self.her_goals > 1:
            chosen += [int(i) for i in self.rng.integers(k, end, size=self.her_goals - 1)]
        return chosen

    def _with_goal(self, observation: np.ndarray, goal: np.ndarray) -> np.ndarray:
        relabelled = observation.copy()
        relabelled[self.goal] = (goal - self.goal_mean) / self.goal_std
        return relabelled

    # -- batches out --------------------------------------------------------------------------

    def sample(self, num_items=None, *, modules_to_sample=None, **kwargs):
        count = int(num_items if num_items is not None else self.batch_size_B)
        modules = sorted(modules_to_sample or self.rings)
        columns = {module: self.rings[module].sample(count, self.rng) for module in modules}
        sampled = OneStepEpisodes([None] * (count * len(modules)))  # one_step_train_batch counts them
        sampled.columns = columns
        self.sampled_timesteps += count * len(modules)
        return sampled

    def get_num_timesteps(self) -> int:
        return sum(ring.size for ring in self.rings.values())

    def __len__(self) -> int:
        return self.get_num_timesteps()


def _transitions(obs, next_obs, actions, rewards, terminateds) -> dict[str, np.ndarray]:
    return {Columns.OBS: np.asarray(obs, np.float32), Columns.NEXT_OBS: np.asarray(next_obs, np.float32),
            Columns.ACTIONS: np.asarray(actions, np.float32),
            Columns.REWARDS: np.asarray(rewards, np.float64),
            Columns.TERMINATEDS: np.asarray(terminateds, bool)}


def _concatenate(kinds: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {column: np.concatenate([kind[column] for kind in kinds]) for column in COLUMNS}
