"""The downstream task as every method's env sees it: task steps counted, inputs normalised.

``TaskStepCounter`` is the one place where task (physics) env steps are counted, for flat and
hierarchical methods alike: ``ReSkillEnv`` wraps its task in it, and a flat method's env is
``flat_task_env`` (the same wrapper around the task, and the same observation normalisation as
the hierarchy's levels). RLlib's own step count differs per method (the hierarchy's high-level
decisions are env steps too), so the budgets and curves use these counts
(``pipeline.rl.envs.callbacks``).
"""

from __future__ import annotations

from typing import Any, Iterator

import gymnasium as gym
import numpy as np

from pipeline.envs.params import EnvsParams
from pipeline.rl.envs.skill_policy import FrozenSkills
from pipeline.rl.envs.spec import TaskEnvSpec
from pipeline.rl.learners.faults import check_action


class TaskStepCounter(gym.Wrapper):
    """Counts the task steps taken; ``take_task_steps`` hands over the count since its last call.
    ``observation`` and ``previous_observation`` are the task's raw observations after and before
    its latest step (``None`` before the first): what ``pipeline.exploration.tables`` reads, whatever
    wrappers or hierarchy sit above."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._untaken = 0
        self._steps = 0
        self.observation = self.previous_observation = None

    def reset(self, **kwargs):
        self.observation, info = self.env.reset(**kwargs)
        self.previous_observation = None
        return self.observation, info

    def step(self, action):
        self._untaken += 1
        self._steps += 1
        check_action(action, self._steps)  # a nan reaching MuJoCo would poison every state after
        self.previous_observation = self.observation
        self.observation, *rest = self.env.step(action)
        return (self.observation, *rest)

    def take_task_steps(self) -> int:
        steps, self._untaken = self._untaken, 0
        return steps


class NormalizedObservation(gym.ObservationWrapper):
    """(obs - mean) / std with fixed statistics (the skill model's, of the collection data)."""

    def __init__(self, env: gym.Env, mean: np.ndarray, std: np.ndarray):
        super().__init__(env)
        self.mean = np.asarray(mean, dtype=np.float32)
        self.std = np.asarray(std, dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, env.observation_space.shape,
                                                np.float32)

    def observation(self, observation):
        return ((np.asarray(observation, dtype=np.float32) - self.mean) / self.std).astype(np.float32)


def make_task(env_config: dict[str, Any]) -> TaskStepCounter:
    """The bare task of ``env_config`` (``task``, ``envs_params``, ``render_mode``,
    ``time_limit``), counted."""
    import pipeline.envs  # registers the task ids in this (worker) process

    spec = TaskEnvSpec.from_config(env_config)
    envs_params = spec.envs_params
    if envs_params is not None:  # travels as a plain dict; validated again here
        envs_params = EnvsParams.model_validate(envs_params)
    render = {"render_mode": spec.render_mode} if spec.render_mode else {}
    task = pipeline.envs.make_env(spec.task, envs_params, **render)
    if spec.time_limit == "terminal":
        task = TimeLimitTerminal(task)
    return TaskStepCounter(task)


class TimeLeft(gym.ObservationWrapper):
    """Appends the share of the episode left, 1 - t / T (``rl.time_aware``), as ``ReSkillEnv``."""

    def __init__(self, env: gym.Env, time_limit: int):
        super().__init__(env)
        self.time_limit = int(time_limit)
        self.t = 0
        low, high = env.observation_space.low, env.observation_space.high
        self.observation_space = gym.spaces.Box(np.append(low, -np.inf).astype(np.float32),
                                                np.append(high, np.inf).astype(np.float32),
                                                dtype=np.float32)

    def reset(self, **kwargs):
        self.t = 0
        return super().reset(**kwargs)

    def step(self, action):
        self.t += 1
        return super().step(action)

    def observation(self, observation):
        return np.append(observation, np.float32(1.0 - self.t / self.time_limit)).astype(np.float32)


class TimeLimitTerminal(gym.Wrapper):
    """``rl.time_limit: terminal``: the task's time limit ends the task (``terminated``) instead
    of truncating it, so no learner bootstraps a value past it (Pardo et al. 2018)."""

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        return observation, reward, terminated or truncated, False, info


def flat_env_config(trial) -> dict[str, Any]:
    """The ``FlatTaskEnv`` config of one ``trial`` (``pipeline.rl.trial.Trial``) of a flat
    method: the input normalisation uses the statistics of the task's skill model (its
    collection data)."""
    return task_env_spec(trial).to_config()


def task_env_spec(trial) -> TaskEnvSpec:
    """The task part of every method's env spec in ``trial``."""
    rl = trial.rl
    return TaskEnvSpec(task=trial.env_id, envs_params=trial.params.envs.model_dump(),
                       normalize_observations=rl.normalize_observations,
                       obs_mean=trial.skills.obs_mean, obs_std=trial.skills.obs_std,
                       time_aware=rl.time_aware, time_limit=rl.time_limit, seed=trial.seed)


class BehaviourPriorActions(gym.Wrapper):
    """PaRRot's action space (Singh et al. 2021): the agent acts with u in the base space of the
    skill model's single-step action prior, clipped to +-``limit``, and the task executes
    a = clip(f^-1(u, s), -1, 1) for the current (raw) state s."""

    def __init__(self, env: gym.Env, skills_blob: dict, limit: float):
        super().__init__(env)
        self.skills = FrozenSkills.from_config(skills_blob)
        self.limit = float(limit)
        self.action_space = gym.spaces.Box(-self.limit, self.limit, env.action_space.shape,
                                           np.float32)
        self._state: np.ndarray | None = None

    def reset(self, **kwargs):
        self._state, info = self.env.reset(**kwargs)
        return self._state, info

    def step(self, action):
        u = np.clip(np.asarray(action, dtype=np.float32), -self.limit, self.limit)
        a = np.clip(self.skills.action_prior_inverse(u, self._state), -1.0, 1.0)
        self._state, reward, terminated, truncated, info = self.env.step(a)
        return self._state, reward, terminated, truncated, info


class FlatTaskEnv(gym.Wrapper):
    """A flat method's env: the counted task, normalised when ``normalize_observations`` (with
    ``obs_mean`` / ``obs_std``, the task's skill model statistics, as the hierarchy's levels
    see it) and time-aware when ``time_aware``; with ``action_prior`` (``skills``: the skill
    model's file dict, ``limit``) the agent acts in its action prior's base space
    (``BehaviourPriorActions``).

    ``env_config`` keys: those of ``make_task`` and ``flat_env_config``; ``seed`` is the first
    reset's seed when none is given. Extra keys (``residual_weight``) are ignored.
    """

    def __init__(self, env_config: dict[str, Any]):
        spec = TaskEnvSpec.from_config(env_config)
        env: gym.Env = make_task(env_config)
        prior = spec.action_prior
        if prior is not None:  # inside the normalisation: the prior is conditioned on raw states
            env = BehaviourPriorActions(env, prior["skills"], prior["limit"])
        if spec.normalize_observations:
            env = NormalizedObservation(env, spec.obs_mean, spec.obs_std)
        if spec.time_aware:
            env = TimeLeft(env, env.spec.max_episode_steps if env.spec else
                           env.unwrapped.spec.max_episode_steps)
        super().__init__(env)
        self._seed = spec.seed

    def reset(self, *, seed=None, options=None):
        seed, self._seed = (self._seed if seed is None else seed), None
        return self.env.reset(seed=seed, options=options)


def task_step_counters(env: Any) -> Iterator[TaskStepCounter]:
    """Every ``TaskStepCounter`` inside ``env``: a vector env's sub-envs, a wrapper chain, or a
    ``ReSkillEnv`` (its ``task``)."""
    if env is None:
        return
    if isinstance(env, TaskStepCounter):
        yield env
        return
    subs = getattr(env, "envs", None)
    if subs:
        for sub in subs:
            yield from task_step_counters(sub)
        return
    for attribute in ("task", "env"):
        inner = getattr(env, attribute, None)
        if inner is not None and inner is not env:
            yield from task_step_counters(inner)
            return
