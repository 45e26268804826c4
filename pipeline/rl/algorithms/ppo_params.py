"""The section of one PPO level (``rl.high``, ``rl.residual``, ``rl.ppo``, ``rl.bc_finetune``):
its policy network and its PPO loss settings. The methods declare their sections with it
(``Method.sections``); ``pipeline.rl.algorithms.ppo`` builds a level's module and learner from it.
"""

from __future__ import annotations

from pydantic import Field

from pipeline.sections import (
    NonNegativeFloat,
    PositiveFloat,
    PositiveInt,
    Section,
    UnitFloat,
)

# PPO of both levels. Paper (appendix; SpinningUp's PPO): clip 0.2, gamma 0.99, lambda 0.97,
# policy lr 3e-4, value lr 1e-3, 64x64 tanh MLPs, state-independent log-std. Reference code:
# clip 0.3, policy lr 1e-4. RLlib's PPO is minibatch SGD with an adaptive KL penalty, not
# SpinningUp's full-batch update with KL early stopping (STACK.md), hence the extra knobs.


class PPOLevelParams(Section):
    """One level's policy network and PPO loss settings."""

    lr: PositiveFloat = 3e-4
    """Policy learning rate. Paper 3e-4; reference code 1e-4."""
    vf_lr: PositiveFloat = 1e-3
    """Value-function learning rate (its own Adam, ``pipeline.rl.learners.ppo``). Paper 1e-3."""
    clip_param: PositiveFloat = 0.2
    """Paper 0.2; reference code 0.3."""
    gamma: UnitFloat = 0.99
    gae_lambda: UnitFloat = 0.97
    entropy_coeff: NonNegativeFloat = 0.0
    vf_loss_coeff: PositiveFloat = 1.0
    vf_clip_param: PositiveFloat | None = None
    """RLlib clamps the *squared* value error at this (a sample further off than its square root
    gives the critic no gradient); null = no clamp, as SpinningUp and the reference code. RLlib's
    default 10 kept the critics from ever fitting success returns."""
    kl_coeff: NonNegativeFloat = 0.2
    """Initial weight of RLlib's adaptive KL penalty (0 = none: the clipped objective alone, as
    the reference code, whose KL early stop at 0.3 rarely fires). Without it the high level
    learned faster at 60k steps on BlockCollect, and its policy collapsed (entropy 5.7 -> -8,
    KL 10-30 per iteration) in a 1M-step SlipperyPush run (docs/decisions.md#kl-penalty)."""
    kl_target: PositiveFloat = 0.01
    """KL the adaptive penalty steers towards (unused when ``kl_coeff`` is 0)."""
    kl_early_stop: PositiveFloat | None = None
    """SpinningUp's rule (the paper's PPO): this level makes no more policy steps in an
    iteration once its approximate KL to the sampling policy, mean(logp_old - logp) over its
    minibatches of the last epoch, passes this; its critic keeps training (SpinningUp: 1.5 x
    target_kl 0.01; reference code: 1.5 x 0.2). null = every epoch runs (RLlib's behaviour)."""
    minibatch_size: PositiveInt = 250
    """Samples of this level per SGD step; each level makes ``num_epochs`` passes over its own
    batch (``pipeline.rl.learners.ppo``). The high level has ~1/H of the residual's samples."""
    num_epochs: PositiveInt = 10
    """Shuffled passes over this level's own batch per iteration (``pipeline.rl.learners.ppo``)."""
    hidden: list[PositiveInt] = Field(default=[64, 64], min_length=1)
    log_std_init: float = 0.0
    mean_init_scale: PositiveFloat = 1.0
    """Scale of the policy's last layer at init (small = mean starts near zero)."""
