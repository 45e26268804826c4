"""PPO's learner for the two levels: two learning rates, minibatches, epochs and GAE per module.

Written for Ray 2.60 (RLlib's ``PPOLearner.build`` and ``Learner._create_iterator_if_necessary``);
``tests/test_rl_hierarchy.py`` pins each override against RLlib's own behaviour.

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
``learner_config_dict["minibatch_size"]`` (params ``rl.<level>.minibatch_size``), for that
module's ``learner_config_dict["num_epochs"]`` (``rl.<level>.num_epochs``): the high level has ~H
times fewer samples per iteration, so it can afford (and needs) more passes over them.

KL early stop per module. SpinningUp's PPO (the paper's) stops an iteration's policy updates once
the policy's approximate KL to the sampling policy, on the whole batch, passes 1.5 x its target;
RLlib has only an adaptive KL penalty. With ``learner_config_dict["kl_early_stop"]``
(``rl.<level>.kl_early_stop``) set, a module whose approximate KL, mean(logp_old - logp) over its
minibatches of the last epoch (its whole batch: one minibatch of 64 decisions is too noisy to
stop on), passes it gets no more policy gradient in this iteration; its value network keeps
training for the remaining epochs (SpinningUp trains the value function for all of its steps).
Every module logs ``approx_kl`` (the last epoch's) and ``policy_sgd_steps`` per iteration.

GAE per module. RLlib's PPO learner builds one ``GeneralAdvantageEstimation`` connector from the
algorithm's shared ``gamma`` / ``lambda_``; per-module overrides reach the loss but not GAE, so
the residual's discounting silently followed the high level's. ``PerModuleGAE`` runs RLlib's
own GAE once per module with that module's ``gamma`` / ``lambda_``.
"""

from __future__ import annotations

import numpy as np
import torch
from ray.rllib.algorithms.ppo.torch.ppo_torch_learner import PPOTorchLearner
from ray.rllib.connectors.learner import GeneralAdvantageEstimation
from ray.rllib.core.columns import Columns
from ray.rllib.evaluation.postprocessing import Postprocessing
from ray.rllib.policy.sample_batch import MultiAgentBatch
from ray.rllib.utils.minibatch_utils import MiniBatchIteratorBase
from pipeline.rl.learners.faults import FiniteLossLearner, OneCheckGradients
from pipeline.rl.rllib_overrides import check_rllib

check_rllib()  # this module overrides private RLlib methods: fail on an unchecked Ray

VALUE_LR = "vf_lr"
MINIBATCH_SIZE = "minibatch_size"
NUM_EPOCHS = "num_epochs"
KL_EARLY_STOP = "kl_early_stop"
LEVEL_STATISTICS = ("value_target_mean", "value_target_max", "advantage_mean", "advantage_std",
                    "vf_explained_var_before_update")
"""Per-level statistics the GAE connector logs (``learners/<level>/<name>``, MLflow too)."""


class PerModuleGAE(GeneralAdvantageEstimation):
    """RLlib's GAE connector, run module by module with each module's ``(gamma, lambda_)``."""

    def __init__(self, *args, settings: dict, **kwargs):
        super().__init__(*args, **kwargs)
        self.settings = settings
        self.default = (self.gamma, self.lambda_)

    def __call__(self, *, rl_module, episodes, batch, metrics=None, **kwargs):
        # The parent computes GAE for every module present in the batch it is given: hand it
        # one module at a time.
        for module_id in list(batch):
            self.gamma, self.lambda_ = self.settings.get(module_id, self.default)
            batch[module_id] = super().__call__(
                rl_module=rl_module, episodes=episodes, batch={module_id: batch[module_id]},
                metrics=metrics, **kwargs,
            )[module_id]
            if metrics is not None:
                self._log_statistics(rl_module[module_id], batch[module_id], module_id, metrics)
        self.gamma, self.lambda_ = self.default
        return batch

    @staticmethod
    def _log_statistics(module, module_batch, module_id, metrics) -> None:
        """What the critic has to fit and how far off it is, before the update (the advantages
        in the batch are already standardised, so the raw ones are recomputed)."""
        from ray.rllib.core.columns import Columns
        from ray.rllib.evaluation.postprocessing import Postprocessing

        targets = module_batch[Postprocessing.VALUE_TARGETS]
        mask = module_batch.get(Columns.LOSS_MASK)
        with torch.no_grad():
            raw = targets - module.compute_values(module_batch)
        if mask is not None:
            targets, raw = targets[mask], raw[mask]
        variance = torch.var(targets)
        explained = 1.0 - torch.var(raw) / variance if variance > 0 else torch.tensor(0.0)
        metrics.log_dict({
            "value_target_mean": float(targets.mean()),
            "value_target_max": float(targets.max()),
            "advantage_mean": float(raw.mean()),
            "advantage_std": float(raw.std()),
            "vf_explained_var_before_update": float(explained),
        }, key=module_id, window=1)


