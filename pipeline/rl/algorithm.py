"""One ReSkill trial as an RLlib PPO configuration: two agents, two modules, per-level settings.

``build_ppo_config`` is the single place where params become RLlib settings; the sweep
(``pipeline.rl.sweep``) runs it per method and seed.
"""

from __future__ import annotations

import math
import tempfile
from typing import Any

from ray.rllib.algorithms.ppo import PPO, PPOConfig
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec

from pipeline.rl.callbacks import make_callbacks
from pipeline.rl.env_runner import ReSkillEnvRunner
from pipeline.rl.gate import residual_weight
from pipeline.rl.hierarchy import HIGH, RESIDUAL, ReSkillEnv
from pipeline.rl.learner import MINIBATCH_SIZE, NUM_EPOCHS, VALUE_LR, TwoRatePPOLearner
from pipeline.rl.methods import get_method
from pipeline.rl.modules import GaussianPolicyModule


class ReSkillPPO(PPO):
    """RLlib's PPO, with its log dir in the system temp dir when no Tune storage is given.

    An Algorithm built outside Tune's own trainable wrapper (as in our Tune function trials and
    in tests) otherwise creates a dir under a hard-coded ``~/ray_results``
    (``ray.train.constants.DEFAULT_STORAGE_PATH``); we write nothing outside the repo and temp.
    """

    def _setup_logdir(self):
        if self._storage:
            return super()._setup_logdir()
        self._logdir = tempfile.mkdtemp(prefix="reskill-rllib-")


def module_spec(level) -> RLModuleSpec:
    """The RLModule of one level (``rl.high`` or ``rl.residual``)."""
    return RLModuleSpec(
        module_class=GaussianPolicyModule,
        model_config={
            "hidden": list(level.hidden),
            "log_std_init": level.log_std_init,
            "mean_init_scale": level.mean_init_scale,
        },
    )


def learner_settings(level) -> dict[str, Any]:
    """``learner_config_dict`` of one level for ``TwoRatePPOLearner``."""
    return {VALUE_LR: level.vf_lr, MINIBATCH_SIZE: level.minibatch_size,
            NUM_EPOCHS: level.num_epochs}


def _loss_settings(level) -> dict[str, Any]:
    return {
        "lr": level.lr,
        "clip_param": level.clip_param,
        "gamma": level.gamma,
        "lambda_": level.gae_lambda,
        "entropy_coeff": level.entropy_coeff,
        "vf_loss_coeff": level.vf_loss_coeff,
        "vf_clip_param": math.inf if level.vf_clip_param is None else level.vf_clip_param,
        "kl_coeff": level.kl_coeff,
        "kl_target": level.kl_target,
    }


def env_config(params, task: str, method: str, seed: int, skills_blob: dict) -> dict[str, Any]:
    rl = params.rl
    return {
        "task": rl.tasks[task].env,
        "envs_params": params.envs.model_dump(),
        "method": method,
        "skills": skills_blob,
        "high_action_limit": rl.high_action_limit,
        "normalize_observations": rl.normalize_observations,
        "time_aware": rl.time_aware,
        "seed": seed,
        "residual_weight": residual_weight(0, rl.gate.centre, rl.gate.growth, rl.gate.from_zero),
    }


def rllib_batch_size(task_steps: int, horizon: int, uses_residual: bool) -> int:
    """RLlib env steps that hold ``task_steps`` task steps.

    With a residual, every task step is a multi-agent step and each skill adds one high-level
    decision step; without one, a multi-agent step is a whole skill of ``horizon`` task steps.
    """
    decisions = math.ceil(task_steps / horizon)
    return task_steps + decisions if uses_residual else decisions


def build_ppo_config(params, task: str, method: str, seed: int, skills_blob: dict) -> PPOConfig:
    """The PPO configuration of one trial (task x method x seed)."""
    rl = params.rl
    uses_residual = get_method(method).uses_residual
    horizon = int(skills_blob["config"]["horizon"])
    batch = rllib_batch_size(rl.task_steps_per_iteration, horizon, uses_residual)
    agents = [HIGH, RESIDUAL] if uses_residual else [HIGH]
    levels = {HIGH: rl.high, RESIDUAL: rl.residual}
    config = (
        PPOConfig(algo_class=ReSkillPPO)
        # Raw Gaussian actions reach the env, which clips them: RLlib's action normalisation
        # would squash g into [-1, 1] and rescale it, distorting the prior's N(0, I) base space.
        .environment(
            ReSkillEnv,
            env_config=env_config(params, task, method, seed, skills_blob),
            normalize_actions=False,
            clip_actions=False,
        )
        .env_runners(
            env_runner_cls=ReSkillEnvRunner,
            num_env_runners=rl.num_env_runners,
            num_envs_per_env_runner=rl.num_envs_per_env_runner,
            rollout_fragment_length="auto",
        )
        .multi_agent(policies=set(agents), policy_mapping_fn=_agent_is_module)
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(
                rl_module_specs={agent: module_spec(levels[agent]) for agent in agents}
            )
        )
        .training(
            train_batch_size_per_learner=batch,
            # Each level's own size applies (pipeline.rl.learner); RLlib checks this one.
            minibatch_size=min(max(levels[a].minibatch_size for a in agents), batch),
            num_epochs=max(levels[a].num_epochs for a in agents),
            **_loss_settings(rl.high),
        )
        .learners(learner_class=TwoRatePPOLearner, learner_config_dict=learner_settings(rl.high))
        .callbacks(make_callbacks(rl.gate, success_window=100))
        .debugging(seed=seed)
        .reporting(metrics_num_episodes_for_smoothing=100)
    )
    # Per-level PPO and learner settings: RLlib applies these over the shared ones per module.
    config.algorithm_config_overrides_per_module = {
        agent: {**_loss_settings(levels[agent]),
                "learner_config_dict": learner_settings(levels[agent])}
        for agent in agents
    }
    return config


def _agent_is_module(agent_id, episode, **kwargs):
    return agent_id
