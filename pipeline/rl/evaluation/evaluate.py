"""Success of a trained method over seeded episodes: deterministic and stochastic, and a video.

Any method (``pipeline.rl.methods``): its env (``Method.make_env``) is either an RLlib
``MultiAgentEnv`` (the hierarchy: exactly one agent acts next, mid-episode) or a gymnasium env
(a flat method: one module, ``SINGLE_AGENT``). Actions come from ``Method.act``: by default
RLlib's action-distribution API, the module's inference distribution built from its outputs,
then ``to_deterministic()`` (the deterministic rate) or a sample (the stochastic rate, as the
policy acts in training). Stochastic episodes draw their noise from a torch generator state
seeded per episode inside ``torch.random.fork_rng``, so an evaluation is reproducible; building
the eval env draws on torch's global generator too (the skill decoder's modules are initialised
before their weights load), so every entry point here runs inside ``training_rng_untouched``:
the training process's torch stream continues after an evaluation as if none had run.

Episodes run ``rl.evaluation.batch_envs`` at a time (``run_batched``), each in its own env and
in lockstep: at every step each acting module acts for all of them in one forward pass (at one
observation per call, the per-call cost of torch and RLlib was ~18% of an evaluation, cProfile).
An env that finishes takes the next seed. Sampled episodes keep one torch generator state each,
so an episode's noise is its own whatever is batched beside it.
"""

from __future__ import annotations

import contextlib
import functools
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch
from ray.rllib.env.multi_agent_env import MultiAgentEnv

from pipeline.rl.agents import SINGLE_AGENT  # noqa: F401  (a flat method's module id)


def training_rng_untouched(function):
    """Runs ``function`` inside ``torch.random.fork_rng``: whatever it draws from torch's global
    generator (env construction, sampled actions), the caller's stream continues as before."""
    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        with torch.random.fork_rng():
            return function(*args, **kwargs)
    return wrapper


@contextlib.contextmanager
def torch_threads(count: int | None):
    """torch's intra-op threads at ``count`` inside the block (None: as they are), as before
    after it. A replay outside the trial's process runs with the trial's ``rl.torch_threads``:
    how many threads sum a layer's products decides the last bits of an action, and with them
    whether a borderline episode ends at the goal."""
    if count is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def run_episode(method, env, modules: dict, seed: int, stochastic: bool = False,
                render: bool = False, on_step=None):
    """One seeded episode; returns (success at the last step, frames). ``on_step()`` is called
    after every env step (``pipeline.exploration.tables`` reads the task's state there)."""
    multi_agent = isinstance(env, MultiAgentEnv)
    obs, _ = env.reset(seed=seed)
    frames, success, done = [], False, False
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        while not done:
            agent, observation = _acting(obs, multi_agent)
            action = method.act(modules[agent], observation, stochastic)
            obs, success, done = _step(env, multi_agent, agent, action)
            if on_step is not None:
                on_step()
            if render:
                frames.append(env.render())
    return success, frames


def _acting(obs, multi_agent: bool) -> tuple[str, np.ndarray]:
    """The module id that acts next and its observation."""
    if multi_agent:
        (agent, observation), = obs.items()  # exactly one agent acts next
        return agent, observation
    return SINGLE_AGENT, obs


def _step(env, multi_agent: bool, agent: str, action) -> tuple[object, bool, bool]:
    """One env step with ``agent``'s action: (next observation, the task's success flag, done)."""
    if multi_agent:
        obs, _, terminated, truncated, infos = env.step({agent: action})
        return (obs, any(info.get("is_success", False) for info in infos.values()),
                terminated["__all__"] or truncated["__all__"])
    obs, _, terminated, truncated, info = env.step(action)
    return obs, bool(info.get("is_success", False)), terminated or truncated


def episode_stream(seed: int):
    """The torch generator state a sampled episode of ``seed`` starts from (what
    ``torch.manual_seed(seed)`` gives the global generator)."""
    return torch.Generator().manual_seed(seed).get_state()


