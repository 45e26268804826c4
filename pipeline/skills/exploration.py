"""The exploration measure behind the paper's Table 1: the share of env steps that move a task
object when skills are picked at random, with and without the skill prior.

"A task object moves" in an env step when the position of any task object (the observation
slices named in ``objects``, e.g. ``object_pos``; see ``pipeline.envs.layout``) changes by more
than ``threshold`` metres (default 1 mm) between the observation before and after the step.
Strategies, each executing a new skill every H steps (and at every reset), decoded closed-loop:

- ``prior``: g ~ N(0, I), z = f^-1(g, s) (the skill prior; what ReSkill's high level starts as);
- ``skill_space``: z ~ N(0, I) directly (a skill-space policy without the prior);
- ``gaussian``: single-step actions a ~ N(0, I) clipped to [-1, 1] (flat Gaussian exploration).

The paper reports 45.4 % (prior), 9.39 % (skill space), 0.56 % (Gaussian) over the first 20k
steps of training. ``object_moved`` and ``InteractionCounter`` are the measure itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch

import pipeline.envs as envs

STRATEGIES = ("prior", "skill_space", "gaussian")


def object_slices(env_id: str, objects: Sequence[str]) -> list[slice]:
    """Observation slices of the named task objects in ``env_id``'s layout."""

    layout = envs.layout(env_id)
    unknown = [o for o in objects if o not in layout]
    if unknown:
        raise ValueError(f"{env_id}: no observation field {unknown}; known: {', '.join(layout)}")
    return [layout[o] for o in objects]


def object_moved(prev_obs: np.ndarray, obs: np.ndarray, slices: Sequence[slice],
                 threshold: float = 1e-3) -> np.ndarray:
    """Whether any task object moved more than ``threshold`` between (..., obs) arrays."""
    moved = np.zeros(np.broadcast_shapes(prev_obs.shape, obs.shape)[:-1], bool)
    for sl in slices:
        moved |= np.linalg.norm(obs[..., sl] - prev_obs[..., sl], axis=-1) > threshold
    return moved


@dataclass
class InteractionCounter:
    """Running count of steps that moved a task object."""

    slices: Sequence[slice]
    threshold: float = 1e-3
    steps: int = 0
    moving_steps: int = 0

    def update(self, prev_obs: np.ndarray, obs: np.ndarray) -> None:
        self.steps += 1
        self.moving_steps += bool(object_moved(prev_obs, obs, self.slices, self.threshold))

    @property
    def share(self) -> float:
        return self.moving_steps / max(self.steps, 1)


@torch.no_grad()
def measure_interaction(
    model,  # pipeline.skills.SkillModel
    env_ids: Sequence[str],
    strategy: str,
    steps: int,
    objects: Sequence[str] = ("object_pos",),
    threshold: float = 1e-3,
    seed: int = 0,
    envs_params=None,
) -> dict:
    """Run ``strategy`` for ``steps`` env steps split evenly over ``env_ids`` (episodes from
    seeded resets); return the overall share of object-moving steps and the share per env."""

    if strategy not in STRATEGIES:
        raise ValueError(f"unknown strategy {strategy!r}; allowed: {', '.join(STRATEGIES)}")
    model.eval()
    # resets from their own stream: every strategy starts from the same reset states
    reset_rng, rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    gen = torch.Generator().manual_seed(int(rng.integers(2**62)))
    H, latent = model.horizon, model.latent_dim
    per_env_steps = [steps // len(env_ids) + (i < steps % len(env_ids))
                     for i in range(len(env_ids))]
    result = {"strategy": strategy, "per_env": {}}
    total = moving = 0
    for env_id, n_steps in zip(env_ids, per_env_steps):
        env = envs.make_env(env_id, envs_params)
        counter = InteractionCounter(object_slices(env_id, objects), threshold)
        obs, _ = env.reset(seed=int(reset_rng.integers(2**31)))
        t, z = 0, None
        for _ in range(n_steps):
            if strategy == "gaussian":
                action = np.clip(rng.standard_normal(env.action_space.shape), -1, 1)
            else:
                s = torch.as_tensor(obs, dtype=torch.float32)[None]
                if t % H == 0:
                    g = torch.randn(1, latent, generator=gen)
                    z = model.prior.inverse(g, s) if strategy == "prior" else g
                action = model.decode(s, z)[0].numpy().astype(np.float64)
            next_obs, _, terminated, truncated, _ = env.step(np.clip(action, -1, 1))
            counter.update(obs, next_obs)
            obs, t = next_obs, t + 1
            if terminated or truncated:
                obs, _ = env.reset(seed=int(reset_rng.integers(2**31)))
                t = 0
        env.close()
        result["per_env"][env_id] = counter.share
        total += counter.steps
        moving += counter.moving_steps
    result["share"] = moving / max(total, 1)
    result["steps"] = total
    return result


def measure_all(model, p, dataset: str, seed: int, envs_params=None,
                strategies: Sequence[str] = STRATEGIES) -> dict[str, dict]:
    """Every strategy on the data set's downstream envs (``p`` = ``SkillsParams``)."""
    ex = p.exploration
    if dataset not in ex.envs:
        raise ValueError(f"skills.exploration.envs has no entry for data set {dataset!r}")
    objects = ex.objects.get(dataset, ["object_pos"])
    return {
        s: measure_interaction(model, ex.envs[dataset], s, ex.steps, objects, ex.threshold,
                               seed, envs_params)
        for s in strategies
    }
