"""``sac``: RLlib's SAC (new API stack) on the bare task, one action per step (the paper's flat SAC
baseline).

The env is the flat methods' ``FlatTaskEnv`` (task steps counted, inputs normalised as for
every method); RLlib's default SAC module (twin Q, squashed Gaussian policy, learned
temperature), its Q-functions one MLP on [s, a] as in the SAC paper (``rl.sac.q_network``;
RLlib's own multi-stream Q costs ~1.9x the trial time, ``pipeline.rl.modules.sac.SACQCatalog``).
Its params: ``rl.sac``. One SAC update per env step runs at ~10-16 env steps/s
on a 2-core machine (STACK.md), so ``rl.sac.updates_per_step`` sets RLlib's
``training_intensity`` (replayed / sampled steps = batch size x updates per step): the budget
in task steps stays that of every other method, the number of updates is what it buys.

Deterministic actions are the squashed mean, tanh(mu): RLlib's ``to_deterministic()`` of the
squashed Gaussian returns the pre-tanh mean, which the env would then clip (STACK.md).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from pipeline.rl.methods.base import register
from pipeline.rl.methods.flat import FlatTaskMethod
from pipeline.sections import (
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    Section,
    UnitFloat,
)


class SACParams(Section):
    """The flat SAC baseline (method ``sac``); RLlib's SAC on the new API stack."""

    actor_lr: PositiveFloat = 3e-4
    """SAC paper (Haarnoja et al. 2018) 3e-4 for all three; RLlib's default actor lr: 3e-5."""
    critic_lr: PositiveFloat = 3e-4
    alpha_lr: PositiveFloat = 3e-4
    gamma: UnitFloat = 0.99
    tau: PositiveFloat = 5e-3
    initial_alpha: PositiveFloat = 1.0
    batch_size: PositiveInt = 256
    hidden: list[PositiveInt] = Field(default=[256, 256], min_length=1)
    """ReLU MLPs of the policy and both Q-functions."""
    q_network: Literal["concat", "multi_stream"] = "concat"
    """The Q-functions' input: ``concat``, one MLP on [s, a] (the SAC paper's); ``multi_stream``,
    RLlib 2.60's default (s and a through their own MLPs, then a dense tanh fusion network
    [256, 256]: ~9x the multiply-adds, ~1.9x the trial time here, docs/decisions.md#sac-q-network)."""
    buffer_size: PositiveInt = 1_000_000
    learning_starts: NonNegativeInt = 1_500
    """Env steps sampled before the first update (RLlib's default)."""
    updates_per_step: PositiveFloat = 0.05
    """SAC updates per env step (RLlib's ``training_intensity`` = batch_size x this). 1 is the
    SAC paper's; at ~10-16 env steps/s on 2 cores it would not fit the default budget."""
    rollout_fragment_length: PositiveInt = 25
    """Env steps per sub-env between two rounds of updates. RLlib's SAC default, 1, pays an
    iteration's fixed overhead every num_envs steps (the throughput cap, benchmarks/
    rl_throughput.py); the update-to-data ratio is set by updates_per_step either way."""


class FlatSAC(FlatTaskMethod):
    name = "sac"
    summary = "flat SAC on the bare task (no skills)"
    owned_sections = ("sac",)
    sections = {"sac": SACParams()}
    relative_cost = 2.2
    normalize_actions = False
    """The task's actions are [-1, 1], the squashed Gaussian's own range; a subclass whose env
    has other bounds sets True and RLlib maps [-1, 1] onto them (``act`` does the same)."""

    def section(self, params):
        """This method's params (``rl.sac``)."""
        return params.rl.sac

    def build_config(self, trial):
        from ray.rllib.algorithms.sac import SACConfig
        from ray.rllib.algorithms.sac.torch.default_sac_torch_rl_module import (
            DefaultSACTorchRLModule,
        )
        from ray.rllib.core.rl_module.rl_module import RLModuleSpec

        from pipeline.rl.algorithms.sac import ReSkillSAC
        from pipeline.rl.envs.callbacks import make_callbacks
        from pipeline.rl.envs.connectors import one_pass_connectors
        from pipeline.rl.envs.runners import FlatEnvRunner
        from pipeline.rl.envs.task_env import FlatTaskEnv
        from pipeline.rl.learners.sac import FiniteSACLearner
        from pipeline.rl.modules.sac import SACQCatalog, sac_model_config

        rl, p = trial.rl, self.section(trial.params)
        hidden = sac_model_config(p)
        return one_pass_connectors(
            SACConfig(algo_class=ReSkillSAC)
            .environment(FlatTaskEnv, env_config=self.env_config(trial),
                         normalize_actions=self.normalize_actions, clip_actions=False)
            .env_runners(env_runner_cls=FlatEnvRunner, num_env_runners=rl.num_env_runners,
                         num_envs_per_env_runner=rl.num_envs_per_env_runner,
                         rollout_fragment_length=p.rollout_fragment_length)
            .rl_module(rl_module_spec=RLModuleSpec(module_class=DefaultSACTorchRLModule,
                                                   catalog_class=SACQCatalog, model_config=hidden))
            .learners(learner_class=FiniteSACLearner)
            .training(**sac_training(p, "EpisodeReplayBuffer"))
            # An iteration is rl.task_steps_per_iteration task steps, as for every method (the
            # sweep checkpoints and evaluates every rl.checkpoint_every iterations).
            .reporting(min_sample_timesteps_per_iteration=rl.task_steps_per_iteration,
                       min_time_s_per_iteration=0, metrics_num_episodes_for_smoothing=100)
            .callbacks(make_callbacks(None, success_window=100))
            .debugging(seed=trial.seed)
        )

    def trial_params(self, params, task: str) -> dict[str, Any]:
        return {self.owned_sections[0]: self.section(params).model_dump(mode="json")}

    def act_batch(self, module, obs, stochastic: bool, streams: list | None = None):
        if stochastic:
            action = super().act_batch(module, obs, stochastic, streams)
        else:
            import torch
            from ray.rllib.core.columns import Columns

            with torch.no_grad():
                out = module.forward_inference(
                    {Columns.OBS: torch.as_tensor(obs, dtype=torch.float32)})
                mean, _ = out[Columns.ACTION_DIST_INPUTS].chunk(2, dim=-1)
                action = torch.tanh(mean).numpy()  # in [-1, 1], the task's own actions
        if not self.normalize_actions:
            return action
        from ray.rllib.utils.spaces.space_utils import unsquash_action

        return unsquash_action(action, module.action_space)


def sac_training(p, buffer: str) -> dict[str, Any]:
    """RLlib's SAC ``training()`` settings from a section with SAC's fields (``rl.sac``,
    ``rl.parrot``, ``rl.hac``): one update per ``1 / updates_per_step`` sampled RLlib steps,
    ``buffer`` the replay buffer's RLlib type."""
    return dict(actor_lr=p.actor_lr, critic_lr=p.critic_lr, alpha_lr=p.alpha_lr, gamma=p.gamma,
                tau=p.tau, initial_alpha=p.initial_alpha, target_entropy="auto", n_step=1,
                train_batch_size_per_learner=p.batch_size,
                training_intensity=p.batch_size * p.updates_per_step,
                num_steps_sampled_before_learning_starts=p.learning_starts,
                replay_buffer_config={"type": buffer, "capacity": p.buffer_size})


SAC = register(FlatSAC())
