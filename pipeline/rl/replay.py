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
sample metrics (``tests/test_rl_methods.py`` compares them with RLlib's). Any other request goes
to RLlib's own code.
"""

from __future__ import annotations

import numpy as np
from ray.rllib.env.single_agent_episode import SingleAgentEpisode
from ray.rllib.env.utils.infinite_lookback_buffer import InfiniteLookbackBuffer
from ray.rllib.utils.replay_buffers.episode_replay_buffer import EpisodeReplayBuffer

from pipeline.rl.rllib_overrides import check_rllib

check_rllib()  # this module overrides a private RLlib method: fail on an unchecked Ray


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
        sampled, steps, episode_indices = [], set(), set()
        for _ in range(batch_size_B):
            # RLlib's draw, one per transition
            index_tuple = self._indices[self.rng.integers(len(self._indices))]
            episode_idx, ts = index_tuple[0] - self._num_episodes_evicted, index_tuple[1]
            episode = self.episodes[episode_idx]
            at_end = ts + 1 == len(episode)  # the slice keeps the episode's done flags
            one_step = SingleAgentEpisode(
                id_=episode.id_, agent_id=episode.agent_id, module_id=episode.module_id,
                observation_space=episode.observation_space, action_space=episode.action_space,
                observations=[episode.get_observations(ts), episode.get_observations(ts + 1)],
                actions=[episode.get_actions(ts)],
                # a one-step discounted sum is the reward itself (RLlib: scipy's lfilter)
                rewards=[np.float64(episode.get_rewards(ts))],
                infos=[episode.get_infos(ts), episode.get_infos(ts + 1)],
                terminated=at_end and episode.is_terminated,
                truncated=at_end and episode.is_truncated,
                extra_model_outputs={}, t_started=ts, len_lookback_buffer=0)
            one_step.extra_model_outputs["n_step"] = InfiniteLookbackBuffer(
                np.full((1 + lookback,), 1), lookback=lookback)
            one_step.extra_model_outputs["weights"] = InfiniteLookbackBuffer(
                np.ones((1 + lookback,)), lookback=lookback)
            sampled.append(one_step)
            steps.add((episode.id_, ts))
            episode_indices.add(episode_idx)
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
