"""The typed spec of a trial's env. RLlib hands an env its ``env_config`` as a plain dict (it
crosses process boundaries); the methods build it as ``<Spec>(...).to_config()`` and the envs read
it back with ``<Spec>.from_config(env_config)``, so neither side reads a dict by string key.

Keys the spec does not know are left for the env's own wrappers (a test's poisoned env reads its
``poison_after``); the evaluation sets ``residual_weight`` and ``render_mode`` in a copy.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal


@dataclass(frozen=True, kw_only=True)
class TaskEnvSpec:
    """The bare task, as every method's env wraps it (``pipeline.rl.envs.task_env``)."""

    task: str
    """Gymnasium id of the task."""
    envs_params: dict[str, Any] | None = None
    """The ``envs`` section (``EnvsParams.model_dump()``); None: the task's defaults."""
    normalize_observations: bool = False
    """Inputs as (s - obs_mean) / obs_std (``rl.normalize_observations``)."""
    obs_mean: list[float] | None = None
    obs_std: list[float] | None = None
    """The task's skill model's state statistics (its collection data)."""
    time_aware: bool = False
    """Append 1 - t / T to the inputs (``rl.time_aware``)."""
    time_limit: Literal["bootstrap", "terminal"] = "bootstrap"
    """What the episode's time limit is to the learners (``rl.time_limit``)."""
    seed: int | None = None
    """The first reset's seed when none is given."""
    render_mode: str | None = None
    action_prior: dict[str, Any] | None = None
    """PaRRot's action space: ``{"skills": <skill model file dict>, "limit": float}``."""

    @classmethod
    def from_config(cls, env_config: dict[str, Any]):
        names = {field.name for field in dataclasses.fields(cls)}
        return cls(**{key: value for key, value in env_config.items() if key in names})

    def to_config(self) -> dict[str, Any]:
        """The ``env_config`` dict: every field, unset ones as None (shallow: the skill model's
        dict is shared, not copied, so the envs of one config share one decoder)."""
        return {field.name: getattr(self, field.name) for field in dataclasses.fields(self)}


@dataclass(frozen=True, kw_only=True)
class HierarchyEnvSpec(TaskEnvSpec):
    """ReSkill's hierarchy over the task (``pipeline.rl.envs.hierarchy.ReSkillEnv``)."""

    skills: dict[str, Any]
    """The skill model's file dict (``SkillModelBlob.data``)."""
    uses_prior: bool
    """High-level actions go through the prior's inverse (else they are z)."""
    prior: Literal["flow", "gaussian"] = "flow"
    uses_residual: bool
    high_action_limit: float
    residual_weight: float = 0.0
    """The gate's value until the driver sends another."""
    residual_noise_correlation: float | None = None
    """None: RLlib's per-step residual noise; rho: the env's noise, held over a skill."""


@dataclass(frozen=True, kw_only=True)
class HACEnvSpec(TaskEnvSpec):
    """HAC's two levels over the task (``pipeline.rl.envs.hac_env.HACEnv``)."""

    horizon: int
    """Low-level steps per attempt, H."""
    subgoal_range: list[float]
    """Half-range of the subgoal box around the gripper's start (m), per axis."""
    subgoal_threshold: float
    subgoal_test_rate: float
    """Share of attempts that are subgoal tests (the evaluation's env: 0)."""
