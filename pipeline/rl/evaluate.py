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
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import torch
from ray.rllib.env.multi_agent_env import MultiAgentEnv

SINGLE_AGENT = "default_policy"
"""The module key of a flat method (RLlib's ``DEFAULT_MODULE_ID``)."""


def training_rng_untouched(function):
    """Runs ``function`` inside ``torch.random.fork_rng``: whatever it draws from torch's global
    generator (env construction, sampled actions), the caller's stream continues as before."""
    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        with torch.random.fork_rng():
            return function(*args, **kwargs)
    return wrapper


def run_episode(method, env, modules: dict, seed: int, stochastic: bool = False,
                render: bool = False, on_step=None):
    """One seeded episode; returns (success at the last step, frames). ``on_step()`` is called
    after every env step (``pipeline.rl.exploration`` reads the task's state there)."""
    multi_agent = isinstance(env, MultiAgentEnv)
    obs, _ = env.reset(seed=seed)
    frames, success, done = [], False, False
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        while not done:
            if multi_agent:
                (acting, observation), = obs.items()  # exactly one agent acts next
                action = method.act(modules[acting], observation, stochastic)
                obs, _, terminated, truncated, infos = env.step({acting: action})
                success = any(info.get("is_success", False) for info in infos.values())
                done = terminated["__all__"] or truncated["__all__"]
            else:
                action = method.act(modules[SINGLE_AGENT], obs, stochastic)
                obs, _, terminated, truncated, info = env.step(action)
                success = bool(info.get("is_success", False))
                done = terminated or truncated
            if on_step is not None:
                on_step()
            if render:
                frames.append(env.render())
    return success, frames


@training_rng_untouched
def run_episodes(method, env_config: dict, modules: dict, seeds: list[int], gate: float,
                 stochastic: bool, video_path: Path | None = None) -> list[int]:
    """Outcomes (1 = success at the last step) of one seeded episode per seed, all acting
    deterministically or all stochastically; with ``video_path`` every episode is rendered into
    one GIF there."""
    env = _eval_env(method, env_config, gate, render=video_path is not None)
    outcomes, frames = [], []
    try:
        for seed in seeds:
            success, episode_frames = run_episode(method, env, modules, seed, stochastic,
                                                  render=video_path is not None)
            outcomes.append(int(success))
            frames.extend(episode_frames)
    finally:
        env.close()
    if video_path is not None:
        write_gif(video_path, frames)
    return outcomes


def _eval_env(method, env_config: dict, gate: float, render: bool):
    config = dict(env_config, residual_weight=gate)
    return method.make_env(dict(config, render_mode="rgb_array") if render else config)


def write_gif(path: Path, frames: list) -> None:
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(path, frames, duration=0.04, loop=0)


@training_rng_untouched
def evaluate(method, env_config: dict, modules: dict, episodes: int, seed: int, gate: float,
             video_path: Path | None = None, stochastic: bool = True) -> dict:
    """Per-episode outcomes of ``episodes`` seeded episodes (seeds ``seed`` .. +episodes-1),
    acting deterministically (``successes``, mean ``success_rate``) and, with ``stochastic``,
    again with sampled actions (``stochastic_successes``, ``stochastic_success_rate``).

    ``gate`` is the residual weight used while evaluating (the trained agent's current w; a
    flat method's env ignores it). With ``video_path`` the first deterministic episode is
    rendered to it (GIF).
    """
    env = _eval_env(method, env_config, gate, render=video_path is not None)
    outcomes: dict[str, list[int]] = {"successes": []}
    if stochastic:
        outcomes["stochastic_successes"] = []
    for k in range(episodes):
        success, frames = run_episode(method, env, modules, seed + k,
                                      render=video_path is not None and k == 0)
        outcomes["successes"].append(int(success))
        if frames:
            write_gif(video_path, frames)
        if stochastic:
            success, _ = run_episode(method, env, modules, seed + k, stochastic=True)
            outcomes["stochastic_successes"].append(int(success))
    env.close()
    rates = {"success_rate": float(np.mean(outcomes["successes"]))}
    if stochastic:
        rates["stochastic_success_rate"] = float(np.mean(outcomes["stochastic_successes"]))
    return {**rates, **outcomes}
