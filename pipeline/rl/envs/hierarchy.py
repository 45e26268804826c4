"""The ReSkill hierarchy as an RLlib ``MultiAgentEnv`` around any downstream task.

Two agents share one episode of the task (the frozen skill model lives inside the env):

- ``high`` observes the task state s every H steps and acts with g. With the skill prior,
  z = prior.inverse(g, s); without it (``reskill_no_prior``) z = g.
- ``residual`` observes (s_t, z, a'_t) at each of the next H steps, where a'_t = decoder(s_t, z)
  is the skill's proposal, and acts with da; the task executes clip(a'_t + w * da, -1, 1).

RLlib's multi-agent episodes only carry observations for the agent that acts next and add up
the rewards of an agent that is waiting, so the high level's reward is the sum of the H task
rewards for free; the residual is rewarded per step. At the end of an episode every agent that
acted gets its last observation (RLlib requires it).

With ``residual_noise_correlation`` rho (``rl.residual.noise_correlation``) the env also draws
the residual's exploration noise n ~ N(0, I) at each skill's start, evolves it within the skill
(n = rho n + sqrt(1 - rho^2) n'), and appends it to the residual's observation; the residual's
module acts with mean + std * n (``pipeline.rl.modules.ppo.HeldNoiseGaussian``). The draws come from
the env's own stream, seeded with the episode seed, so seeded episodes repeat.

Without a residual (``reskill_no_residual``) there is only ``high``, and one of its steps runs the
whole decoded skill (H task steps).

Every returned agent's info carries ``is_success`` (the task's own flag after this call). RLlib's
own step count also includes the high level's decision steps; the task inside is wrapped in
``pipeline.rl.envs.task_env.TaskStepCounter``, which counts real task steps as for flat methods.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from ray.rllib.env.multi_agent_env import MultiAgentEnv

from pipeline.rl.agents import HIGH, RESIDUAL  # noqa: F401  (the hierarchy's agent ids)
from pipeline.rl.envs.skill_policy import FrozenSkills
from pipeline.rl.envs.spec import HierarchyEnvSpec
from pipeline.rl.envs.task_env import make_task

PRIORS = ("flow", "gaussian")
NOISE_STREAM = 11
"""The residual noise's stream of an episode seed (SeedSequence entropy word)."""


