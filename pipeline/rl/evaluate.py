"""Success of the trained hierarchy over seeded episodes: deterministic and stochastic, and a video.

Actions come from RLlib's action-distribution API: the module's inference distribution built
from its outputs, then ``to_deterministic()`` (the mean, for the deterministic rate) or a sample
(the stochastic rate, as the policy acts in training). Stochastic episodes draw their noise from
a torch generator state seeded per episode inside ``torch.random.fork_rng``, so an evaluation is
reproducible and leaves the training process's random streams untouched.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from ray.rllib.core.columns import Columns

from pipeline.rl.hierarchy import ReSkillEnv


def _action(module, obs: np.ndarray, stochastic: bool) -> np.ndarray:
    with torch.no_grad():
        out = module.forward_inference({Columns.OBS: torch.as_tensor(obs[None], dtype=torch.float32)})
        dist = module.get_inference_action_dist_cls().from_logits(out[Columns.ACTION_DIST_INPUTS])
        if not stochastic:
            dist = dist.to_deterministic()
        return dist.sample()[0].numpy()


def run_episode(env: ReSkillEnv, modules: dict, seed: int, stochastic: bool = False,
                render: bool = False):
    """One seeded episode; returns (success at the last step, frames)."""
    obs, _ = env.reset(seed=seed)
    frames, success, done = [], False, False
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        while not done:
            (acting, observation), = obs.items()  # mid-episode exactly one agent acts next
            action = _action(modules[acting], observation, stochastic)
            obs, _, _, truncated, infos = env.step({acting: action})
            success = any(info.get("is_success", False) for info in infos.values())
            if render:
                frames.append(env.render())
            done = truncated["__all__"]
    return success, frames


def evaluate(env_config: dict, modules: dict, episodes: int, seed: int, gate: float,
             video_path: Path | None = None) -> dict:
    """Per-episode outcomes of ``episodes`` seeded episodes (seeds ``seed`` .. +episodes-1),
    acting deterministically and stochastically; ``success_rate`` and
    ``stochastic_success_rate`` are their means.

    ``gate`` is the residual weight used while evaluating (the trained agent's current w).
    With ``video_path`` the first deterministic episode is rendered to it (GIF).
    """
    config = dict(env_config, residual_weight=gate)
    env = ReSkillEnv(dict(config, render_mode="rgb_array") if video_path else config)
    outcomes: dict[str, list[int]] = {"successes": [], "stochastic_successes": []}
    for k in range(episodes):
        success, frames = run_episode(env, modules, seed + k,
                                      render=video_path is not None and k == 0)
        outcomes["successes"].append(int(success))
        if frames:
            import imageio.v2 as imageio

            video_path.parent.mkdir(parents=True, exist_ok=True)
            imageio.mimsave(video_path, frames, duration=0.04, loop=0)
        success, _ = run_episode(env, modules, seed + k, stochastic=True)
        outcomes["stochastic_successes"].append(int(success))
    env.close()
    return {
        "success_rate": float(np.mean(outcomes["successes"])),
        "stochastic_success_rate": float(np.mean(outcomes["stochastic_successes"])),
        **outcomes,
    }
