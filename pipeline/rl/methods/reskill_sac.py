"""``reskill_sac``: the ReSkill hierarchy with its high level trained off-policy by RLlib's SAC.

The env is ``reskill``'s (``pipeline.rl.envs.hierarchy.ReSkillEnv``: the high level picks g every H
steps, z = f^-1(g, s), the residual corrects each decoded action, gated in by w). The high level
is a SAC module (``pipeline.rl.modules.sac``); its transitions are (s, g, the H rewards summed,
s after H steps); its soft value is regularised by KL(pi(g | s) || N(0, I)), which through the
bijective flow is the KL to the skill prior p(z | s), with a learned temperature steering it to
``target_divergence`` (SPiRL's KL-regularised SAC). ``updates_per_decision`` sets how often each
decision is replayed.

The residual (``rl.reskill_sac.residual_learner``):

- ``ppo`` (default): ``reskill``'s residual, its module and PPO settings (``rl.residual``,
  ``pipeline.rl.methods.reskill.residual_ppo_config``), trained by a second, PPO learner group that
  the SAC Algorithm drives (``pipeline.rl.algorithms.sac.ReSkillSAC``): RLlib 2.60 has one learner
  class per learner group (STACK.md). The SAC learner group holds only the high level, the
  replay buffer only its transitions; every sampled episode also goes, whole, to one PPO update
  per iteration on that iteration's episodes (as ``reskill``'s PPO), whose weights then go to
  the env runners. Its learner stats are in ``result["learners"]["residual"]``, its learner
  group (weights and optimisers) in the checkpoint. Its actions reach the env as sampled, as in
  ``reskill``; the SAC high level's u in [-1, 1] is mapped to +-``rl.high_action_limit``.
- ``sac``: both levels SAC modules in the one learner group (the residual's settings:
  ``residual_*``), which wrecked the decoded skills on BlockCollect (docs/decisions.md#reskill-sac-residual-learner).

``reskill_sac_no_residual``: the same high level, the decoded skills as they are. Their params:
``rl.reskill_sac`` (and ``rl.gate``, ``rl.high_action_limit`` as ``reskill``; with the PPO
residual, ``rl.residual``).

Sampling is in whole episodes (``batch_mode="complete_episodes"``, one episode per sub-env per
round): RLlib 2.60's multi-agent episode buffer fails on fragments that cut a high-level
decision off its summed rewards (STACK.md).
"""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import Field

import pipeline.envs
from pipeline.rl.methods.base import register
from pipeline.rl.methods.reskill import ReSkillMethod, residual_ppo_config
from pipeline.sections import (
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    Section,
    UnitFloat,
)


