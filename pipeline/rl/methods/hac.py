"""``hac``: the HAC baseline (Levy et al. 2019), the paper's hierarchy without any prior.

Two goal-conditioned levels trained off-policy: the high level proposes where the gripper and
the task object should be (a 6-D subgoal) every attempt, the low level acts on the task for at
most H steps to get there; hindsight actions, hindsight goals and subgoal tests relabel their
transitions (``pipeline.rl.algorithms.hac``, ``pipeline.rl.replay.hindsight``). Both levels are RLlib SAC
modules in one learner group. Its params: ``rl.hac``. It uses no skill model; the task's skill
model file provides only the input normalisation, as for the flat baselines.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import Field

import pipeline.envs
from pipeline.rl.methods.base import Method, register
from pipeline.rl.methods.sac import sac_training
from pipeline.sections import (
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    Section,
    UnitFloat,
)


class HACParams(Section):
    """HAC (Levy et al. 2019), two levels (method ``hac``, ``pipeline.rl.algorithms.hac``): both levels SAC
    (RLlib has no DDPG on its new stack; HAC's paper uses DDPG), trained on relabelled
    transitions (``pipeline.rl.replay.hindsight``). HAC's own settings (../shared/REFERENCE.md) where
    this budget allows; the departures are listed in docs/baselines.md."""

    horizon: PositiveInt = 10
    """H: the low level's steps per subgoal at most (as the skills' H)."""
    subgoal_range: list[PositiveFloat] = Field(default=[0.3, 0.3, 0.25], min_length=3, max_length=3)
    """Half-range (x, y, z, m) of the subgoal box around the gripper's start position, for the
    gripper's and the object's part of a subgoal alike."""
    subgoal_threshold: PositiveFloat = 0.05
    """A subgoal is reached when the gripper and the object are each within this (m) of theirs."""
    subgoal_test_rate: UnitFloat = 0.3
    """Share of attempts that test their subgoal (the low level acts without noise; HAC: 0.3);
    evaluation episodes test none."""
    test_penalty: PositiveFloat = 10.0
    """A missed test subgoal's terminal reward is minus this (HAC: -H)."""
    her_goals: NonNegativeInt = 3
    """Hindsight goal copies per transition and level (HAC: 3, the attempt's last state among them)."""
    actor_lr: PositiveFloat = 1e-3
    """HAC: 1e-3 for actor and critic."""
    critic_lr: PositiveFloat = 1e-3
    alpha_lr: PositiveFloat = 3e-4
    initial_alpha: PositiveFloat = 0.1
    gamma: UnitFloat = 0.98
    """Per RLlib step of a level: per attempt (high), per task step (low); HAC: 0.98."""
    tau: PositiveFloat = 5e-3
    """Target networks' Polyak rate (HAC has none, its Q bounded by a sigmoid instead)."""
    batch_size: PositiveInt = 256
    """Transitions per level per update (HAC: 1024)."""
    hidden: list[PositiveInt] = Field(default=[64, 64, 64], min_length=1)
    """ReLU MLPs of each level's policy and Q-functions (HAC: 3 x 64)."""
    q_network: Literal["concat", "multi_stream"] = "concat"
    """Each level's Q-functions: ``concat``, one MLP on [s, a] (HAC's critic, the SAC paper's);
    ``multi_stream``, RLlib 2.60's default (as ``rl.sac.q_network``,
    docs/decisions.md#sac-q-network)."""
    buffer_size: PositiveInt = 300_000
    """Transitions kept per level (relabelled copies included)."""
    learning_starts: NonNegativeInt = 1_000
    """RLlib env steps (low-level steps and high-level decisions) before the first update."""
    updates_per_step: PositiveFloat = 0.1
    """SAC updates (each trains both levels on one batch each) per RLlib env step (HAC: 40 per
    level after each episode, ~0.36 per step at 100-step episodes, params/paper.yaml). 0.25
    learned nothing on any task at 60k steps and cost ~2.4x the trial time of 0.1
    (docs/baselines.md), so the default scale takes 0.1 for the make run's budget."""


