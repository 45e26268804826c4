"""ReSkill and its two ablations: the hierarchy of ``pipeline.rl.hierarchy`` trained with PPO.

- ``reskill``: the high level acts in the flow's base space (g ~ pi_HL(g | s), z = f^-1(g, s));
  the residual corrects each decoded action, gated in by w.
- ``reskill_no_prior``: the high level outputs the skill z directly (the paper's "no skill prior"
  ablation); residual as in ``reskill``.
- ``reskill_no_residual``: skills from the prior as in ``reskill``, executed as decoded.

Their params: ``rl.high`` (the high level's PPO), ``rl.residual`` and ``rl.gate`` (only for
the two with a residual), ``rl.high_action_limit`` and ``rl.high_mean_space`` (with the prior).
"""

from __future__ import annotations

from typing import Any

from pipeline.rl.gate import GateParams
from pipeline.rl.methods.base import Method, register
from pipeline.rl.params import PPOLevelParams
from pipeline.sections import UnitFloat


class ResidualPPOParams(PPOLevelParams):
    """The residual's PPO: a level's settings plus how its exploration noise is drawn."""

    noise_correlation: UnitFloat | None = None
    """How the residual's exploration noise is drawn over a skill (``pipeline.rl.hierarchy``).
    null: RLlib samples a fresh Gaussian at every step, as the paper (independent noise of std
    0.08 averages out over a skill, so a consistent correction is rarely tried). A value rho:
    the env draws the noise n ~ N(0, I) at each skill's start and evolves it within the skill as
    n = rho n + sqrt(1 - rho^2) n', and the residual acts with mean + std * n; 1 holds one draw
    over the whole skill, 0 is the per-step noise again. PPO's ratios stay those of the
    per-step Gaussian (as SB3's gSDE with ``sde_sample_freq``); a deviation from the paper.
    The PPO residual only (not ``rl.reskill_sac.residual_learner: sac``)."""


class ReSkillMethod(Method):
    owned_sections = ("high", "residual", "gate", "high_action_limit", "high_mean_space")
    sections = {
        "high": PPOLevelParams(lr=1e-3, minibatch_size=64, num_epochs=30),
        # The high level's PPO (every ReSkill method's, ``reskill_sac``'s SAC high level aside).
        "residual": ResidualPPOParams(log_std_init=-2.5, mean_init_scale=0.01),
        # The residual's PPO (``reskill``, ``reskill_no_prior``, ``reskill_sac``'s PPO residual).
        "gate": GateParams(),
    }

    prior = "flow"
    """Which of the skill model's priors high-level actions go through (``ReSkillEnv``)."""

    def __init__(self, name: str, uses_prior: bool, uses_residual: bool, summary: str):
        self.name = name
        self.uses_prior = uses_prior
        """High-level actions are mapped through the skill prior's inverse (else they are z)."""
        self.uses_residual = uses_residual
        """A residual PPO agent corrects every decoded action."""
        self.summary = summary

    def env_config(self, params, task: str, seed: int, skills_blob: dict) -> dict[str, Any]:
        from pipeline.rl.algorithm import env_config

        return env_config(params, task, self.uses_prior, self.uses_residual, seed, skills_blob,
                          self.prior)

    def make_env(self, env_config: dict[str, Any]):
        from pipeline.rl.hierarchy import ReSkillEnv

        return ReSkillEnv(env_config)

    def build_config(self, params, task: str, seed: int, skills_blob: dict):
        from pipeline.rl.algorithm import build_ppo_config

        return build_ppo_config(params, task, self, seed, skills_blob)

    def trial_params(self, params, task: str) -> dict[str, Any]:
        rl = params.rl
        own = {"high": rl.high.model_dump(mode="json"), "high_action_limit": rl.high_action_limit,
               "uses_prior": self.uses_prior, "uses_residual": self.uses_residual}
        if self.uses_prior:
            own["high_mean_space"] = rl.high_mean_space
        if self.uses_residual:
            own |= {"residual": rl.residual.model_dump(mode="json"),
                    "gate": rl.gate.model_dump(mode="json")}
        return own


RESKILL = register(ReSkillMethod("reskill", True, True, "skill prior + residual (the paper's method)"))
NO_PRIOR = register(ReSkillMethod("reskill_no_prior", False, True,
                                  "high level outputs z directly; residual"))
NO_RESIDUAL = register(ReSkillMethod("reskill_no_residual", True, False,
                                     "skill prior, decoded actions as they are"))
