"""Numerical faults of an RL trial, caught where they appear and named.

A nan or inf in a loss poisons every weight it reaches in one optimizer step, and a nan action
makes MuJoCo produce nan states; either way the trial would go on reporting 0 success for hours.
``FiniteLossLearner`` (a mixin of every learner of this package) checks each module's loss before
the gradient step and ``check_action`` (called by ``TaskStepCounter``, which every task step of
every method passes through) each action before physics. The trial (``pipeline.rl.sweep.run``)
adds the iteration and the checkpoint it keeps. Tune retries a failed trial once from that
checkpoint (``max_failures``), as for a worker that died: a transient fault passes, one that
repeats fails the trial again.
"""

from __future__ import annotations

import numpy as np
import torch


class NonFiniteValue(FloatingPointError):
    """A nan or inf in a loss or an action; the message names the tensor."""


def check_action(action, task_step: int) -> None:
    if not np.all(np.isfinite(action)):
        raise NonFiniteValue(f"non-finite action {np.asarray(action).tolist()} at task step "
                             f"{task_step} of this env")


class FiniteLossLearner:
    """Mixin for an RLlib ``Learner``: every module's loss must be finite."""

    def compute_losses(self, *, fwd_out, batch, **kwargs):
        losses = super().compute_losses(fwd_out=fwd_out, batch=batch, **kwargs)
        for module_id, loss in losses.items():
            if isinstance(loss, torch.Tensor) and not torch.isfinite(loss).all():
                raise NonFiniteValue(f"learner update: the loss of module {module_id!r} is "
                                     f"{loss.detach().cpu().tolist()}")
        return losses


def non_finite_cause(err: BaseException) -> NonFiniteValue | None:
    """The ``NonFiniteValue`` behind ``err`` (raised here, or in a Ray worker), if any."""
    seen = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        if isinstance(err, NonFiniteValue):
            return err
        err = getattr(err, "cause", None) or err.__cause__ or err.__context__
    return None


class OneCheckGradients:
    """Mixin for an RLlib ``TorchLearner``: its ``apply_gradients`` with one finiteness check.

    RLlib's checks every gradient for nan/inf one tensor at a time, twice (the gradients given,
    then each optimizer's parameters): ~16 ms an update for SAC's 1.4M parameters, and for
    PPO's small networks a dozen tensor calls per minibatch. One sum per gradient, stacked and
    checked once, finds them all finite; then RLlib's own steps follow (each gradient as it is,
    each optimizer stepped), so the weights are RLlib's bit for bit. Anything else (a nan/inf,
    a sum that overflows, grad scalers, lr schedulers) goes to RLlib's code.
    """

    def apply_gradients(self, gradients_dict) -> None:
        if self._grad_scalers is not None or self._lr_scheduler_classes is not None or any(
                grad is None for grad in gradients_dict.values()):
            return super().apply_gradients(gradients_dict)
        for pid, grad in gradients_dict.items():  # as RLlib does for finite gradients
            self._params[pid].grad = grad
        optimizers = [self.get_optimizer(module_id, name)
                      for module_id, names in self._module_optimizers.items() for name in names]
        # what RLlib checks: the gradients given, then those of every optimizer's parameters
        grads = {id(grad): grad for grad in gradients_dict.values()}
        grads.update((id(p.grad), p.grad) for optim in optimizers for group in optim.param_groups
                     for p in group["params"] if p.grad is not None)
        if grads and not bool(torch.isfinite(torch.stack(
                [grad.sum() for grad in grads.values()])).all()):
            return super().apply_gradients(gradients_dict)
        for optim in optimizers:
            optim.step()
