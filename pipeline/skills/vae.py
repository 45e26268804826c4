"""The skill embedding: a VAE over H-step (state, action) windows with a closed-loop decoder.

Encoder q(z | s_0:H, a_0:H): a one-layer LSTM over the H concatenated (state, action) pairs; its
final hidden state goes through an MLP (linear -> batch norm -> (Leaky)ReLU per hidden layer) and
a linear head of 2 x latent values: mean and log-variance. Decoder p(a_t | s_t, z): an MLP on the
concatenation (s_t, z) with the same kind of hidden layers and a tanh output, applied at every
step with the same z (paper appendix; REFERENCE.md section 5).

Everything here works on *normalised* states; ``pipeline.skills.model.SkillModel`` applies the
normalisation so that its callers pass raw observations.
"""

from __future__ import annotations

import torch
from torch import nn


def mlp(sizes: list[int], activation: str, batch_norm: bool) -> nn.Sequential:
    """Linear layers ``sizes[0] -> ... -> sizes[-1]``, each followed by [BN] + activation."""
    layers: list[nn.Module] = []
    for n_in, n_out in zip(sizes[:-1], sizes[1:]):
        layers.append(nn.Linear(n_in, n_out))
        if batch_norm:
            layers.append(nn.BatchNorm1d(n_out))
        layers.append(nn.LeakyReLU(0.2) if activation == "leaky_relu" else nn.ReLU())
    return nn.Sequential(*layers)


class _Flat(nn.Module):
    """Apply a module that expects (N, F) to (..., F) inputs (batch norm needs 2-D)."""

    def __init__(self, body: nn.Module):
        super().__init__()
        self.body = body

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        lead = x.shape[:-1]
        return self.body(x.reshape(-1, x.shape[-1])).reshape(*lead, -1)


class SkillVAE(nn.Module):
    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        latent_dim: int = 4,
        lstm_hidden: int = 128,
        encoder_mlp: tuple[int, ...] = (64, 32),
        decoder_mlp: tuple[int, ...] = (32, 64, 128),
        activation: str = "leaky_relu",
        batch_norm: bool = True,
    ):
        super().__init__()
        self.obs_dim, self.act_dim, self.latent_dim = obs_dim, act_dim, latent_dim
        self.lstm = nn.LSTM(obs_dim + act_dim, lstm_hidden, num_layers=1, batch_first=True)
        self.encoder_mlp = mlp([lstm_hidden, *encoder_mlp], activation, batch_norm)
        self.encoder_head = nn.Linear(encoder_mlp[-1], 2 * latent_dim)
        self.decoder_mlp = _Flat(mlp([obs_dim + latent_dim, *decoder_mlp], activation, batch_norm))
        self.decoder_head = nn.Linear(decoder_mlp[-1], act_dim)

    def encode(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, H, obs), (B, H, act) -> mean, log-variance, each (B, latent)."""
        _, (h, _) = self.lstm(torch.cat([obs, act], dim=-1))
        out = self.encoder_head(self.encoder_mlp(h[-1]))
        mu, logvar = out.chunk(2, dim=-1)
        return mu, logvar

    def decode(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """(..., obs), (..., latent) -> action (..., act) in (-1, 1)."""
        return torch.tanh(self.decoder_head(self.decoder_mlp(torch.cat([obs, z], dim=-1))))

    def decode_window(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Closed-loop reconstruction of a window: (B, H, obs), (B, latent) -> (B, H, act)."""
        return self.decode(obs, z[:, None, :].expand(-1, obs.shape[1], -1))


def kl_to_standard_normal(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, exp(logvar)) || N(0, I)) per sample, summed over latent dimensions."""
    return 0.5 * (mu.pow(2) + logvar.exp() - 1.0 - logvar).sum(-1)
