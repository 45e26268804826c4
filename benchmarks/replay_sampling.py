"""Replay sampling of the flat SAC methods: RLlib's ``EpisodeReplayBuffer`` against
``pipeline.rl.replay.FastEpisodeReplayBuffer`` in the same run (the ratio is what counts).

Both buffers hold the same synthetic 100-step episodes (28-D observations, 4-D actions, as a
block task) and sample SAC's request (``num_items`` transitions, ``n_step`` 1,
``sample_episodes=True``) from the same seeded generator; the script checks they return the same
transitions and prints milliseconds per batch and the speed-up.

    .venv/bin/python benchmarks/replay_sampling.py [--episodes 300] [--batch 256] [--repeats 30]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
from ray.rllib.env.single_agent_episode import SingleAgentEpisode
from ray.rllib.utils.replay_buffers.episode_replay_buffer import EpisodeReplayBuffer

from pipeline.rl.replay import FastEpisodeReplayBuffer


def synthetic_episodes(count: int, length: int, seed: int) -> list[SingleAgentEpisode]:
    rng = np.random.default_rng(seed)
    observation_space = gym.spaces.Box(-np.inf, np.inf, (28,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    episodes = []
    for e in range(count):
        episode = SingleAgentEpisode(observation_space=observation_space, action_space=action_space)
        episode.add_env_reset(observation=rng.standard_normal(28).astype(np.float32), infos={})
        for t in range(length):
            episode.add_env_step(observation=rng.standard_normal(28).astype(np.float32),
                                 action=rng.uniform(-1, 1, 4).astype(np.float32),
                                 reward=float(rng.random() < 0.1), infos={"is_success": False},
                                 terminated=e % 3 == 0 and t == length - 1,
                                 truncated=e % 3 != 0 and t == length - 1)
        episodes.append(episode.to_numpy())
    return episodes


def filled(cls, episodes, seed: int):
    buffer = cls(capacity=1_000_000)
    buffer.add([episode for episode in episodes])
    buffer.rng = np.random.default_rng(seed)
    return buffer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    episodes = synthetic_episodes(args.episodes, 100, seed=0)
    timings = {}
    for cls in (EpisodeReplayBuffer, FastEpisodeReplayBuffer):
        buffer = filled(cls, episodes, seed=1)
        start = time.perf_counter()
        batches = [buffer.sample(num_items=args.batch, n_step=1, gamma=0.99, sample_episodes=True)
                   for _ in range(args.repeats)]
        timings[cls.__name__] = (time.perf_counter() - start) / args.repeats
        timings[cls.__name__ + "_first"] = [(e.id_, e.t_started) for e in batches[0]]
    same = timings["EpisodeReplayBuffer_first"] == timings["FastEpisodeReplayBuffer_first"]
    rllib, fast = timings["EpisodeReplayBuffer"], timings["FastEpisodeReplayBuffer"]
    print(f"batch {args.batch} from {args.episodes} x 100 steps: RLlib {rllib * 1e3:.1f} ms, "
          f"FastEpisodeReplayBuffer {fast * 1e3:.1f} ms, speed-up {rllib / fast:.2f}x, "
          f"same transitions: {same}")


if __name__ == "__main__":
    main()
