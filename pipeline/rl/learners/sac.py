"""SAC learners of the off-policy methods: RLlib's SAC learner refusing non-finite losses, with
its per-update costs cut, and the two-level learner of ``reskill_sac`` / ``spirl`` / ``hac``.

The residual's burn-in. While the gate w is small the residual's actions barely change the
outcome, its Q is flat in them and its actor drifts (its noise grew from std 0.08 to ~0.4 and
BlockCollect's training success fell to 0 as w opened; docs/decisions.md#reskill-sac-residual-learner). As residual policy
learning does (Silver et al. 2018: critic burn-in), ``ReSkillSACLearner`` trains only the
residual's critics until w reaches ``learner_config_dict["residual_actor_from_weight"]``; the
callbacks send it w after every iteration.

The order of the modules. RLlib's ``MultiAgentEpisodeReplayBuffer`` draws every module's transitions from
one generator, visiting the modules in the order of a set of their ids; a set of strings
iterates in the order of their hashes, which Python salts per process, so the same trial seed
replayed different batches from process to process, and its SAC learner samples the modules'
actions in the order of a batch built the same way. ``SortedModuleReplayBuffer`` and
``ReSkillSACLearner`` visit them in sorted order; the buffer samples each module's transitions
as RLlib does, faster (``pipeline.rl.replay.episodes.FastMultiAgentEpisodeReplayBuffer``).
"""

from __future__ import annotations

import torch
from ray.rllib.algorithms.dqn.dqn_learner import DQNLearner
from ray.rllib.algorithms.sac.torch.sac_torch_learner import SACTorchLearner
from ray.rllib.core import ALL_MODULES
from ray.rllib.core.rl_module.apis import TargetNetworkAPI
from ray.rllib.utils.metrics import (
    LAST_TARGET_UPDATE_TS,
    NUM_ENV_STEPS_SAMPLED_LIFETIME,
    NUM_TARGET_UPDATES,
)

from pipeline.rl.envs.hierarchy import RESIDUAL
from pipeline.rl.learners.faults import FiniteLossLearner, OneCheckGradients
from pipeline.rl.modules.sac import FIXED_STD, LOG_STD_INIT, HierarchySACModule  # noqa
from pipeline.rl.replay.episodes import one_step_train_batch
from pipeline.rl.rllib_overrides import check_rllib

check_rllib()  # this module overrides private RLlib methods: fail on an unchecked Ray


RESIDUAL_ACTOR_FROM_WEIGHT = "residual_actor_from_weight"

BURN_IN_OPTIMIZERS = ("policy", "alpha")
"""Optimizers of the residual that wait for the gate (its critics train from the start)."""

class FiniteSACLearner(FiniteLossLearner, OneCheckGradients, SACTorchLearner):
    """RLlib's SAC learner, refusing a non-finite loss (``pipeline.rl.learners.faults``), with three of
    its per-update costs cut, each doing what RLlib's code does (the same batches, gradients,
    optimizer steps and target weights, bit for bit; ``tests/test_rl_replay.py``):

    - The fast buffers' batches (``pipeline.rl.replay.episodes.FastEpisodeReplayBuffer``, and the
      multi-agent one of ``reskill_sac`` and ``spirl``) come with their numpy columns; RLlib's
      learner connector would take ~15-30 ms to gather the same from 256 one-step episodes
      (``pipeline.rl.replay.episodes.one_step_train_batch``).
    - RLlib's ``apply_gradients`` checks each of the ~40 gradients for nan/inf one tensor at a
      time, twice (~16 ms an update for SAC's 1.4M parameters here); ``OneCheckGradients``.
    - Its Polyak update of the target networks builds a new state dict and copies it in; here
      the same products and sum are taken in place.
    """

    def _make_batch_if_necessary(self, training_data):
        batch = one_step_train_batch(self, training_data)
        return batch if batch is not None else super()._make_batch_if_necessary(training_data)

    def after_gradient_based_update(self, *, timesteps) -> None:
        # DQNLearner's (Ray 2.60), the Polyak update in place (polyak_update)
        super(DQNLearner, self).after_gradient_based_update(timesteps=timesteps)
        timestep = timesteps.get(NUM_ENV_STEPS_SAMPLED_LIFETIME, 0)
        for module_id, module in self.module._rl_modules.items():
            config = self.config.get_config_for_module(module_id)
            if (timestep - self.last_update_ts_by_mid[module_id]
                    >= config.target_network_update_freq
                    and isinstance(module.unwrapped(), TargetNetworkAPI)):
                for main_net, target_net in module.unwrapped().get_target_network_pairs():
                    polyak_update(main_net, target_net, config.tau)
                self.metrics.log_value((module_id, NUM_TARGET_UPDATES), 1, reduce="lifetime_sum")
                self.last_update_ts_by_mid[module_id] = timestep
                self.metrics.log_value((module_id, LAST_TARGET_UPDATE_TS), timestep, reduce="max")

def polyak_update(main_net: torch.nn.Module, target_net: torch.nn.Module, tau: float) -> None:
    """RLlib's ``update_target_network``: target = tau * main + (1 - tau) * target, the same
    float32 products and sum, written into the target's tensors instead of a new state dict."""
    main = main_net.state_dict()
    with torch.no_grad():
        for name, target in target_net.state_dict().items():
            update = tau * main[name]
            target.mul_(1 - tau).add_(update)

class ReSkillSACLearner(FiniteSACLearner):
    """RLlib's SAC learner; the ``residual`` module's actor and temperature wait for the gate.

    It holds only the SAC modules (those with target networks): a PPO residual
    (``reskill_sac`` with ``residual_learner: ppo``) is in the Algorithm's module spec, for the
    env runners, but is trained by its own learner group (``pipeline.rl.algorithms.sac.ReSkillSAC``);
    RLlib's SAC learner would fail on it (``configure_optimizers``, STACK.md).
    """

    def _make_module(self):
        module = super()._make_module()
        for module_id in [m for m in module.keys() if not isinstance(module[m], TargetNetworkAPI)]:
            module.remove_module(module_id)
        return module

    def _update(self, batch, **kwargs):
        # SAC's forward pass samples each module's actions from torch's one global stream, in
        # the order of the batch's modules, which RLlib builds from a set of their ids (string
        # hashes, salted per process): in a fixed order, a seed trains the same from process
        # to process.
        return super()._update({module_id: batch[module_id] for module_id in sorted(batch)},
                               **kwargs)


    def build(self) -> None:
        super().build()
        self._residual_weight = 0.0

    def set_residual_weight(self, w: float) -> None:
        self._residual_weight = float(w)

    def _waiting(self, module_id) -> bool:
        if module_id != RESIDUAL:
            return False
        start = self.config.get_config_for_module(module_id).learner_config_dict.get(
            RESIDUAL_ACTOR_FROM_WEIGHT, 0.0)
        return self._residual_weight < start

    def compute_gradients(self, loss_per_module, **kwargs):
        # As RLlib's SACTorchLearner, skipping a waiting residual's actor and temperature.
        grads = {}
        for module_id in set(loss_per_module) - {ALL_MODULES}:
            waiting = self._waiting(module_id)
            for name, optim in self.get_optimizers_for_module(module_id):
                loss = self._temp_losses.pop((module_id, name + "_loss"))
                if waiting and name in BURN_IN_OPTIMIZERS:
                    continue
                optim.zero_grad(set_to_none=True)
                loss.backward(retain_graph=True)
                grads.update({pid: p.grad for pid, p in
                              self.filter_param_dict_for_optimizer(self._params, optim).items()})
        assert not self._temp_losses
        return grads
