"""Replay sampling of the SAC methods, RLlib's buffers against ours in the same run (the ratio
is what counts): flat SAC's ``EpisodeReplayBuffer`` against
``pipeline.rl.replay.episodes.FastEpisodeReplayBuffer``, and ``reskill_sac``'s
``MultiAgentEpisodeReplayBuffer`` against ``pipeline.rl.replay.episodes.SortedModuleReplayBuffer``
(``pipeline.rl.replay.episodes.FastMultiAgentEpisodeReplayBuffer``).

The flat buffers hold the same synthetic 100-step episodes (28-D observations, 4-D actions, as a
block task); the two-level ones the same synthetic hierarchy episodes of as many task steps
(``ReSkillEnv``'s protocol with a residual: a high-level decision every 10 task steps, the
residual at every task step, 110 RLlib env steps). Each pair samples SAC's request
(``num_items`` transitions per module, ``n_step`` 1, ``sample_episodes=True``) from the same
seeded generator; the script checks they return the same transitions and prints milliseconds
per batch and the speed-up, twice: as a trial runs, and with Python's garbage collector paused.
The batches' objects bring on full collections (~0.1-0.2 s each with the heap here, one every
~15-35 batches; the cost grows with the process's heap, a trial's more than this script's), so
a short run sees one or two of them at random and the first figures move from run to run; the
second are the sampling work alone. Each timing starts from a collected heap, over 100 batches
by default.

    .venv/bin/python benchmarks/replay_sampling.py [--episodes 300] [--batch 256] [--repeats 100]
"""

from __future__ import annotations

import argparse
import gc
import time

import gymnasium as gym
import numpy as np
from ray.rllib.env.multi_agent_episode import MultiAgentEpisode
from ray.rllib.env.single_agent_episode import SingleAgentEpisode
from ray.rllib.utils.replay_buffers.episode_replay_buffer import EpisodeReplayBuffer
from ray.rllib.utils.replay_buffers.multi_agent_episode_buffer import MultiAgentEpisodeReplayBuffer

from pipeline.rl.envs.hierarchy import HIGH, RESIDUAL
from pipeline.rl.replay.episodes import FastEpisodeReplayBuffer
from pipeline.rl.replay.episodes import SortedModuleReplayBuffer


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


def synthetic_hierarchy_episodes(count: int, task_steps: int, horizon: int,
                                 seed: int) -> list[MultiAgentEpisode]:
    """Episodes as ``ReSkillEnv`` with a residual gives them to RLlib's env runner: the high
    level's observation, then the residual's at every task step, the high level's again after
    every ``horizon`` task steps (its reward summed meanwhile), both at the end (truncated)."""
    rng = np.random.default_rng(seed)
    dims = {HIGH: (28, 4), RESIDUAL: (28 + 4 + 4, 4)}  # residual: state, skill z, proposal
    observation_space = {a: gym.spaces.Box(-np.inf, np.inf, (o,), np.float32)
                         for a, (o, _) in dims.items()}
    action_space = {a: gym.spaces.Box(-1.0, 1.0, (n,), np.float32) for a, (_, n) in dims.items()}

    def obs(*agents):
        return {a: rng.standard_normal(dims[a][0]).astype(np.float32) for a in agents}

    def act(agent):
        return {agent: rng.uniform(-1, 1, dims[agent][1]).astype(np.float32)}

    episodes = []
    for _ in range(count):
        episode = MultiAgentEpisode(observation_space=observation_space,
                                    action_space=action_space,
                                    agent_to_module_mapping_fn=lambda agent, episode: agent)
        episode.add_env_reset(observations=obs(HIGH), infos={HIGH: {}})
        for t in range(task_steps):
            if t % horizon == 0:  # a decision: the residual is asked next
                episode.add_env_step(obs(RESIDUAL), act(HIGH), {}, {RESIDUAL: {}},
                                     terminateds={"__all__": False},
                                     truncateds={"__all__": False})
            reward = float(rng.random() < 0.1)
            last, decision = t == task_steps - 1, (t + 1) % horizon == 0
            agents = (HIGH, RESIDUAL) if last else (HIGH,) if decision else (RESIDUAL,)
            episode.add_env_step(obs(*agents), act(RESIDUAL), {HIGH: reward, RESIDUAL: reward},
                                 {a: {"is_success": False} for a in agents},
                                 terminateds={"__all__": False}, truncateds={"__all__": last})
        episodes.append(episode.to_numpy())
    return episodes


def filled(cls, episodes, seed: int):
    buffer = cls(capacity=1_000_000)
    buffer.add([episode for episode in episodes])
    buffer.rng = np.random.default_rng(seed)
    return buffer


def timed(pairs, episodes, request: dict, repeats: int, collector: bool = True
          ) -> tuple[float, float, bool]:
    """ms per batch of RLlib's buffer and ours, and whether their first batches agree."""
    times, firsts = [], []
    for cls, extra in pairs:
        buffer = filled(cls, episodes, seed=1)
        gc.collect()  # each from a collected heap (see above)
        if not collector:
            gc.disable()
        try:
            start = time.perf_counter()
            first = buffer.sample(**request, **extra)
            for _ in range(repeats - 1):  # each batch dropped, as SAC drops it after its update
                buffer.sample(**request, **extra)
            times.append((time.perf_counter() - start) / repeats * 1e3)
        finally:
            gc.enable()
        firsts.append([(e.id_, e.agent_id, e.t_started) for e in first])
        del buffer, first
    return times[0], times[1], firsts[0] == firsts[1]


def report(what: str, ours: str, pairs, episodes, request: dict, repeats: int) -> None:
    rllib, fast, same = timed(pairs, episodes, request, repeats)
    paused_rllib, paused_fast, paused_same = timed(pairs, episodes, request, repeats, False)
    print(f"{what}: RLlib {rllib:.1f} ms, {ours} {fast:.1f} ms, speed-up {rllib / fast:.2f}x "
          f"(collector paused: {paused_rllib:.1f} ms, {paused_fast:.1f} ms, "
          f"{paused_rllib / paused_fast:.2f}x), same transitions: {same and paused_same}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=100)
    args = parser.parse_args()
    request = {"num_items": args.batch, "n_step": 1, "gamma": 0.99, "sample_episodes": True}
    report(f"batch {args.batch} from {args.episodes} x 100 steps", "FastEpisodeReplayBuffer",
           [(EpisodeReplayBuffer, {}), (FastEpisodeReplayBuffer, {})],
           synthetic_episodes(args.episodes, 100, seed=0), request, args.repeats)
    # RLlib's buffer told the modules in sorted order, as SortedModuleReplayBuffer visits them
    report(f"batch {args.batch} per level (high, residual) from {args.episodes} x 100 task "
           "steps (110 env steps)", "SortedModuleReplayBuffer",
           [(MultiAgentEpisodeReplayBuffer, {"modules_to_sample": sorted([HIGH, RESIDUAL])}),
            (SortedModuleReplayBuffer, {})],
           synthetic_hierarchy_episodes(args.episodes, 100, 10, seed=0), request, args.repeats)

if __name__ == "__main__":
    main()
