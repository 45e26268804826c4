"""HAC's env (method ``hac``): the subgoal space and the two-level ``MultiAgentEnv`` on any
downstream task. The algorithm and the low level's module are in ``pipeline.rl.algorithms.hac``, the
relabelling replay buffer in ``pipeline.rl.replay.hindsight``.

As ``pipeline.rl.envs.hierarchy.ReSkillEnv``, exactly one agent acts next: ``high`` observes the task
state every attempt and acts with u in [-1, 1]^6 (the subgoal centre + half_range * u); ``low``
observes (state, (subgoal - achieved) / half_range, test flag) and acts with the task's action.
The low level is rewarded -1 per step until it reaches its subgoal (0, HAC's), the high level
with the task's own sparse reward summed over the attempt, as every other method.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from ray.rllib.env.multi_agent_env import MultiAgentEnv

import pipeline.envs
from pipeline.rl.agents import HIGH, LOW
from pipeline.rl.envs.spec import HACEnvSpec
from pipeline.rl.envs.task_env import make_task

TEST_STREAM = 11  # the subgoal tests' random stream of an episode seed (SeedSequence word)


@dataclass(frozen=True)
class SubgoalSpace:
    """Where the gripper and the task object should be, concatenated (6-D, metres): the high
    level's u in [-1, 1]^6 is the subgoal ``centre + half_range * u``; a subgoal is reached when
    the gripper and the object are each within ``threshold`` of their parts of it."""

    centre: np.ndarray
    half_range: np.ndarray
    threshold: float
    grip: slice
    """The gripper's position in the raw observation."""
    obj: slice
    """The task object's position in the raw observation."""

    def achieved(self, raw_obs: np.ndarray) -> np.ndarray:
        raw_obs = np.asarray(raw_obs)
        return np.concatenate([raw_obs[..., self.grip], raw_obs[..., self.obj]], axis=-1)

    def from_action(self, u: np.ndarray) -> np.ndarray:
        return (self.centre + self.half_range * np.clip(u, -1.0, 1.0)).astype(np.float32)

    def to_action(self, subgoal: np.ndarray) -> np.ndarray:
        """The action that proposes ``subgoal`` (clipped into the box): hindsight actions."""
        return np.clip((subgoal - self.centre) / self.half_range, -1.0, 1.0).astype(np.float32)

    def reached(self, achieved: np.ndarray, subgoal: np.ndarray) -> np.ndarray:
        gap = np.asarray(achieved) - np.asarray(subgoal)
        return ((np.linalg.norm(gap[..., :3], axis=-1) < self.threshold)
                & (np.linalg.norm(gap[..., 3:], axis=-1) < self.threshold))

    def low_observation(self, state: np.ndarray, achieved: np.ndarray, subgoal: np.ndarray,
                        test: np.ndarray | float) -> np.ndarray:
        """The low level's input: the policy state, the subgoal relative to what is achieved
        (scaled by the box), and the test flag (1 in a subgoal test)."""
        state = np.asarray(state, dtype=np.float32)
        relative = (np.asarray(subgoal) - np.asarray(achieved)) / self.half_range
        flag = np.broadcast_to(np.asarray(test, dtype=np.float32), state.shape[:-1] + (1,))
        return np.concatenate([state, relative.astype(np.float32), flag], axis=-1)

    def to_config(self) -> dict[str, Any]:
        return {"centre": self.centre.tolist(), "half_range": self.half_range.tolist(),
                "threshold": self.threshold, "grip": [self.grip.start, self.grip.stop],
                "obj": [self.obj.start, self.obj.stop]}

    @classmethod
    def from_config(cls, c: dict[str, Any]) -> "SubgoalSpace":
        return cls(np.asarray(c["centre"], np.float32), np.asarray(c["half_range"], np.float32),
                   float(c["threshold"]), slice(*c["grip"]), slice(*c["obj"]))


def subgoal_space(task: gym.Env, env_id: str, half_range, threshold: float) -> SubgoalSpace:
    """The subgoal box of ``task``: centred on the gripper's start position (the middle of the
    table's work area), ``half_range`` (x, y, z, m) for the gripper and the object alike."""

    layout = pipeline.envs.layout(env_id)
    start = np.asarray(task.unwrapped.initial_gripper_xpos, dtype=np.float32)
    half = np.asarray(half_range, dtype=np.float32)
    return SubgoalSpace(np.concatenate([start, start]), np.concatenate([half, half]),
                        float(threshold), layout["grip_pos"], layout["object_pos"])