def run_batched(method, envs: list, modules: dict, seeds: list[int], stochastic: bool,
                render: str = "none") -> tuple[list[int], list]:
    """One seeded episode per seed, ``len(envs)`` side by side; returns the outcomes (1 =
    success at the last step) in seed order and the rendered frames: of the first episode
    (``render="first"``, env 0 renders) or of every episode, one after the other (``"all"``)."""
    multi_agent = isinstance(envs[0], MultiAgentEnv)
    outcomes = [0] * len(seeds)
    frames: dict[int, list] = defaultdict(list)
    queue = iter(range(len(seeds)))
    running: dict[int, list] = {}  # env index -> [episode index, observation, torch stream]

    def start(slot: int) -> None:
        k = next(queue, None)
        if k is None:
            return
        obs, _ = envs[slot].reset(seed=seeds[k])
        running[slot] = [k, obs, episode_stream(seeds[k]) if stochastic else None]

    def renders(k: int) -> bool:
        return render == "all" or (render == "first" and k == 0)

    for slot in range(len(envs)):
        start(slot)
    while running:
        acting: dict[str, list[tuple[int, np.ndarray]]] = defaultdict(list)
        for slot, (_, obs, _) in running.items():
            agent, observation = _acting(obs, multi_agent)
            acting[agent].append((slot, observation))
        actions: dict[int, tuple[str, np.ndarray]] = {}
        for agent, members in acting.items():
            slots = [slot for slot, _ in members]
            streams = [running[slot][2] for slot in slots] if stochastic else None
            batch = method.act_batch(modules[agent], np.stack([o for _, o in members]),
                                     stochastic, streams)
            for i, slot in enumerate(slots):
                actions[slot] = (agent, batch[i])
                if stochastic:
                    running[slot][2] = streams[i]
        for slot, (agent, action) in actions.items():
            k = running[slot][0]
            obs, success, done = _step(envs[slot], multi_agent, agent, action)
            if renders(k):
                frames[k].append(envs[slot].render())
            running[slot][1] = obs
            if done:
                outcomes[k] = int(success)
                del running[slot]
                start(slot)
    return outcomes, [frame for k in sorted(frames) for frame in frames[k]]


@training_rng_untouched
def run_episodes(method, env_config: dict, modules: dict, seeds: list[int], gate: float,
                 stochastic: bool, video_path: Path | None = None,
                 batch_envs: int = 1) -> list[int]:
    """Outcomes (1 = success at the last step) of one seeded episode per seed, all acting
    deterministically or all stochastically, ``batch_envs`` side by side; with ``video_path``
    every episode is rendered into one GIF there."""
    envs = _eval_envs(method, env_config, gate, min(batch_envs, len(seeds)),
                      render="all" if video_path is not None else "none")
    try:
        outcomes, frames = run_batched(method, envs, modules, seeds, stochastic,
                                       render="all" if video_path is not None else "none")
    finally:
        for env in envs:
            env.close()
    if video_path is not None:
        write_gif(video_path, frames)
    return outcomes


def _eval_envs(method, env_config: dict, gate: float, count: int, render: str) -> list:
    """``count`` evaluation envs at residual weight ``gate``; env 0 renders with ``"first"``,
    every one with ``"all"``."""
    config = dict(env_config, residual_weight=gate)
    rendering = dict(config, render_mode="rgb_array")
    return [method.make_env(rendering if render == "all" or (render == "first" and i == 0)
                            else config) for i in range(count)]


def write_gif(path: Path, frames: list) -> None:
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(path, frames, duration=0.04, loop=0)


@training_rng_untouched
def evaluate(method, env_config: dict, modules: dict, episodes: int, seed: int, gate: float,
             video_path: Path | None = None, stochastic: bool = True,
             batch_envs: int = 1) -> dict:
    """Per-episode outcomes of ``episodes`` seeded episodes (seeds ``seed`` .. +episodes-1),
    acting deterministically (``successes``, mean ``success_rate``) and, with ``stochastic``,
    again with sampled actions (``stochastic_successes``, ``stochastic_success_rate``).

    ``gate`` is the residual weight used while evaluating (the trained agent's current w; a
    flat method's env ignores it). With ``video_path`` the first deterministic episode is
    rendered to it (GIF). ``batch_envs`` episodes run side by side (``run_batched``).
    """
    seeds = list(range(seed, seed + episodes))
    envs = _eval_envs(method, env_config, gate, min(batch_envs, episodes),
                      render="first" if video_path is not None else "none")
    try:
        outcomes = {}
        outcomes["successes"], frames = run_batched(
            method, envs, modules, seeds, stochastic=False,
            render="first" if video_path is not None else "none")
        if frames:
            write_gif(video_path, frames)
        if stochastic:
            outcomes["stochastic_successes"], _ = run_batched(method, envs, modules, seeds,
                                                              stochastic=True)
    finally:
        for env in envs:
            env.close()
    rates = {"success_rate": float(np.mean(outcomes["successes"]))}
    if stochastic:
        rates["stochastic_success_rate"] = float(np.mean(outcomes["stochastic_successes"]))
    return {**rates, **outcomes}
