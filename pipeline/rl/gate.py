"""The residual gate w: how much of the residual's correction reaches the robot.

The paper holds the residual off while the high level learns to use the skill prior, then lets
it in along a logistic curve over the global count x of environment steps:

    w(x) = 1 / (1 + exp(-k (x - C)))

paper: C = 10,000 steps, k = 0.0003; reference code: C = 18,000, k = 0.001 (PyramidStack
C = 45,000, k = 0.000125), counted per MPI worker. Here x is the lifetime count of task env
steps over all env runners, computed on the driver after every training iteration and sent to
every env runner (``pipeline.rl.callbacks``), so w is the same everywhere and does not depend on
the number of workers.
"""

from __future__ import annotations

import math


def residual_weight(env_steps: float, centre: float, growth: float) -> float:
    """Logistic gate value in (0, 1) after ``env_steps`` steps."""
    exponent = -growth * (env_steps - centre)
    if exponent > 700:  # exp would overflow: the gate is shut to machine precision
        return 0.0
    return 1.0 / (1.0 + math.exp(exponent))