class HACEnv(MultiAgentEnv):
    """``env_config`` keys: those of ``pipeline.rl.envs.task_env.make_task``; ``normalize_observations``
    with ``obs_mean`` / ``obs_std`` (the task's skill model statistics, as for the flat methods);
    ``time_aware``; ``horizon`` (H, the low level's steps per attempt at most);
    ``subgoal_range`` (x, y, z half-range of the subgoal box, m); ``subgoal_threshold`` (m);
    ``subgoal_test_rate``; ``seed``.

    Infos: every agent's carries ``is_success``; the low level's ``achieved`` and ``subgoal``
    (6-D) and ``attempt`` (its number in the episode), the high level's ``achieved``, ``object_path`` (the object's position after each
    task step of the attempt that just ended), ``tested`` and ``missed`` (that attempt was a
    subgoal test, and its subgoal was not reached): what the relabelling reads."""

    def __init__(self, env_config: dict[str, Any]):
        super().__init__()
        spec = HACEnvSpec.from_config(env_config)
        self.task = make_task(env_config)
        self.space = subgoal_space(self.task, spec.task, spec.subgoal_range, spec.subgoal_threshold)
        self.horizon = int(spec.horizon)
        self.test_rate = float(spec.subgoal_test_rate)
        self.normalize = bool(spec.normalize_observations)
        if self.normalize:
            self.mean = np.asarray(spec.obs_mean, np.float32)
            self.std = np.asarray(spec.obs_std, np.float32)
        self.time_aware = bool(spec.time_aware)
        self.time_limit = int(self.task.spec.max_episode_steps)
        self._seed = spec.seed
        self._rng = np.random.default_rng([int(self._seed or 0), TEST_STREAM])

        state_dim = int(self.task.observation_space.shape[0]) + int(self.time_aware)
        act_dim = int(self.task.action_space.shape[0])
        self.agents = self.possible_agents = [HIGH, LOW]
        self.observation_spaces = {
            HIGH: gym.spaces.Box(-np.inf, np.inf, (state_dim,), np.float32),
            LOW: gym.spaces.Box(-np.inf, np.inf, (state_dim + 6 + 1,), np.float32),
        }
        self.action_spaces = {
            HIGH: gym.spaces.Box(-1.0, 1.0, (6,), np.float32),
            LOW: gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32),
        }

    def reset(self, *, seed=None, options=None):
        seed, self._seed = (self._seed if seed is None else seed), None
        if seed is not None:  # the tests' draws follow the episode seeds
            self._rng = np.random.default_rng([int(seed), TEST_STREAM])
        raw, _ = self.task.reset(seed=seed)
        self.raw = np.asarray(raw, dtype=np.float32)
        self.t = 0
        self.subgoal = None
        self.testing = False
        self.attempt = -1
        info = {"is_success": False, "achieved": self.space.achieved(self.raw),
                "object_path": np.zeros((0, 3), np.float32), "tested": False, "missed": False}
        return {HIGH: self._state()}, {HIGH: info}

    def step(self, action_dict):
        if HIGH in action_dict:
            return self._propose(np.asarray(action_dict[HIGH], dtype=np.float32))
        return self._act(np.asarray(action_dict[LOW], dtype=np.float32))

    def _state(self) -> np.ndarray:
        state = (self.raw - self.mean) / self.std if self.normalize else self.raw
        if self.time_aware:
            state = np.append(state, np.float32(1.0 - self.t / self.time_limit))
        return state.astype(np.float32)

    def _low_obs(self) -> np.ndarray:
        return self.space.low_observation(self._state(), self.space.achieved(self.raw),
                                          self.subgoal, float(self.testing))

    def _low_info(self, success: bool) -> dict:
        return {"is_success": success, "achieved": self.space.achieved(self.raw),
                "subgoal": self.subgoal, "attempt": self.attempt}

    def _propose(self, u: np.ndarray):
        self.subgoal = self.space.from_action(u)
        self.attempt += 1
        self.testing = bool(self._rng.random() < self.test_rate)
        self.attempt_steps = 0
        self.object_path = []
        self.reached = False
        return ({LOW: self._low_obs()}, {}, {"__all__": False}, {"__all__": False},
                {LOW: self._low_info(False)})

    def _act(self, action: np.ndarray):
        raw, reward, terminated, truncated, info = self.task.step(np.clip(action, -1.0, 1.0))
        self.raw = np.asarray(raw, dtype=np.float32)
        self.t += 1
        self.attempt_steps += 1
        achieved = self.space.achieved(self.raw)
        self.object_path.append(achieved[3:])
        self.reached = bool(self.space.reached(achieved, self.subgoal))
        success, done = bool(info["is_success"]), bool(terminated or truncated)
        rewards = {HIGH: float(reward), LOW: 0.0 if self.reached else -1.0}
        if not done and not self.reached and self.attempt_steps < self.horizon:
            return ({LOW: self._low_obs()}, rewards, {"__all__": False}, {"__all__": False},
                    {LOW: self._low_info(success)})
        high_info = {"is_success": success, "achieved": achieved,
                     "object_path": np.asarray(self.object_path, np.float32),
                     "tested": self.testing, "missed": self.testing and not self.reached}
        if not done:
            return ({HIGH: self._state()}, rewards, {"__all__": False}, {"__all__": False},
                    {HIGH: high_info})
        obs = {HIGH: self._state(), LOW: self._low_obs()}
        infos = {HIGH: high_info, LOW: self._low_info(success)}
        return obs, rewards, {"__all__": bool(terminated)}, {"__all__": bool(truncated)}, infos

    def render(self):
        return self.task.render()

    def close(self):
        self.task.close()
