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
