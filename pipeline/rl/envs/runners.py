"""RLlib's env runners with distinct sub-env seeds; the multi-agent one also with per-sample
bookkeeping. ``ReSkillEnvRunner`` runs the hierarchy, ``FlatEnvRunner`` the flat methods.

Seeds. RLlib seeds sub-env i of env runner w with ``seed + w + i``, so with several envs per
runner the trials of neighbouring seeds (seed 0's sub-env 1 is seed 1's sub-env 0) and
neighbouring runners replay the same episode streams. Here every sub-env's first reset takes a
seed drawn from ``SeedSequence([seed, w, evaluation])``: distinct across sub-envs, runners and
trial seeds, and still a pure function of the trial's seed.

Bookkeeping. Two things ``MultiAgentEnvRunner._sample`` (Ray 2.60) does per env step that the
single-agent runner does once per ``sample()``; together they cost the hierarchy a quarter of
its sampling time (cProfile, ``benchmarks/rl_throughput.py``):

- It numpy-izes the list of episodes finished so far at the end of *every* env step, so an
  iteration of n steps with episodes of length L pays O(n^2 / L) conversions and validations
  (~20 per step at our 2,000-step iterations). Here the loop runs with conversion off and every
  returned episode is converted once afterwards: the learner receives the same numpy episodes.
- It logs six step counters (env, per agent, per module, each per sample and lifetime) and a
  Prometheus counter per env step. Here the counts are added up during the sample and logged
  once at its end, with the same totals.

Both are overrides of private methods (``_try_env_reset``, ``_sample``, ``_log_env_steps``,
``_increase_sampled_metrics``): RLlib 2.60 has no hook for the sub-envs' seeds or the per-step
bookkeeping. ``tests/test_rl_hierarchy.py`` checks that a sample gives the same episodes and
metrics as RLlib's own bookkeeping, and ``tests/test_rl_methods.py`` the distinct start states.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner
from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
from ray.rllib.utils.metrics import (
    NUM_AGENT_STEPS_SAMPLED,
    NUM_AGENT_STEPS_SAMPLED_LIFETIME,
    NUM_ENV_STEPS_SAMPLED,
    NUM_ENV_STEPS_SAMPLED_LIFETIME,
    NUM_EPISODES,
    NUM_EPISODES_LIFETIME,
    NUM_MODULE_STEPS_SAMPLED,
    NUM_MODULE_STEPS_SAMPLED_LIFETIME,
)
from pipeline.rl.rllib_overrides import check_rllib

check_rllib()  # this module overrides private RLlib methods: fail on an unchecked Ray


def sub_env_seeds(runner) -> list[int]:
    """The first-reset seed of each of ``runner``'s sub-envs."""
    entropy = [runner.config.seed, runner.worker_index or 0, int(runner.config.in_evaluation)]
    return [int(s) for s in np.random.SeedSequence(entropy).generate_state(runner.num_envs)]


class ReSkillEnvRunner(MultiAgentEnvRunner):
    _sampling = False

    def _try_env_reset(self, *, seed=None, options=None):
        if seed is not None:  # RLlib's seed + worker index, on the initial reset only
            seed = sub_env_seeds(self)
        return super()._try_env_reset(seed=seed, options=options)

    def _sample(self, **kwargs):
        to_numpy, self.episodes_to_numpy = self.episodes_to_numpy, False
        self._counts = {"env": 0, "episodes": 0, "agents": Counter(), "modules": Counter()}
        self._prometheus_steps = 0
        self._sampling = True
        try:
            episodes = super()._sample(**kwargs)
        finally:
            self._sampling = False
            self.episodes_to_numpy = to_numpy
            self._log_counts()
        return [episode.to_numpy() for episode in episodes] if to_numpy else episodes

    def _increase_sampled_metrics(self, num_steps, next_obs, episode):
        self._counts["env"] += num_steps
        self._counts["episodes"] += int(episode.is_done)
        for agent_id in next_obs:
            self._counts["agents"][str(agent_id)] += 1
            self._counts["modules"][episode.module_for(agent_id)] += 1
        return num_steps

    def _log_env_steps(self, metric, num_steps):
        if self._sampling and metric is self._metrics_num_env_steps_sampled:
            self._prometheus_steps += num_steps
        else:
            super()._log_env_steps(metric, num_steps)

    def _log_counts(self) -> None:
        counts, log = self._counts, self.metrics.log_value
        if counts["env"]:
            log(NUM_ENV_STEPS_SAMPLED, counts["env"], reduce="sum")
            log(NUM_ENV_STEPS_SAMPLED_LIFETIME, counts["env"], reduce="lifetime_sum",
                with_throughput=True)
        if counts["episodes"]:
            log(NUM_EPISODES, counts["episodes"], reduce="sum")
            log(NUM_EPISODES_LIFETIME, counts["episodes"], reduce="lifetime_sum")
        for agent_id, n in counts["agents"].items():
            log((NUM_AGENT_STEPS_SAMPLED, agent_id), n, reduce="sum")
            log((NUM_AGENT_STEPS_SAMPLED_LIFETIME, agent_id), n, reduce="lifetime_sum")
        for module_id, n in counts["modules"].items():
            log((NUM_MODULE_STEPS_SAMPLED, module_id), n, reduce="sum")
            log((NUM_MODULE_STEPS_SAMPLED_LIFETIME, module_id), n, reduce="lifetime_sum")
        if self._prometheus_steps:
            super()._log_env_steps(self._metrics_num_env_steps_sampled, self._prometheus_steps)


class FlatEnvRunner(SingleAgentEnvRunner):
    """RLlib's single-agent env runner with the sub-env seeds of ``sub_env_seeds`` (the flat
    methods' trials of neighbouring seeds would otherwise share episode streams)."""

    def _try_env_reset(self, *, seed=None, options=None):
        if seed is not None:  # RLlib's seed + worker index, on the initial reset only
            seed = sub_env_seeds(self)
        return super()._try_env_reset(seed=seed, options=options)
