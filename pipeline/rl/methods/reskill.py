"""ReSkill and its two ablations: the hierarchy of ``pipeline.rl.envs.hierarchy`` trained with PPO.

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

from pipeline.rl.algorithms.ppo_params import PPOLevelParams
from pipeline.rl.envs.gate import GateParams
from pipeline.rl.methods.base import Method, register
from pipeline.rl.trial import Trial
from pipeline.sections import UnitFloat


class ResidualPPOParams(PPOLevelParams):
    """The residual's PPO: a level's settings plus how its exploration noise is drawn."""

    noise_correlation: UnitFloat | None = None
    """How the residual's exploration noise is drawn over a skill (``pipeline.rl.envs.hierarchy``).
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

    def __init__(self, name: str, uses_prior: bool, uses_residual: bool, summary: str,
                 relative_cost: float = 1.0):
        self.name = name
        self.relative_cost = relative_cost
        self.uses_prior = uses_prior
        """High-level actions are mapped through the skill prior's inverse (else they are z)."""
        self.uses_residual = uses_residual
        """A residual PPO agent corrects every decoded action."""
        self.summary = summary

    def env_config(self, trial: Trial) -> dict[str, Any]:
        return hierarchy_env_config(trial, self.uses_prior, self.uses_residual, self.prior)

    def make_env(self, env_config: dict[str, Any]):
        from pipeline.rl.envs.hierarchy import (
            ReSkillEnv,  # RLlib: imported where a trial runs
        )

        return ReSkillEnv(env_config)

    def build_config(self, trial: Trial):
        return build_ppo_config(trial, self)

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


def hierarchy_env_config(trial: Trial, uses_prior: bool, uses_residual: bool,
                         prior: str = "flow") -> dict[str, Any]:
    """The ``ReSkillEnv`` config of one trial."""
    from pipeline.rl.envs.spec import HierarchyEnvSpec

    rl = trial.rl
    return HierarchyEnvSpec(
        task=trial.env_id, envs_params=trial.params.envs.model_dump(),
        normalize_observations=rl.normalize_observations, time_aware=rl.time_aware,
        time_limit=rl.time_limit, seed=trial.seed,
        skills=trial.skills.data, uses_prior=uses_prior, prior=prior, uses_residual=uses_residual,
        high_action_limit=rl.high_action_limit,
        residual_weight=rl.gate.weight(0),
        residual_noise_correlation=rl.residual.noise_correlation if uses_residual else None,
    ).to_config()


def build_ppo_config(trial: Trial, method: ReSkillMethod):
    """The PPO configuration of one hierarchy ``trial`` of ``method``."""
    # RLlib and the env's modules: imported here, where a trial is built, not by pipeline.config
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec

    from pipeline.rl.agents import HIGH, RESIDUAL, agent_is_module
    from pipeline.rl.algorithms.ppo import (
        ReSkillPPO,
        learner_settings,
        loss_settings,
        module_spec,
    )
    from pipeline.rl.envs.callbacks import make_callbacks
    from pipeline.rl.envs.connectors import one_pass_connectors
    from pipeline.rl.envs.hierarchy import ReSkillEnv, rllib_batch_size
    from pipeline.rl.envs.runners import ReSkillEnvRunner
    from pipeline.rl.learners.ppo import TwoRatePPOLearner

    rl = trial.rl
    uses_residual = method.uses_residual
    batch = rllib_batch_size(rl.task_steps_per_iteration, trial.skills.horizon, uses_residual)
    agents = [HIGH, RESIDUAL] if uses_residual else [HIGH]
    levels = {HIGH: rl.high, RESIDUAL: rl.residual}
    priors = ({HIGH: {"skills": trial.skills.data, "obs_normalised": rl.normalize_observations}}
              if method.uses_prior and rl.high_mean_space == "latent" else {})
    config = (
        PPOConfig(algo_class=ReSkillPPO)
        # Raw Gaussian actions reach the env, which clips them: RLlib's action normalisation
        # would squash g into [-1, 1] and rescale it, distorting the prior's N(0, I) base space.
        .environment(
            ReSkillEnv,
            env_config=method.env_config(trial),
            normalize_actions=False,
            clip_actions=False,
        )
        .env_runners(
            env_runner_cls=ReSkillEnvRunner,
            num_env_runners=rl.num_env_runners,
            num_envs_per_env_runner=rl.num_envs_per_env_runner,
            rollout_fragment_length="auto",
        )
        .multi_agent(policies=list(agents), policy_mapping_fn=agent_is_module)
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(
                rl_module_specs={agent: module_spec(levels[agent], prior=priors.get(agent))
                                 for agent in agents}
            )
        )
        .training(
            train_batch_size_per_learner=batch,
            # Each level's own size applies (pipeline.rl.learners.ppo); RLlib checks this one.
            minibatch_size=min(max(levels[a].minibatch_size for a in agents), batch),
            num_epochs=max(levels[a].num_epochs for a in agents),
            **loss_settings(rl.high),
        )
        .learners(learner_class=TwoRatePPOLearner, learner_config_dict=learner_settings(rl.high))
        .callbacks(make_callbacks(rl.gate, success_window=100))
        .debugging(seed=trial.seed)
        .reporting(metrics_num_episodes_for_smoothing=100)
    )
    # Per-level PPO and learner settings: RLlib applies these over the shared ones per module.
    config.algorithm_config_overrides_per_module = {
        agent: {**loss_settings(levels[agent]),
                "learner_config_dict": learner_settings(levels[agent])}
        for agent in agents
    }
    return one_pass_connectors(config)


def residual_ppo_config(trial: Trial):
    """``reskill``'s residual on its own, for a PPO learner group beside another algorithm
    (``reskill_sac``): ``build_ppo_config``'s module, learner and loss settings of the residual
    (``rl.residual``), as its own (``build_ppo_config`` applies them over the high level's
    through ``algorithm_config_overrides_per_module``: the same per-module config)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec

    from pipeline.rl.agents import RESIDUAL, agent_is_module
    from pipeline.rl.algorithms.ppo import (
        ReSkillPPO,
        learner_settings,
        loss_settings,
        module_spec,
    )
    from pipeline.rl.learners.ppo import TwoRatePPOLearner

    rl, level = trial.rl, trial.rl.residual
    batch = rl.task_steps_per_iteration  # at least this many residual steps per iteration
    return (
        PPOConfig(algo_class=ReSkillPPO)
        .multi_agent(policies=[RESIDUAL], policy_mapping_fn=agent_is_module)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={RESIDUAL: module_spec(level)}))
        .training(train_batch_size_per_learner=batch,
                  minibatch_size=min(level.minibatch_size, batch), num_epochs=level.num_epochs,
                  **loss_settings(level))
        .learners(learner_class=TwoRatePPOLearner, learner_config_dict=learner_settings(level))
        .debugging(seed=trial.seed)
    )


RESKILL = register(ReSkillMethod("reskill", True, True, "skill prior + residual (the paper's method)"))
NO_PRIOR = register(ReSkillMethod("reskill_no_prior", False, True,
                                  "high level outputs z directly; residual", relative_cost=0.97))
NO_RESIDUAL = register(ReSkillMethod("reskill_no_residual", True, False,
                                     "skill prior, decoded actions as they are", relative_cost=0.77))