class SkillSACParams(Section):
    """A SAC high level over a skill prior's base space, regularised towards the prior (methods
    ``spirl``; ``reskill_sac*`` extend it with a residual, ``pipeline.rl.modules.sac``)."""

    actor_lr: PositiveFloat = 3e-4
    """SAC paper 3e-4 (actor, critics and temperature); RLlib's default actor lr: 3e-5."""
    critic_lr: PositiveFloat = 3e-4
    alpha_lr: NonNegativeFloat = 3e-4
    """The learned temperature's lr; 0 keeps it at ``high_initial_alpha``: a fixed weight on the
    KL to the prior, ``target_divergence`` unused (with a SAC residual, its temperature too)."""
    gamma: UnitFloat = 0.99
    """Per RLlib step of a level: per decision for the high level (it sees the H rewards summed),
    per task step for the residual."""
    tau: PositiveFloat = 5e-3
    batch_size: PositiveInt = 256
    """Transitions per level per update."""
    hidden: list[PositiveInt] = Field(default=[256, 256], min_length=1)
    """ReLU MLPs of each level's policy and both Q-functions."""
    q_network: Literal["concat", "multi_stream"] = "concat"
    """Each SAC level's Q-functions: ``concat``, one MLP on [s, a] (the SAC paper's, SPiRL's
    critic); ``multi_stream``, RLlib 2.60's default (as ``rl.sac.q_network``,
    docs/decisions.md#sac-q-network)."""
    buffer_size: PositiveInt = 1_000_000
    """RLlib env steps of the episodes whose SAC-level transitions the replay buffer keeps,
    oldest evicted first: H + 1 per decision with a residual (each task step and the decision),
    1 without. A bounded window against the residual's drift: 22,000 keeps the last ~20k task
    steps."""
    learning_starts: NonNegativeInt = 1_500
    """Task steps sampled before the first update (converted to RLlib env steps: without a
    residual an RLlib step is a whole skill, and 1,500 of them delayed learning to 15k task
    steps in a first version)."""
    updates_per_decision: PositiveFloat = 1.0
    """SAC updates per high-level decision (each update trains both levels on one batch each;
    RLlib's ``training_intensity`` = batch_size x this / (H + 1))."""
    target_divergence: PositiveFloat = 5.0
    """KL(pi_HL(g | s) || N(0, I)) the high level's learned temperature steers towards (nats;
    SPiRL's target divergence on its kitchen tasks: 5)."""
    high_initial_alpha: PositiveFloat = 0.1
    """Initial weight of the high level's KL term (SPiRL starts it at 1, ../shared/REFERENCE.md
    section 8; ``rl.spirl`` does, ``rl.reskill_sac`` starts at 0.1)."""


class ReSkillSACParams(SkillSACParams):
    """Off-policy ReSkill (method ``reskill_sac``): the high level trained by RLlib's SAC,
    regularised towards the skill prior (``pipeline.rl.modules.sac``); the residual by PPO beside
    it (``residual_learner: ppo``) or by the same SAC (``sac``). The ``residual_*`` settings
    below are the SAC residual's; a PPO residual takes ``rl.residual``'s."""

    residual_learner: Literal["ppo", "sac"] = "ppo"
    """How the residual trains. ``ppo``: ``reskill``'s residual (module and PPO settings
    ``rl.residual``) on each iteration's freshly sampled episodes, by a second learner group
    beside the SAC one (``pipeline.rl.algorithms.sac.ReSkillSAC``); ``sac``: both levels SAC in one
    learner group, which wrecked the decoded skills on BlockCollect (docs/decisions.md#reskill-sac-residual-learner)."""
    residual_target_entropy: float | None = None
    """The residual's SAC target entropy; null = RLlib's -action_dim."""
    residual_initial_alpha: PositiveFloat = 0.01
    """The residual's entropy weight at the start. RLlib's 1.0 made the entropy bonus (~3 per
    step) outweigh the sparse reward (<= 1 per step): the residual stayed at maximal noise and,
    as the gate opened, BlockCollect's training success fell from 0.25 to 0 (docs/decisions.md#reskill-sac-residual-learner)."""
    residual_actor_from_weight: UnitFloat = 0.5
    """The residual's actor and temperature start learning once the gate w reaches this (its
    critics learn from the start: a critic burn-in, as residual policy learning); 0 = always."""
    residual_log_std_init: float = -2.5
    """The residual policy's initial pre-tanh log-std (std 0.08, as ``rl.residual``), mean ~0."""
    residual_fixed_std: bool = False
    """Keep the residual's std at ``residual_log_std_init`` (only its mean is learned): a learned
    std grew ~6x under the critic's gradient and wrecked the skills (docs/decisions.md#reskill-sac-residual-learner)."""


RESKILL_SAC_PARAMS = ReSkillSACParams()
"""The default of ``rl.reskill_sac`` (off-policy ReSkill, with and without its residual)."""


