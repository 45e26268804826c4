"""The state-conditioned skill prior: a conditional real NVP flow f: (z, s) -> g.

Dinh et al. (2016) affine coupling layers, conditioned on a state s (Ardizzone et al. 2019;
the architecture of PARROT, Singh et al. 2021, that the ReSkill paper uses): layer k splits z
into two halves, keeps one (``x_keep``) and maps the other affinely,

    y_change = x_change * exp(log_scale(x_keep, s)) + shift(x_keep, s),

alternating which half is kept. ``log_scale`` and ``shift`` are separate MLPs (2 hidden layers
of 512 by default) on the concatenation (x_keep, s); log-scales are soft-clamped to (-c, c) with
``c * tanh(. / c)``. The base distribution is N(0, I), so

    log p(z | s) = log N(f(z, s); 0, I) + log |det df/dz|,   log |det| = sum of the log-scales.

Sampling a skill for state s: g ~ N(0, I), z = f^-1(g, s). A high-level RL policy that outputs g
gets z through ``inverse``; since f is a bijection for every s, every z stays reachable.
States are expected *normalised*; ``pipeline.skills.model.SkillModel.prior`` takes raw ones.
"""

from __future__ import annotations

import math

import torch
from torch import nn


def _net(n_in: int, n_out: int, hidden: int, hidden_layers: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(hidden_layers):
        layers += [nn.Linear(n_in if i == 0 else hidden, hidden), nn.ReLU()]
    last = nn.Linear(hidden, n_out)
    nn.init.zeros_(last.weight)  # every coupling starts as the identity
    nn.init.zeros_(last.bias)
    return nn.Sequential(*layers, last)


class ConditionalCoupling(nn.Module):
    """One affine coupling layer; ``keep`` is a bool mask of the unchanged coordinates."""

    def __init__(self, dim: int, cond_dim: int, keep: torch.Tensor, hidden: int,
                 hidden_layers: int, scale_clamp: float):
        super().__init__()
        self.register_buffer("keep", keep.clone())
        n_keep, n_change = int(keep.sum()), int((~keep).sum())
        self.scale_net = _net(n_keep + cond_dim, n_change, hidden, hidden_layers)
        self.shift_net = _net(n_keep + cond_dim, n_change, hidden, hidden_layers)
        self.scale_clamp = scale_clamp

    def _params(self, x_keep: torch.Tensor, s: torch.Tensor):
        h = torch.cat([x_keep, s], dim=-1)
        c = self.scale_clamp
        return c * torch.tanh(self.scale_net(h) / c), self.shift_net(h)

    def forward(self, x: torch.Tensor, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x_keep, x_change = x[..., self.keep], x[..., ~self.keep]
        log_scale, shift = self._params(x_keep, s)
        y = torch.empty_like(x)
        y[..., self.keep] = x_keep
        y[..., ~self.keep] = x_change * torch.exp(log_scale) + shift
        return y, log_scale.sum(-1)

    def inverse(self, y: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        y_keep, y_change = y[..., self.keep], y[..., ~self.keep]
        log_scale, shift = self._params(y_keep, s)
        x = torch.empty_like(y)
        x[..., self.keep] = y_keep
        x[..., ~self.keep] = (y_change - shift) * torch.exp(-log_scale)
        return x


class StandardNormalBase:
    """The density and the sampler of a conditional bijection g = f(z, s) onto N(0, I), from its
    ``forward`` (g and log |det dg/dz|), ``inverse`` and ``dim`` (the flow here, SPiRL's Gaussian
    prior in ``pipeline.skills.gaussian_prior``)."""

    def log_prob(self, z: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """log p(z | s) under the N(0, I) base (nats)."""
        g, log_det = self(z, s)
        return standard_normal_log_prob(g) + log_det

    def sample(self, s: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """One z ~ p(z | s) per state in ``s`` (..., cond)."""
        g = torch.randn(*s.shape[:-1], self.dim, generator=generator, dtype=s.dtype,
                        device=s.device)
        return self.inverse(g, s)


class ConditionalRealNVP(StandardNormalBase, nn.Module):
    """f(z, s) = g: ``n_layers`` conditional affine couplings with alternating halves."""

    def __init__(self, dim: int, cond_dim: int, n_layers: int = 4, hidden: int = 512,
                 hidden_layers: int = 2, scale_clamp: float = 3.0):
        super().__init__()
        self.dim, self.cond_dim = dim, cond_dim
        first_half = torch.arange(dim) < dim // 2
        self.layers = nn.ModuleList(
            ConditionalCoupling(dim, cond_dim, first_half if k % 2 == 0 else ~first_half,
                                hidden, hidden_layers, scale_clamp)
            for k in range(n_layers)
        )

    def forward(self, z: torch.Tensor, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """z (..., dim), s (..., cond) -> g = f(z, s) and log |det df/dz| (...)."""
        log_det = torch.zeros(z.shape[:-1], dtype=z.dtype, device=z.device)
        g = z
        for layer in self.layers:
            g, ld = layer(g, s)
            log_det = log_det + ld
        return g, log_det

    def inverse(self, g: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """g (..., dim), s (..., cond) -> z = f^-1(g, s)."""
        z = g
        for layer in reversed(self.layers):
            z = layer.inverse(z, s)
        return z



def standard_normal_log_prob(x: torch.Tensor) -> torch.Tensor:
    """log N(x; 0, I), summed over the last dimension."""
    return -0.5 * (x.pow(2) + math.log(2 * math.pi)).sum(-1)