class PerModuleMiniBatchIterator(MiniBatchIteratorBase):
    """``num_epochs`` shuffled passes over each module's batch in its own minibatch size.

    SGD step i of an epoch holds minibatch i of every module that has one: a module with fewer
    minibatches sits out the last steps of the epoch (its parameters get no gradient there).
    """

    def __init__(self, batch: MultiAgentBatch, *, num_epochs: dict, minibatch_sizes: dict,
                 shuffle_batch_per_epoch: bool, on_epoch_end=lambda: None):
        super().__init__(batch, num_epochs=max(num_epochs.values()),
                         minibatch_size=max(minibatch_sizes.values()))
        self._batch = batch
        self._epochs = num_epochs
        self._sizes = minibatch_sizes
        self._shuffle = shuffle_batch_per_epoch
        self._on_epoch_end = on_epoch_end

    def _split(self, module_id, module_batch) -> list:
        n = max(1, len(module_batch) // self._sizes[module_id])
        bounds = np.linspace(0, len(module_batch), n + 1).round().astype(int)
        return [module_batch[start:end] for start, end in zip(bounds[:-1], bounds[1:])]

    def __iter__(self):
        for epoch in range(max(self._epochs.values())):
            parts = {}
            # In a fixed order: the shuffles draw from one global numpy stream, and RLlib's
            # order of the modules in the batch follows a set of agent ids (string hashes
            # change from process to process), so the residual's and the high level's
            # permutations swapped between runs of the same seed.
            for module_id in sorted(self._batch.policy_batches):
                module_batch = self._batch.policy_batches[module_id]
                if epoch >= self._epochs[module_id]:
                    continue  # this module has made its passes
                if self._shuffle:
                    module_batch.shuffle()
                parts[module_id] = self._split(module_id, module_batch)
            for step in range(max(len(p) for p in parts.values())):
                yield MultiAgentBatch(
                    {mid: p[step] for mid, p in parts.items() if step < len(p)},
                    len(self._batch),
                )
            self._on_epoch_end()  # runs once the epoch's last update is done


class TwoRatePPOLearner(FiniteLossLearner, OneCheckGradients, PPOTorchLearner):
    def build(self) -> None:
        super().build()
        self._reset_kl_early_stop()
        if self._learner_connector is None or not self.config.add_default_connectors_to_learner_pipeline:
            return
        settings = {
            module_id: (self.config.get_config_for_module(module_id).gamma,
                        self.config.get_config_for_module(module_id).lambda_)
            for module_id in self.module.keys()
        }
        self._learner_connector.remove("GeneralAdvantageEstimation")
        self._learner_connector.append(
            PerModuleGAE(gamma=self.config.gamma, lambda_=self.config.lambda_, settings=settings)
        )

    def compute_loss_for_module(self, *, module_id, config, batch, fwd_out):
        loss = super().compute_loss_for_module(module_id=module_id, config=config, batch=batch,
                                               fwd_out=fwd_out)
        module = self.module[module_id].unwrapped()
        with torch.no_grad():
            dist = module.get_train_action_dist_cls().from_logits(fwd_out[Columns.ACTION_DIST_INPUTS])
            log_ratio = batch[Columns.ACTION_LOGP] - dist.logp(batch[Columns.ACTIONS])
            if Columns.LOSS_MASK in batch:  # not the bootstrap row RLlib adds per episode chunk
                log_ratio = log_ratio[batch[Columns.LOSS_MASK]]
        kl = self._epoch_kl.setdefault(module_id, [0.0, 0])
        kl[0], kl[1] = kl[0] + float(log_ratio.sum()), kl[1] + len(log_ratio)
        if module_id in self._kl_stopped:
            # Past the limit: for the rest of this update only the value network learns.
            return config.vf_loss_coeff * self._value_loss(module, config, batch, fwd_out)
        self._policy_steps[module_id] = self._policy_steps.get(module_id, 0) + 1
        self.metrics.log_value((module_id, "policy_sgd_steps"), self._policy_steps[module_id],
                               window=1)
        return loss

    def _end_epoch(self) -> None:
        """Called by the iterator between two epochs: stop the modules past their KL limit."""
        for module_id, (total, count) in self._epoch_kl.items():
            approx_kl = total / max(count, 1)
            self.metrics.log_value((module_id, "approx_kl"), approx_kl, window=1)
            limit = self.config.get_config_for_module(module_id).learner_config_dict.get(
                KL_EARLY_STOP)
            if limit is not None and approx_kl > limit:
                self._kl_stopped.add(module_id)
        self._epoch_kl = {}

    def _reset_kl_early_stop(self) -> None:
        self._kl_stopped: set = set()  # modules past their kl_early_stop in this update
        self._epoch_kl: dict = {}  # module -> [sum of logp_old - logp, samples] this epoch
        self._policy_steps: dict = {}

    @staticmethod
    def _value_loss(module, config, batch, fwd_out):
        """The value term of RLlib's PPO loss (``ppo_torch_learner``), on its own."""
        values = module.compute_values(batch, embeddings=fwd_out.get(Columns.EMBEDDINGS))
        error = torch.pow(values - batch[Postprocessing.VALUE_TARGETS], 2.0)
        if config.vf_clip_param is not None:
            error = torch.clamp(error, 0, config.vf_clip_param)
        if Columns.LOSS_MASK in batch:
            mask = batch[Columns.LOSS_MASK]
            return error[mask].sum() / mask.sum()
        return error.mean()

    def compute_gradients(self, loss_per_module, **kwargs):
        # A KL-stopped module's policy parameters get no gradient (None); RLlib's
        # apply_gradients expects tensors, and Adam skips a parameter without one.
        grads = super().compute_gradients(loss_per_module, **kwargs)
        return {pid: grad for pid, grad in grads.items() if grad is not None}

    def configure_optimizers_for_module(self, module_id, config=None):
        module = self._module[module_id]
        value = list(module.vf.parameters())
        value_ids = {id(p) for p in value}
        policy = [p for p in self.get_parameters(module) if id(p) not in value_ids]
        # foreach: one multi-tensor update per optimizer instead of a Python loop over its
        # tensors (the same arithmetic, bit for bit; ~20 % less time per step for these sizes)
        self.register_optimizer(
            module_id=module_id, optimizer_name="policy",
            optimizer=torch.optim.Adam(policy, foreach=True),
            params=policy, lr_or_lr_schedule=config.lr,
        )
        self.register_optimizer(
            module_id=module_id, optimizer_name="value",
            optimizer=torch.optim.Adam(value, foreach=True),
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
        # As the base class does, minus the cycling iterator. A new update: KL stops reset.
        self._reset_kl_early_stop()
        batch = self._make_batch_if_necessary(training_data=training_data)
        for module_id in list(batch.policy_batches):
            if not self.should_module_be_updated(module_id, batch):
                del batch.policy_batches[module_id]
        if not batch.policy_batches:
            return {}
        batch = self._set_slicing_by_batch_id(batch, value=True)
        settings = {mid: self.config.get_config_for_module(mid).learner_config_dict
                    for mid in batch.policy_batches}
        sizes = {mid: s.get(MINIBATCH_SIZE, minibatch_size) for mid, s in settings.items()}
        epochs = {mid: s.get(NUM_EPOCHS, num_epochs) for mid, s in settings.items()}
        return PerModuleMiniBatchIterator(
            batch, num_epochs=epochs, minibatch_sizes=sizes,
            shuffle_batch_per_epoch=shuffle_batch_per_epoch and max(epochs.values()) > 1,
            on_epoch_end=self._end_epoch,
        )
