"""The residual gate w: how much of the residual's correction reaches the robot.

The paper holds the residual off while the high level learns to use the skill prior, then lets
it in along a logistic curve over the global count x of environment steps:

    w(x) = 1 / (1 + exp(-k (x - C)))

paper: C = 10,000 steps, k = 0.0003; reference code: C = 18,000, k = 0.001 (PyramidStack
C = 45,000, k = 0.000125), counted per MPI worker. Here x is the lifetime count of task env
steps over all env runners divided by ``rl.gate.workers``, computed on the driver after every
training iteration and sent to every env runner (``pipeline.rl.envs.callbacks``), so w is the same
everywhere and does not depend on how many env runners sample. ``workers`` = 1 (default) reads
C and k in global steps; the reference's 15 MPI workers each count their own ~1/15 of the steps,
so its C = 18,000 per worker is w = 0.5 after ~270,000 global steps: ``workers: 15`` with the
reference's C and k is that schedule.

The raw logistic is not 0 at x = 0: with the paper's C and k it starts at 0.047, so the residual's
untrained noise reaches the robot from the first step. ``from_zero`` (``rl.gate.from_zero``,
default) rescales it to start at exactly 0, as the paper describes, and still reach 1:

    w0(x) = (w(x) - w(0)) / (1 - w(0))
"""

from __future__ import annotations

import math

from pipeline.sections import NonNegativeFloat, PositiveFloat, PositiveInt, Section


class GateParams(Section):
    """The residual gate w = 1 / (1 + exp(-growth (steps - centre))) over global task steps."""

    centre: NonNegativeFloat = 10_000
    """Paper 10k steps; reference code 18k (PyramidStack 45k)."""
    growth: PositiveFloat = 3e-4
    """Paper 3e-4; reference code 1e-3 (PyramidStack 1.25e-4)."""
    from_zero: bool = True
    """Rescale the logistic to start at exactly 0 (the paper's description); false = the raw
    logistic, 0.047 at step 0 with the paper's centre and growth (``pipeline.rl.envs.gate``)."""
    workers: PositiveInt = 1
    """The gate reads task steps / workers: 1 = global steps; the reference code counts each of
    its 15 MPI workers' own steps (``workers: 15`` with its centre and growth)."""

    def weight(self, task_steps: float) -> float:
        """w after ``task_steps`` global task steps."""
        return residual_weight(task_steps / self.workers, self.centre, self.growth, self.from_zero)


def _logistic(env_steps: float, centre: float, growth: float) -> float:
    exponent = -growth * (env_steps - centre)
    if exponent > 700:  # exp would overflow: the gate is shut to machine precision
        return 0.0
    return 1.0 / (1.0 + math.exp(exponent))


def residual_weight(env_steps: float, centre: float, growth: float, from_zero: bool) -> float:
    """Gate value in [0, 1) after ``env_steps`` steps (exactly 0 at step 0 with ``from_zero``)."""
    w = _logistic(env_steps, centre, growth)
    if not from_zero:
        return w
    w0 = _logistic(0.0, centre, growth)
    return max(0.0, (w - w0) / (1.0 - w0))
