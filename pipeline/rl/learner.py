"""PPO's learner with one Adam for the policy and another for the value function.

The paper trains both levels with SpinningUp's PPO: policy lr 3e-4, value lr 1e-3. RLlib's PPO
learner puts every parameter of a module under one optimizer with one learning rate; this
learner registers two per module (RLlib's ``configure_optimizers_for_module`` extension point):
``policy`` (the mean network and the log-std) at ``lr`` and ``value`` (the value network) at
``learner_config_dict["vf_lr"]``, both read from the module's own (per-level) config.
"""

from __future__ import annotations

import torch
from ray.rllib.algorithms.ppo.torch.ppo_torch_learner import PPOTorchLearner

VALUE_LR = "vf_lr"


class TwoRatePPOLearner(PPOTorchLearner):
    def configure_optimizers_for_module(self, module_id, config=None):
        module = self._module[module_id]
        value = list(module.vf.parameters())
        value_ids = {id(p) for p in value}
        policy = [p for p in self.get_parameters(module) if id(p) not in value_ids]
        self.register_optimizer(
            module_id=module_id, optimizer_name="policy", optimizer=torch.optim.Adam(policy),
            params=policy, lr_or_lr_schedule=config.lr,
        )
        self.register_optimizer(
            module_id=module_id, optimizer_name="value", optimizer=torch.optim.Adam(value),
            params=value, lr_or_lr_schedule=config.learner_config_dict[VALUE_LR],
        )
