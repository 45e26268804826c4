"""The flat SAC methods' replay buffer samples exactly what RLlib's samples, faster."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from ray.rllib.env.single_agent_episode import SingleAgentEpisode
from ray.rllib.utils.replay_buffers.episode_replay_buffer import EpisodeReplayBuffer

from pipeline.rl.replay import FastEpisodeReplayBuffer


def episodes(count: int = 12, length: int = 9) -> list[SingleAgentEpisode]:
    rng = np.random.default_rng(0)
    spaces = {"observation_space": gym.spaces.Box(-np.inf, np.inf, (5,), np.float32),
              "action_space": gym.spaces.Box(-1.0, 1.0, (2,), np.float32)}
    made = []
    for e in range(count):
        episode = SingleAgentEpisode(**spaces)
        episode.add_env_reset(observation=rng.standard_normal(5).astype(np.float32),
                              infos={"t": 0})
        for t in range(length + e % 4):  # lengths differ: steps near the end are drawn too
            last = t == length + e % 4 - 1
            episode.add_env_step(observation=rng.standard_normal(5).astype(np.float32),
                                 action=rng.uniform(-1, 1, 2).astype(np.float32),
                                 reward=float(rng.standard_normal()), infos={"t": t + 1},
                                 terminated=last and e % 2 == 0, truncated=last and e % 2 == 1,
                                 extra_model_outputs={"action_logp": np.float32(-t)})
        made.append(episode.to_numpy())
    return made


def buffer(cls, stored):
    made = cls(capacity=10_000)
    made.add([episode for episode in stored])
    made.rng = np.random.default_rng(3)
    return made


def test_the_fast_buffer_samples_rllibs_transitions_and_metrics():
    stored = episodes()
    theirs, ours = buffer(EpisodeReplayBuffer, stored), buffer(FastEpisodeReplayBuffer, stored)
    done = []
    for _ in range(3):  # consecutive batches: the generator advances the same way
        request = {"num_items": 80, "n_step": 1, "gamma": 0.9, "sample_episodes": True}
        expected, got = theirs.sample(**request), ours.sample(**request)
        assert len(got) == len(expected) == 80
        for a, b in zip(expected, got):
            assert (a.id_, a.t_started, len(a)) == (b.id_, b.t_started, len(b))
            for name in ("get_observations", "get_actions", "get_rewards", "get_infos"):
                left, right = getattr(a, name)(), getattr(b, name)()
                if name == "get_infos":
                    assert left == right
                else:
                    np.testing.assert_array_equal(np.asarray(left), np.asarray(right))
            assert (a.is_terminated, a.is_truncated) == (b.is_terminated, b.is_truncated)
            assert set(a.extra_model_outputs) == set(b.extra_model_outputs) == {"n_step", "weights"}
            for key in ("n_step", "weights"):
                np.testing.assert_array_equal(a.extra_model_outputs[key].data,
                                              b.extra_model_outputs[key].data)
        done += [(e.is_terminated, e.is_truncated) for e in got]
    assert (True, False) in done and (False, True) in done  # both kinds of episode end drawn
    assert ours.sampled_timesteps == theirs.sampled_timesteps == 240
    assert ours.get_metrics() == theirs.get_metrics()


def test_other_requests_take_rllibs_own_path():
    stored = episodes()
    theirs, ours = buffer(EpisodeReplayBuffer, stored), buffer(FastEpisodeReplayBuffer, stored)
    request = {"num_items": 20, "n_step": 3, "gamma": 0.9, "sample_episodes": True}
    expected, got = theirs.sample(**request), ours.sample(**request)
    assert [(e.id_, e.t_started, float(e.get_rewards()[0])) for e in expected] == \
        [(e.id_, e.t_started, float(e.get_rewards()[0])) for e in got]
