"""SPiRL's skill prior: a state-conditioned diagonal Gaussian p(z | s) (Pertsch et al. 2020).

An MLP on the (normalised) first state of a skill window gives the mean and log standard
deviation of every latent dimension. It is trained as SPiRL trains it, next to the flow and on
the same windows, from the encoder's posterior q detached, so that the prior follows the encoder
and never moves it: by the NLL of the sampled skill (SPiRL's default) or by KL(sg(q) || p)
(``skills.gaussian_prior_loss``; ``pipeline.skills.model.SkillModel.losses``).

It also has the flow's interface (``pipeline.skills.flow.ConditionalRealNVP``): as the affine
bijection g = (z - mu(s)) / sigma(s) it maps p(z | s) onto N(0, I), so whatever acts in a prior's
base space (``reskill``'s high level, ``reskill_sac``'s KL to N(0, I)) can act through this one.
For SPiRL's own agent that identity matters: KL(pi(z | s) || p(z | s)) equals the KL of the
policy's image in g to N(0, I), because a KL is invariant under a bijection applied to both.
"""

from __future__ import annotations

import torch
from torch import nn

from pipeline.skills.flow import StandardNormalBase


class GaussianSkillPrior(StandardNormalBase, nn.Module):
    """p(z | s) = N(mu(s), diag(sigma(s)^2)); log sigma soft-clamped to (-c, c)."""

    def __init__(self, dim: int, cond_dim: int, hidden: list[int], log_std_clamp: float):
        super().__init__()
        self.dim, self.cond_dim = dim, cond_dim
        self.log_std_clamp = float(log_std_clamp)
        layers: list[nn.Module] = []
        n_in = cond_dim
        for width in hidden:
            layers += [nn.Linear(n_in, width), nn.LeakyReLU(0.2)]
            n_in = width
        self.net = nn.Sequential(*layers, nn.Linear(n_in, 2 * dim))

    def distribution(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """s (..., cond) -> mean and log standard deviation (..., dim)."""
        mean, log_std = self.net(s).chunk(2, dim=-1)
        c = self.log_std_clamp
        return mean, c * torch.tanh(log_std / c)

    def kl_from_posterior(self, mu: torch.Tensor, logvar: torch.Tensor,
                          s: torch.Tensor) -> torch.Tensor:
        """KL(q || p(. | s)) per sample for the posterior q = N(mu, exp(logvar)), summed over
        dimensions. The caller passes q detached (SPiRL's stopped gradient)."""
        mean, log_std = self.distribution(s)
        return (log_std - 0.5 * logvar
                + (logvar.exp() + (mu - mean).pow(2)) / (2.0 * torch.exp(2.0 * log_std))
                - 0.5).sum(-1)

    # --- the flow's interface: the affine bijection onto N(0, I) -----------------------------

    def forward(self, z: torch.Tensor, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """z (..., dim), s (..., cond) -> g = (z - mu(s)) / sigma(s) and log |det dg/dz|."""
        mean, log_std = self.distribution(s)
        return (z - mean) * torch.exp(-log_std), -log_std.sum(-1)

    def inverse(self, g: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """g (..., dim), s (..., cond) -> z = mu(s) + sigma(s) * g."""
        mean, log_std = self.distribution(s)
        return mean + torch.exp(log_std) * g
