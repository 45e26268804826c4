"""Evaluate a scripted controller on an env: the paper's "scripted controller" baseline.

An episode counts as a success when the env reports ``is_success`` at its last step (the
object is at the goal when the time limit ends, not just passing through it).
"""

from __future__ import annotations

import math
import time

import numpy as np

from pipeline.envs.params import EnvsParams
from pipeline.controllers import APPLIES_TO, make_controller
from pipeline.envs import make_env


def episode_seeds(seed: int, episodes: int) -> list[int]:
    """Independent, reproducible reset seeds, one per episode."""
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(episodes)]


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a success rate."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def evaluate(
    env_id: str,
    controller: str,
    episodes: int,
    seed: int = 0,
    envs_params: EnvsParams | None = None,
    constants: dict[str, float] | None = None,
) -> dict:
    """Run ``episodes`` seeded episodes; success rate and when success was first reached.
    ``constants`` override the controller's own (e.g. ``{"max_lift": 0.09}``)."""
    if episodes <= 0:
        raise ValueError(f"episodes must be positive, got {episodes}")
    try:
        ctrl = make_controller(controller, **(constants or {}))
    except TypeError:
        raise ValueError(f"constants {sorted(constants or {})}: not all are constants of "
                         f"controller {controller!r}") from None
    env = make_env(env_id, envs_params)
    start = time.perf_counter()
    successes, ever, first_success, steps = 0, 0, [], 0
    try:
        for episode_seed in episode_seeds(seed, episodes):
            obs, _ = env.reset(seed=episode_seed)
            ctrl.reset()
            first = None
            for t in range(1_000_000):
                obs, _, terminated, truncated, info = env.step(ctrl(obs))
                steps += 1
                if info["is_success"] and first is None:
                    first = t + 1
                if terminated or truncated:
                    break
            successes += bool(info["is_success"])
            if first is not None:
                ever += 1
                first_success.append(first)
    finally:
        env.close()
    wall = time.perf_counter() - start
    low, high = wilson_interval(successes, episodes)
    return {
        "env": env_id,
        "controller": controller,
        "constants": dict(constants or {}),
        "applies": env_id in APPLIES_TO.get(controller, ()),
        "episodes": episodes,
        "seed": seed,
        "successes": successes,
        "success_rate": successes / episodes,
        "success_rate_ci95": [round(low, 4), round(high, 4)],
        "ever_success_rate": ever / episodes,
        "mean_steps_to_first_success": float(np.mean(first_success)) if first_success else None,
        "env_steps": steps,
        "wall_s": round(wall, 2),
    }
