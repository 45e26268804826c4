"""HAC (Levy et al. 2019) with two levels on any downstream task: the low level's module and the
Algorithm (method ``hac``, ``pipeline.rl.methods.hac``; the env: ``pipeline.rl.envs.hac_env``).

HAC is the paper's hierarchy without any prior: a high level proposes a subgoal, where the
gripper and the task object should be (6-D, world coordinates), and a goal-conditioned low level
acts on the task for at most H steps to reach it. Both levels learn off-policy from relabelled
transitions (``pipeline.rl.replay.hindsight``):

- hindsight actions: the high level's transition carries the subgoal the low level *reached*,
  not the one proposed, so the high level learns from a low level that is still poor;
- hindsight goals: each level's transitions are also stored with goals it did reach later (HER);
- subgoal tests: with ``subgoal_test_rate`` an attempt is a test, the low level acts without
  noise, and a missed subgoal gives the high level a terminal penalty transition.

Both levels are RLlib SAC modules (RLlib has no DDPG on its new stack; HAC's paper uses DDPG),
trained by one SAC learner group on batches of the relabelled transitions. What departs from
HAC's paper and code is listed in docs/baselines.md.
"""

from __future__ import annotations

import torch
from ray.rllib.algorithms.sac import SACConfig
from ray.rllib.core.columns import Columns

from pipeline.rl.agents import HIGH, LOW  # noqa: F401  (HAC's agent ids)
from pipeline.rl.algorithms.sac import ReSkillSAC
from pipeline.rl.envs.hac_env import HACEnv, SubgoalSpace  # noqa: F401  (HAC's env, for its users)
from pipeline.rl.modules.sac import HierarchySACModule
from pipeline.rl.replay.hindsight import HindsightReplayBuffer

DETERMINISTIC_LOG_STD = -20.0
"""The low level's pre-tanh log-std in a subgoal test: its noise vanishes (HAC tests without it)."""


class HACLowModule(HierarchySACModule):
    """The low level: RLlib's SAC module whose last input, the subgoal-test flag, changes only
    its exploration. In a test the flagged rows act at their squashed mean (the noise's log-std
    set to ``DETERMINISTIC_LOG_STD``); the policy's input weights of the flag are zero and stay
    zero (the gradient to them is masked), so its outputs are the same with and without it."""

    def setup(self):
        super().setup()
        # The policy's input is the observation itself; the Q-networks never see a flag of 1
        # (stored transitions have 0) and do not act, so only the policy's weights matter.
        first = next(m for m in self.pi_encoder.modules() if isinstance(m, torch.nn.Linear))
        flag = self.observation_space.shape[0] - 1
        with torch.no_grad():
            first.weight[:, flag] = 0.0
        mask = torch.ones_like(first.weight)
        mask[:, flag] = 0.0
        first.weight.register_hook(lambda grad: grad * mask)

    def _forward_exploration(self, batch, **kwargs):
        out = super()._forward_exploration(batch, **kwargs)
        testing = batch[Columns.OBS][..., -1] > 0.5
        if bool(testing.any()):
            mean, log_std = out[Columns.ACTION_DIST_INPUTS].chunk(2, dim=-1)
            log_std = torch.where(testing[..., None], torch.full_like(log_std, DETERMINISTIC_LOG_STD),
                                  log_std)
            out[Columns.ACTION_DIST_INPUTS] = torch.cat([mean, log_std], dim=-1)
        return out


class HACConfig(SACConfig):
    """RLlib's SAC config, plus ``hindsight``: the relabelling settings of the replay
    (``pipeline.rl.methods.hac.HACMethod.hindsight_config``)."""

    def __init__(self, algo_class=None):
        super().__init__(algo_class=algo_class)
        self.hindsight: dict | None = None


class HAC(ReSkillSAC):
    """RLlib's SAC (``ReSkillSAC``: its seeded replay) over ``HACEnv``, its replay buffer the
    relabelling one (``pipeline.rl.replay.hindsight.HindsightReplayBuffer``, configured from
    ``config.hindsight``): RLlib's SAC training step runs as it is, sampling whole episodes into
    the buffer, which turns them into relabelled transitions, and training both levels on
    batches of them."""

    def setup(self, config) -> None:
        super().setup(config)
        buffer = self.local_replay_buffer
        # as ReSkillSAC.setup: RLlib 2.60's SACConfig refuses a buffer class by name
        buffer.__class__ = HindsightReplayBuffer
        buffer.configure(**self.config.hindsight)