class ReSkillEnv(MultiAgentEnv):
    """``env_config`` keys: ``task`` (env id), ``envs_params`` (dict or None), ``uses_prior``
    (z = f^-1(g, s); else z = g), ``prior`` (``flow``, the default: ReSkill's flow; ``gaussian``:
    SPiRL's Gaussian prior, z = mu(s) + sigma(s) g), ``uses_residual`` (a residual agent corrects
    every decoded action; else one high-level step runs the whole skill),
    ``skills`` (``FrozenSkills.to_config()``), ``high_action_limit``, ``normalize_observations``
    (the levels see the state normalised by the skill model's statistics), ``time_aware`` (they
    also see the share of the episode left), ``time_limit`` (``bootstrap``: the episode's end is
    a truncation; ``terminal``: a termination, nothing valued past it), ``seed``,
    ``residual_weight`` (the gate's value until the driver sends another),
    ``residual_noise_correlation`` (None: no noise in the residual's observation; rho: the
    env's noise, above), ``render_mode``."""

    def __init__(self, env_config: dict[str, Any]):
        super().__init__()
        spec = HierarchyEnvSpec.from_config(env_config)
        self.uses_prior = bool(spec.uses_prior)
        self.prior = spec.prior
        if self.prior not in PRIORS:
            raise ValueError(f"env_config prior = {self.prior!r}: expected one of {PRIORS}")
        self.uses_residual = bool(spec.uses_residual)
        self.task = make_task(env_config)
        self.skills = FrozenSkills.from_config(spec.skills)
        self.high_action_limit = float(spec.high_action_limit)
        self.normalize = bool(spec.normalize_observations)
        self.time_aware = bool(spec.time_aware)
        self.time_limit = int(self.task.spec.max_episode_steps)
        self.t = 0
        self._seed = spec.seed
        self.w = float(spec.residual_weight)
        self.noise_correlation = spec.residual_noise_correlation
        self._noise_rng = np.random.default_rng()  # replaced at every seeded reset
        self.noise = None

        obs_dim = int(self.task.observation_space.shape[0]) + int(self.time_aware)
        act_dim = int(self.task.action_space.shape[0])
        latent = self.skills.latent_dim
        limit = self.high_action_limit
        noise_dim = act_dim if self.noise_correlation is not None else 0
        self.agents = self.possible_agents = [HIGH] + ([RESIDUAL] if self.uses_residual else [])
        self.observation_spaces = {
            HIGH: gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32),
            RESIDUAL: gym.spaces.Box(-np.inf, np.inf, (obs_dim + latent + act_dim + noise_dim,),
                                     np.float32),
        }
        self.action_spaces = {
            HIGH: gym.spaces.Box(-limit, limit, (latent,), np.float32),
            RESIDUAL: gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32),
        }
        self.observation_spaces = {a: self.observation_spaces[a] for a in self.agents}
        self.action_spaces = {a: self.action_spaces[a] for a in self.agents}

    # -- the gate, set from the driver (pipeline.rl.envs.callbacks) --------------------------------

    def set_residual_weight(self, w: float) -> None:
        self.w = float(w)

    # -- episode ------------------------------------------------------------------------------

    def reset(self, *, seed=None, options=None):
        # Only the first episode falls back on env_config's seed: later ones continue the
        # task's random stream unless a seed is passed.
        seed, self._seed = (self._seed if seed is None else seed), None
        if seed is not None:
            self._noise_rng = np.random.default_rng([seed, NOISE_STREAM])
        self.state, _ = self.task.reset(seed=seed)
        self.state = self.state.astype(np.float32)
        self.t = 0
        self.z = None
        self.proposal = None
        self.skill_step = 0
        return {HIGH: self._high_obs()}, {HIGH: {"is_success": False}}

    def step(self, action_dict):
        if HIGH in action_dict:
            self._choose_skill(np.asarray(action_dict[HIGH], dtype=np.float32))
            if self.uses_residual:
                return self._ask_residual(success=False)
            return self._run_whole_skill()
        return self._apply_residual(np.asarray(action_dict[RESIDUAL], dtype=np.float32))

    def _choose_skill(self, g: np.ndarray) -> None:
        g = np.clip(g, -self.high_action_limit, self.high_action_limit)
        if not self.uses_prior:
            self.z = g
        elif self.prior == "gaussian":
            self.z = self.skills.gaussian_prior_inverse(g, self.state)
        else:
            self.z = self.skills.prior_inverse(g, self.state)
        self.skill_step = 0
        if self.noise_correlation is not None:
            self.noise = self._noise_rng.standard_normal(self.task.action_space.shape[0])

    def _evolve_noise(self) -> None:
        """The next step's residual noise within a skill: n = rho n + sqrt(1 - rho^2) n'."""
        rho = self.noise_correlation
        fresh = self._noise_rng.standard_normal(self.noise.shape)
        self.noise = rho * self.noise + np.sqrt(1.0 - rho * rho) * fresh

    def _task_step(self, action: np.ndarray) -> tuple[float, bool, bool]:
        self.state, reward, terminated, truncated, info = self.task.step(np.clip(action, -1.0, 1.0))
        self.state = self.state.astype(np.float32)
        self.skill_step += 1
        self.t += 1
        self._ended = (bool(terminated), bool(truncated))
        return float(reward), bool(terminated or truncated), bool(info["is_success"])

    def _policy_state(self) -> np.ndarray:
        """The task state as both levels see it (the skill model always gets the raw state):
        normalised, and with the share of the episode left appended when time-aware."""
        state = self.skills.normalise(self.state) if self.normalize else self.state
        if self.time_aware:
            state = np.append(state, np.float32(1.0 - self.t / self.time_limit))
        return state

    def _high_obs(self) -> np.ndarray:
        return self._policy_state().astype(np.float32)

    def _residual_obs(self) -> np.ndarray:
        self.proposal = self.skills.decode(self.state, self.z)
        parts = [self._policy_state(), self.z, self.proposal]
        if self.noise_correlation is not None:
            parts.append(self.noise)
        return np.concatenate(parts).astype(np.float32)

    def _ask_residual(self, success: bool, rewards=None):
        info = {"is_success": success}
        return ({RESIDUAL: self._residual_obs()}, rewards or {}, {"__all__": False},
                {"__all__": False}, {RESIDUAL: info})

    def _apply_residual(self, delta: np.ndarray):
        reward, done, success = self._task_step(self.proposal + self.w * delta)
        if self.noise_correlation is not None:
            self._evolve_noise()
        rewards = {HIGH: reward, RESIDUAL: reward}
        info = {"is_success": success}
        if done:
            obs = {HIGH: self._high_obs(), RESIDUAL: self._residual_obs()}
            return (obs, rewards, *self._episode_end(), {a: info for a in obs})
        if self.skill_step >= self.skills.horizon:
            return {HIGH: self._high_obs()}, rewards, {"__all__": False}, {"__all__": False}, {HIGH: info}
        return self._ask_residual(success=success, rewards=rewards)

    def _run_whole_skill(self):
        total, done, success = 0.0, False, False
        while not done and self.skill_step < self.skills.horizon:
            reward, done, success = self._task_step(self.skills.decode(self.state, self.z))
            total += reward
        info = {HIGH: {"is_success": success}}
        ended = self._episode_end() if done else ({"__all__": False}, {"__all__": False})
        return ({HIGH: self._high_obs()}, {HIGH: total}, *ended, info)

    def _episode_end(self) -> tuple[dict, dict]:
        """(terminateds, truncateds) at the episode's end: the task's own last flags (its time
        limit truncates, or with ``time_limit: terminal`` ends it: ``make_task``)."""
        terminated, truncated = self._ended
        return {"__all__": terminated}, {"__all__": truncated}

    def render(self):
        return self.task.render()

    def close(self):
        self.task.close()


def rllib_batch_size(task_steps: int, horizon: int, uses_residual: bool) -> int:
    """RLlib env steps that hold ``task_steps`` task steps.

    With a residual, every task step is a multi-agent step and each skill adds one high-level
    decision step; without one, a multi-agent step is a whole skill of ``horizon`` task steps.
    """
    decisions = math.ceil(task_steps / horizon)
    return task_steps + decisions if uses_residual else decisions
