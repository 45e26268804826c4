"""PPO's learner for the two levels: two learning rates per module, minibatches per module.

Two learning rates. The paper trains both levels with SpinningUp's PPO: policy lr 3e-4, value
lr 1e-3. RLlib's PPO learner puts every parameter of a module under one optimizer with one
learning rate; this learner registers two per module (RLlib's
``configure_optimizers_for_module`` extension point): ``policy`` (the mean network and the
log-std) at ``lr`` and ``value`` (the value network) at ``learner_config_dict["vf_lr"]``, both
read from the module's own (per-level) config.

Minibatches per module. The high level gets one sample per skill, ~H times fewer than the
residual. RLlib's ``MiniBatchCyclicIterator`` gives every module ``minibatch_size`` samples per
SGD step, cycling through a smaller module's batch until the *largest* one has seen
``num_epochs`` epochs: at H = 10 the high level went through its batch ~90 times per iteration
instead of 10, and the learner did twice the work. ``PerModuleMiniBatchIterator`` makes
``num_epochs`` passes over every module's own batch, cut into minibatches of that module's
``learner_config_dict["minibatch_size"]`` (params ``rl.<level>.minibatch_size``).
"""

from __future__ import annotations

import numpy as np
import torch
from ray.rllib.algorithms.ppo.torch.ppo_torch_learner import PPOTorchLearner
from ray.rllib.policy.sample_batch import MultiAgentBatch
from ray.rllib.utils.minibatch_utils import MiniBatchIteratorBase

VALUE_LR = "vf_lr"
MINIBATCH_SIZE = "minibatch_size"


class PerModuleMiniBatchIterator(MiniBatchIteratorBase):
    """``num_epochs`` shuffled passes over each module's batch in its own minibatch size.

    SGD step i of an epoch holds minibatch i of every module that has one: a module with fewer
    minibatches sits out the last steps of the epoch (its parameters get no gradient there).
    """

    def __init__(self, batch: MultiAgentBatch, *, num_epochs: int, minibatch_sizes: dict,
                 shuffle_batch_per_epoch: bool):
        super().__init__(batch, num_epochs=num_epochs, minibatch_size=max(minibatch_sizes.values()))
        self._batch = batch
        self._num_epochs = num_epochs
        self._sizes = minibatch_sizes
        self._shuffle = shuffle_batch_per_epoch

    def _split(self, module_id, module_batch) -> list:
        n = max(1, len(module_batch) // self._sizes[module_id])
        bounds = np.linspace(0, len(module_batch), n + 1).round().astype(int)
        return [module_batch[start:end] for start, end in zip(bounds[:-1], bounds[1:])]

    def __iter__(self):
        for _ in range(self._num_epochs):
            parts = {}
            for module_id, module_batch in self._batch.policy_batches.items():
                if self._shuffle:
                    module_batch.shuffle()
                parts[module_id] = self._split(module_id, module_batch)
            for step in range(max(len(p) for p in parts.values())):
                yield MultiAgentBatch(
                    {mid: p[step] for mid, p in parts.items() if step < len(p)},
                    len(self._batch),
                )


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

    def _create_iterator_if_necessary(self, *, training_data, num_epochs=1, minibatch_size=None,
                                      shuffle_batch_per_epoch=False, **kwargs):
        if training_data.data_iterators or not minibatch_size:
            return super()._create_iterator_if_necessary(
                training_data=training_data, num_epochs=num_epochs,
                minibatch_size=minibatch_size, shuffle_batch_per_epoch=shuffle_batch_per_epoch,
                **kwargs,
            )
        # As the base class does, minus the cycling iterator.
        batch = self._make_batch_if_necessary(training_data=training_data)
        for module_id in list(batch.policy_batches):
            if not self.should_module_be_updated(module_id, batch):
                del batch.policy_batches[module_id]
        if not batch.policy_batches:
            return {}
        batch = self._set_slicing_by_batch_id(batch, value=True)
        sizes = {
            mid: self.config.get_config_for_module(mid).learner_config_dict.get(
                MINIBATCH_SIZE, minibatch_size)
            for mid in batch.policy_batches
        }
        return PerModuleMiniBatchIterator(
            batch, num_epochs=num_epochs, minibatch_sizes=sizes,
            shuffle_batch_per_epoch=shuffle_batch_per_epoch and num_epochs > 1,
        )
