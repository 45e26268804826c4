"""RLlib's multi-agent env runner, with each finished episode converted to numpy once.

``MultiAgentEnvRunner._sample`` (Ray 2.60) numpy-izes the list of episodes finished so far at
the end of *every* env step, inside its sampling loop, so an iteration of n steps with episodes
of length L pays O(n^2 / L) episode conversions and validations; the single-agent runner converts
each episode once, when it ends. At our 2,000-step iterations that was ~20 conversions per step
and a fifth of the hierarchy's sampling time (cProfile, ``benchmarks/rl_throughput.py``). Here the
loop runs with conversion off and every returned episode is converted once afterwards: the
learner receives the same numpy episodes.
"""

from __future__ import annotations

from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner


class ReSkillEnvRunner(MultiAgentEnvRunner):
    def _sample(self, **kwargs):
        to_numpy, self.episodes_to_numpy = self.episodes_to_numpy, False
        try:
            episodes = super()._sample(**kwargs)
        finally:
            self.episodes_to_numpy = to_numpy
        return [episode.to_numpy() for episode in episodes] if to_numpy else episodes