class ReSkillSACMethod(ReSkillMethod):
    relative_cost = 3.1  # its SAC updates: benchmarks/rl_throughput.py (docs/results.md)

    def __init__(self, name: str, uses_prior: bool, uses_residual: bool, summary: str,
                 section: str = "reskill_sac", prior: str = "flow",
                 relative_cost: float | None = None,
                 section_default: SkillSACParams | None = None):
        super().__init__(name, uses_prior, uses_residual, summary,
                         relative_cost if relative_cost is not None else self.relative_cost)
        self.sections = {**ReSkillMethod.sections,
                         section: section_default if section_default is not None else RESKILL_SAC_PARAMS}
        self.section = section
        """Its params, ``rl.<section>``: ``SkillSACParams`` (+ the residual's: ``ReSkillSACParams``)."""
        self.owned_sections = (section,)
        self.prior = prior

    def check_params(self, params):
        if (self.uses_residual and params.rl.residual.noise_correlation is not None
                and getattr(params.rl, self.section).residual_learner == "sac"):
            return [("rl.residual.noise_correlation", params.rl.residual.noise_correlation,
                     f"applies to the PPO residual only; with rl.{self.section}.residual_learner: "
                     f"sac set it to null or drop {self.name} from rl.methods")]
        return []

    def build_config(self, trial):
        from ray.rllib.algorithms.sac import SACConfig
        from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
        from ray.rllib.core.rl_module.rl_module import RLModuleSpec

        from pipeline.rl.agents import agent_is_module
        from pipeline.rl.algorithms.ppo import module_spec
        from pipeline.rl.algorithms.sac import ReSkillSAC, ReSkillSACConfig
        from pipeline.rl.envs.callbacks import make_callbacks
        from pipeline.rl.envs.connectors import one_pass_connectors
        from pipeline.rl.envs.hierarchy import (
            HIGH,
            RESIDUAL,
            ReSkillEnv,
            rllib_batch_size,
        )
        from pipeline.rl.envs.runners import ReSkillEnvRunner
        from pipeline.rl.learners.sac import (
            RESIDUAL_ACTOR_FROM_WEIGHT,
            ReSkillSACLearner,
        )
        from pipeline.rl.modules.sac import (
            FIXED_STD,
            LOG_STD_INIT,
            PRIOR_LIMIT,
            HierarchySACModule,
            SACQCatalog,
            sac_model_config,
        )

        rl, p = trial.rl, getattr(trial.rl, self.section)
        horizon = trial.skills.horizon
        task_steps = pipeline.envs.task_params(trial.env_id, trial.params.envs).max_episode_steps
        residual = self.uses_residual
        ppo_residual = residual and p.residual_learner == "ppo"
        sac_residual = residual and not ppo_residual
        episode = rllib_batch_size(task_steps, horizon, uses_residual=residual)
        # RLlib env steps per decision: H task steps + the decision itself, or one whole skill
        steps_per_decision = horizon + 1 if residual else 1
        network = sac_model_config(p, twin_q=True)
        modules = {HIGH: RLModuleSpec(module_class=HierarchySACModule, catalog_class=SACQCatalog,
                                      model_config={**network, PRIOR_LIMIT: rl.high_action_limit})}
        if ppo_residual:  # reskill's residual module, trained by its own PPO learner group
            modules[RESIDUAL] = module_spec(rl.residual)
        elif sac_residual:
            modules[RESIDUAL] = RLModuleSpec(
                module_class=HierarchySACModule, catalog_class=SACQCatalog,
                model_config={**network, LOG_STD_INIT: p.residual_log_std_init,
                              FIXED_STD: p.residual_fixed_std})
        config = (
            (ReSkillSACConfig if ppo_residual else SACConfig)(algo_class=ReSkillSAC)
            # RLlib maps each level's u in [-1, 1] to its action bounds (g = limit * u).
            .environment(ReSkillEnv, env_config=self.env_config(trial),
                         normalize_actions=True, clip_actions=False)
            .env_runners(env_runner_cls=ReSkillEnvRunner, num_env_runners=rl.num_env_runners,
                         num_envs_per_env_runner=rl.num_envs_per_env_runner,
                         batch_mode="complete_episodes", rollout_fragment_length=episode)
            .multi_agent(policies=list(modules), policy_mapping_fn=agent_is_module)
            .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs=modules))
            .training(
                actor_lr=p.actor_lr, critic_lr=p.critic_lr, alpha_lr=p.alpha_lr, gamma=p.gamma,
                tau=p.tau, n_step=1, train_batch_size_per_learner=p.batch_size,
                # replayed / sampled RLlib env steps
                training_intensity=p.batch_size * p.updates_per_decision / steps_per_decision,
                num_steps_sampled_before_learning_starts=math.ceil(
                    p.learning_starts * steps_per_decision / horizon),
                replay_buffer_config={"type": "MultiAgentEpisodeReplayBuffer",
                                      "capacity": p.buffer_size},
            )
            .reporting(min_sample_timesteps_per_iteration=rllib_batch_size(
                           rl.task_steps_per_iteration, horizon, uses_residual=residual),
                       min_time_s_per_iteration=0, metrics_num_episodes_for_smoothing=100)
            .learners(learner_class=ReSkillSACLearner,
                      learner_config_dict={RESIDUAL_ACTOR_FROM_WEIGHT:
                                           p.residual_actor_from_weight if sac_residual else 0.0})
            .callbacks(make_callbacks(rl.gate if residual else None, success_window=100))
            .debugging(seed=trial.seed)
        )
        overrides = {HIGH: {"target_entropy": -p.target_divergence,
                            "initial_alpha": p.high_initial_alpha}}
        if sac_residual:
            overrides[RESIDUAL] = {"target_entropy": ("auto" if p.residual_target_entropy is None
                                                      else p.residual_target_entropy),
                                   "initial_alpha": p.residual_initial_alpha}
        config.algorithm_config_overrides_per_module = overrides
        if ppo_residual:
            config.residual_ppo = residual_ppo_config(trial)
        return one_pass_connectors(config, raw_agents=config.residual_ppo.policies
                                   if ppo_residual else ())

    def trial_params(self, params, task: str) -> dict[str, Any]:
        rl = params.rl
        own = {self.section: getattr(rl, self.section).model_dump(mode="json"),
               "high_action_limit": rl.high_action_limit, "uses_residual": self.uses_residual,
               "prior": self.prior}
        if self.uses_residual:
            own["gate"] = rl.gate.model_dump(mode="json")
            if getattr(rl, self.section).residual_learner == "ppo":
                own["residual"] = rl.residual.model_dump(mode="json")
        else:  # no residual, no residual learner: its trials keep their fingerprints
            own[self.section].pop("residual_learner", None)
        return own

    def act_batch(self, module, obs, stochastic: bool, streams: list | None = None):
        # A SAC module acts in u in [-1, 1]; the env takes the level's own bounds, as RLlib's
        # env runners map it with normalize_actions. A PPO residual acts as in reskill: its
        # sampled da as it is (pipeline.rl.algorithms.sac.NormalizeSquashedActions).
        from ray.rllib.utils.spaces.space_utils import unsquash_action

        from pipeline.rl.modules.sac import HierarchySACModule

        action = super().act_batch(module, obs, stochastic, streams)
        if not isinstance(module, HierarchySACModule):
            return action
        return unsquash_action(action, module.action_space)


RESKILL_SAC = register(ReSkillSACMethod(
    "reskill_sac", uses_prior=True, uses_residual=True,
    summary="skill prior + residual: high level off-policy (SAC, KL to the prior), residual PPO"))
RESKILL_SAC_NO_RESIDUAL = register(ReSkillSACMethod(
    "reskill_sac_no_residual", uses_prior=True, uses_residual=False,
    summary="skill prior, high level off-policy (SAC, KL to the prior), decoded actions as they are"))
