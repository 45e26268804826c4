"""``ppo``: RLlib's PPO on the bare task, one action per step (the paper's flat PPO baseline).

The same PPO learner and policy network as one level of the hierarchy (separate policy and
value MLPs, two learning rates, per-module minibatches and GAE: ``pipeline.rl.learners.ppo``), the
same inputs (normalised by the task's skill model statistics when ``rl.normalize_observations``,
time-aware when ``rl.time_aware``), the same task-step budget and sparse reward; no skills.
Its params: ``rl.ppo`` (a ``PPOLevelParams`` section, SpinningUp's settings by default).
"""

from __future__ import annotations

from typing import Any

from pipeline.rl.algorithms.ppo_params import PPOLevelParams
from pipeline.rl.methods.base import register
from pipeline.rl.methods.flat import FlatTaskMethod


class FlatPPO(FlatTaskMethod):
    name = "ppo"
    summary = "flat PPO on the bare task (no skills)"
    owned_sections = ("ppo",)
    relative_cost = 0.8
    sections = {"ppo": PPOLevelParams(log_std_init=-0.5)}
    # SpinningUp's settings, log-std -0.5 as the reference code's Gaussian policies

    def build_config(self, trial):
        return build_flat_ppo_config(trial, trial.rl.ppo, self.env_config(trial))

    def trial_params(self, params, task: str) -> dict[str, Any]:
        return {"ppo": params.rl.ppo.model_dump(mode="json")}


def build_flat_ppo_config(trial, level, flat_env_config: dict, init_policy: dict | None = None):
    """PPO on the bare task (``FlatTaskEnv``) with one level's settings (``rl.ppo``): the same
    module, learner and loss settings as a level of the hierarchy, one action per task step;
    ``init_policy``: the mean network's starting weights (``bc_finetune``)."""
    # RLlib and the env's modules: imported here, where a trial is built, not by pipeline.config
    from ray.rllib.algorithms.ppo import PPOConfig

    from pipeline.rl.algorithms.ppo import (
        ReSkillPPO,
        learner_settings,
        loss_settings,
        module_spec,
    )
    from pipeline.rl.envs.callbacks import make_callbacks
    from pipeline.rl.envs.connectors import one_pass_connectors
    from pipeline.rl.envs.runners import FlatEnvRunner
    from pipeline.rl.envs.task_env import FlatTaskEnv
    from pipeline.rl.learners.ppo import TwoRatePPOLearner

    rl = trial.rl
    batch = rl.task_steps_per_iteration
    return one_pass_connectors(
        PPOConfig(algo_class=ReSkillPPO)
        .environment(FlatTaskEnv, env_config=flat_env_config, normalize_actions=False,
                     clip_actions=True)
        .env_runners(env_runner_cls=FlatEnvRunner, num_env_runners=rl.num_env_runners,
                     num_envs_per_env_runner=rl.num_envs_per_env_runner,
                     rollout_fragment_length="auto")
        .rl_module(rl_module_spec=module_spec(level, init_policy))
        .training(train_batch_size_per_learner=batch,
                  minibatch_size=min(level.minibatch_size, batch), num_epochs=level.num_epochs,
                  **loss_settings(level))
        .learners(learner_class=TwoRatePPOLearner, learner_config_dict=learner_settings(level))
        .callbacks(make_callbacks(None, success_window=100))
        .debugging(seed=trial.seed)
        .reporting(metrics_num_episodes_for_smoothing=100)
    )


PPO = register(FlatPPO())
