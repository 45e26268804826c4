"""Success rate of the deterministic (mean-action) hierarchy over seeded episodes, and a video."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from ray.rllib.core.columns import Columns

from pipeline.rl.hierarchy import ReSkillEnv


def _mean_action(module, obs: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        out = module.forward_inference({Columns.OBS: torch.as_tensor(obs[None], dtype=torch.float32)})
    inputs = out[Columns.ACTION_DIST_INPUTS][0].numpy()
    return inputs[: inputs.shape[0] // 2]  # (mean, log_std): the deterministic action is the mean


def run_episode(env: ReSkillEnv, modules: dict, seed: int, render: bool = False):
    """One episode with mean actions; returns (success, frames)."""
    obs, _ = env.reset(seed=seed)
    frames, success, done = [], False, False
    while not done:
        (acting, observation), = obs.items()  # mid-episode exactly one agent acts next
        obs, _, _, truncated, infos = env.step({acting: _mean_action(modules[acting], observation)})
        success = any(info.get("is_success", False) for info in infos.values())
        if render:
            frames.append(env.render())
        done = truncated["__all__"]
    return success, frames


def evaluate(env_config: dict, modules: dict, episodes: int, seed: int, gate: float,
             video_path: Path | None = None) -> float:
    """Share of ``episodes`` seeded episodes that end in success (seeds ``seed`` .. +episodes-1).

    ``gate`` is the residual weight used while evaluating (the trained agent's current w).
    With ``video_path`` the first episode is rendered to it (GIF).
    """
    config = dict(env_config, residual_weight=gate)
    env = ReSkillEnv(dict(config, render_mode="rgb_array") if video_path else config)
    successes = []
    for k in range(episodes):
        success, frames = run_episode(env, modules, seed + k, render=video_path is not None and k == 0)
        successes.append(success)
        if frames:
            import imageio.v2 as imageio

            video_path.parent.mkdir(parents=True, exist_ok=True)
            imageio.mimsave(video_path, frames, duration=0.04, loop=0)
    env.close()
    return float(np.mean(successes))
