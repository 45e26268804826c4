"""``ppo``: RLlib's PPO on the bare task, one action per step (the paper's flat PPO baseline).

The same PPO learner and policy network as one level of the hierarchy (separate policy and
value MLPs, two learning rates, per-module minibatches and GAE: ``pipeline.rl.learner``), the
same inputs (normalised by the task's skill model statistics when ``rl.normalize_observations``,
time-aware when ``rl.time_aware``), the same task-step budget and sparse reward; no skills.
Its params: ``rl.ppo`` (a ``PPOLevelParams`` section, SpinningUp's settings by default).
"""

from __future__ import annotations

from typing import Any

from pipeline.rl.methods.base import register
from pipeline.rl.methods.flat import FlatTaskMethod
from pipeline.rl.params import PPOLevelParams


class FlatPPO(FlatTaskMethod):
    name = "ppo"
    summary = "flat PPO on the bare task (no skills)"
    owned_sections = ("ppo",)
    sections = {"ppo": PPOLevelParams(log_std_init=-0.5)}
    # SpinningUp's settings, log-std -0.5 as the reference code's Gaussian policies

    def build_config(self, params, task: str, seed: int, skills_blob: dict):
        from pipeline.rl.algorithm import build_flat_ppo_config

        return build_flat_ppo_config(params, params.rl.ppo,
                                     self.env_config(params, task, seed, skills_blob), seed)

    def trial_params(self, params, task: str) -> dict[str, Any]:
        return {"ppo": params.rl.ppo.model_dump(mode="json")}


PPO = register(FlatPPO())