class HACMethod(Method):
    name = "hac"
    summary = "HAC: two goal-conditioned SAC levels (subgoals: gripper and object positions), no prior"
    owned_sections = ("hac",)
    sections = {"hac": HACParams()}
    relative_cost = 2.7

    def env_config(self, trial) -> dict[str, Any]:
        from pipeline.rl.envs.spec import HACEnvSpec
        from pipeline.rl.envs.task_env import task_env_spec

        p = trial.rl.hac
        return HACEnvSpec(**task_env_spec(trial).to_config(),
                          horizon=p.horizon, subgoal_range=list(p.subgoal_range),
                          subgoal_threshold=p.subgoal_threshold,
                          subgoal_test_rate=p.subgoal_test_rate).to_config()

    def make_env(self, env_config: dict[str, Any]):
        # evaluation's env: no subgoal is tested there (the low level acts as the episode asks)
        from pipeline.rl.envs.hac_env import HACEnv

        return HACEnv({**env_config, "subgoal_test_rate": 0.0})

    def hindsight_config(self, trial, env_config: dict[str, Any]) -> dict[str, Any]:
        """The relabelling settings of ``pipeline.rl.replay.hindsight.HindsightReplayBuffer``."""

        from pipeline.rl.envs.hac_env import HACEnv
        from pipeline.rl.envs.spec import HACEnvSpec

        p, env_id = trial.rl.hac, trial.env_id
        env = HACEnv(env_config)  # the subgoal box is centred on the task's own gripper start
        space = env.space.to_config()
        env.close()
        goal = pipeline.envs.layout(env_id)["goal"]
        spec = HACEnvSpec.from_config(env_config)
        if spec.normalize_observations:
            mean = np.asarray(spec.obs_mean)[goal]
            std = np.asarray(spec.obs_std)[goal]
        else:
            mean, std = np.zeros(goal.stop - goal.start), np.ones(goal.stop - goal.start)
        return {"space": space, "her_goals": p.her_goals, "test_penalty": p.test_penalty,
                "goal": [goal.start, goal.stop], "goal_mean": [float(x) for x in mean],
                "goal_std": [float(x) for x in std],
                "distance_threshold": pipeline.envs.task_params(env_id, trial.params.envs).distance_threshold,
                "capacity": p.buffer_size}

    def build_config(self, trial):
        from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
        from ray.rllib.core.rl_module.rl_module import RLModuleSpec

        from pipeline.rl.agents import HIGH, LOW, agent_is_module
        from pipeline.rl.algorithms.hac import HAC, HACConfig, HACLowModule
        from pipeline.rl.envs.callbacks import make_callbacks
        from pipeline.rl.envs.connectors import one_pass_connectors
        from pipeline.rl.envs.hac_env import HACEnv
        from pipeline.rl.envs.runners import ReSkillEnvRunner
        from pipeline.rl.learners.sac import ReSkillSACLearner
        from pipeline.rl.modules.sac import (
            HierarchySACModule,
            SACQCatalog,
            sac_model_config,
        )

        rl, p = trial.rl, trial.rl.hac
        env_config = self.env_config(trial)
        task_steps = pipeline.envs.task_params(trial.env_id, trial.params.envs).max_episode_steps
        network = sac_model_config(p, twin_q=True)
        modules = {HIGH: RLModuleSpec(module_class=HierarchySACModule, catalog_class=SACQCatalog,
                                      model_config=network),
                   LOW: RLModuleSpec(module_class=HACLowModule, catalog_class=SACQCatalog,
                                     model_config=network)}
        config = (
            HACConfig(algo_class=HAC)
            # both levels act in [-1, 1], the env's own bounds: RLlib's mapping is the identity
            .environment(HACEnv, env_config=env_config, normalize_actions=True, clip_actions=False)
            # Whole episodes: the relabelling reads an attempt's end and later ones. An episode
            # holds at least its task steps + one decision per H of them in RLlib steps.
            .env_runners(env_runner_cls=ReSkillEnvRunner, num_env_runners=rl.num_env_runners,
                         num_envs_per_env_runner=rl.num_envs_per_env_runner,
                         batch_mode="complete_episodes",
                         rollout_fragment_length=task_steps + math.ceil(task_steps / p.horizon))
            .multi_agent(policies=[HIGH, LOW], policy_mapping_fn=agent_is_module)
            .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs=modules))
            .training(**sac_training(p, "MultiAgentEpisodeReplayBuffer"))
            .reporting(min_sample_timesteps_per_iteration=rl.task_steps_per_iteration,
                       min_time_s_per_iteration=0, metrics_num_episodes_for_smoothing=100)
            .learners(learner_class=ReSkillSACLearner)
            .callbacks(make_callbacks(None, success_window=100))
            .debugging(seed=trial.seed)
        )
        config.hindsight = self.hindsight_config(trial, env_config)
        return one_pass_connectors(config)

    def trial_params(self, params, task: str) -> dict[str, Any]:
        return {"hac": params.rl.hac.model_dump(mode="json")}


HAC = register(HACMethod())
