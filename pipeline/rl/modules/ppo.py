"""The PPO policies of both levels, as RLlib RLModules on the new API stack.

One class serves the high level (observes s, acts with g or z) and the residual (observes
(s_t, z, a'_t), acts with da): a Gaussian policy with a state-independent log-std and a value
function in a separate network, as in the paper (SpinningUp's PPO) and unlike RLlib's default
module, which shares one trunk (``vf_share_layers``).

``model_config`` keys (all set from params by ``pipeline.rl.train``):

- ``hidden``: hidden layer sizes, e.g. ``[64, 64]`` (tanh activations)
- ``log_std_init``: initial log standard deviation of every action dimension
- ``mean_init_scale``: the last policy layer's weights are scaled by this at init; a small value
  starts the mean near zero, which the residual needs so that it does not distort the decoded
  skills before it has learned anything.
- ``init_policy`` (optional): a state dict for the mean network ``pi`` to start from (the BC
  policy of ``bc_finetune``, ``pipeline.bc.train``).
- ``held_noise`` (optional, the residual with ``rl.residual.noise_correlation``): the last
  action-dim entries of the observation are exploration noise the env drew
  (``pipeline.rl.envs.hierarchy``); neither network sees them, and the action distribution
  (``HeldNoiseGaussian``) samples mean + std * that noise.

RLlib's ``TorchRLModule`` puts the module in eval mode and back around every inference and
exploration forward pass: two recursive walks over the submodules at every env step. Only
dropout and normalisation layers behave differently in the two modes; this module has none, so
it skips the switch (and keeps it, should such a layer be added).
"""

from __future__ import annotations

import numpy as np
import torch
from ray.rllib.core.columns import Columns
from ray.rllib.core.distribution.torch.torch_distribution import TorchDiagGaussian
from ray.rllib.core.rl_module.apis import ValueFunctionAPI
from ray.rllib.core.rl_module.torch import TorchRLModule
from torch import nn

from pipeline.skills.model import SkillModel

# Layers whose output depends on train / eval mode.
MODE_DEPENDENT = (
    nn.modules.dropout._DropoutNd, nn.modules.batchnorm._BatchNorm, nn.modules.instancenorm._InstanceNorm,
)


def mlp(in_dim: int, hidden: list[int], out_dim: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(in_dim, width), nn.Tanh()]
        in_dim = width
    layers.append(nn.Linear(in_dim, out_dim))
    return nn.Sequential(*layers)


def widened(state: dict, in_features: int) -> dict:
    """A mean network's ``state`` fitted on fewer inputs than ``in_features`` (BC's policy has no
    time left, the input ``rl.time_aware`` appends): the inputs it never saw join its first layer
    at zero weight, so the policy starts acting as it was fitted."""
    first = state["0.weight"]
    missing = in_features - first.shape[1]
    if missing <= 0:
        return state
    return {**state, "0.weight": torch.cat([first, first.new_zeros(first.shape[0], missing)], 1)}


class HeldNoiseGaussian(TorchDiagGaussian):
    """A diagonal Gaussian whose sample is loc + scale * a noise that comes with its inputs
    ([loc, log_std, noise]), so that the env decides how the noise is correlated over time;
    logp, entropy and KL are the Gaussian's own, so PPO's loss is unchanged."""

    def __init__(self, loc, scale, noise):
        super().__init__(loc=loc, scale=scale)
        self.noise = noise

    def rsample(self, *, sample_shape=None):
        if sample_shape:
            raise ValueError("HeldNoiseGaussian draws no samples of its own: one per noise row")
        return self.loc + self._dist.scale * self.noise

    def sample(self, *, sample_shape=None):
        return self.rsample(sample_shape=sample_shape).detach()

    @staticmethod
    def required_input_dim(space, **kwargs) -> int:
        return 3 * int(np.prod(space.shape))

    @classmethod
    def from_logits(cls, logits, **kwargs) -> "HeldNoiseGaussian":
        loc, log_std, noise = logits.chunk(3, dim=-1)
        return cls(loc=loc, scale=log_std.exp(), noise=noise)


class GaussianPolicyModule(TorchRLModule, ValueFunctionAPI):
    """Diagonal Gaussian policy with state-independent log-std, plus a separate value MLP."""

    def setup(self):
        act_dim = int(self.action_space.shape[0])
        # with held noise, the observation's last act_dim entries are the env's noise
        self._noise_dim = act_dim if self.model_config.get("held_noise") else 0
        obs_dim = int(self.observation_space.shape[0]) - self._noise_dim
        self._obs_dim = obs_dim
        hidden = list(self.model_config["hidden"])
        self.pi = mlp(obs_dim, hidden, act_dim)
        with torch.no_grad():
            last = self.pi[-1]
            last.weight.mul_(self.model_config["mean_init_scale"])
            last.bias.zero_()
        if self.model_config.get("init_policy") is not None:
            self.pi.load_state_dict(widened(self.model_config["init_policy"], obs_dim))
        self.log_std = nn.Parameter(torch.full((act_dim,), float(self.model_config["log_std_init"])))
        # Built on env runners too (inference-only): weight syncs send the whole state dict.
        self.vf = mlp(obs_dim, hidden, 1)
        self.action_dist_cls = HeldNoiseGaussian if self._noise_dim else TorchDiagGaussian
        self._mode_free = self._is_mode_free()

    def _is_mode_free(self) -> bool:
        return not any(isinstance(m, MODE_DEPENDENT) for m in self.modules())

    def forward_exploration(self, batch, **kwargs):
        if self._mode_free:
            return self._forward_exploration(batch, **kwargs)
        return super().forward_exploration(batch, **kwargs)

    def forward_inference(self, batch, **kwargs):
        if self._mode_free:
            return self._forward_inference(batch, **kwargs)
        return super().forward_inference(batch, **kwargs)

    def _dist_inputs(self, obs: torch.Tensor) -> torch.Tensor:
        mean = self.pi(obs[..., :self._obs_dim])
        inputs = [mean, self.log_std.expand_as(mean)]
        if self._noise_dim:
            inputs.append(obs[..., self._obs_dim:])
        return torch.cat(inputs, dim=-1)

    def _forward(self, batch, **kwargs):
        return {Columns.ACTION_DIST_INPUTS: self._dist_inputs(batch[Columns.OBS])}

    def compute_values(self, batch, embeddings=None):
        # never the noise: a critic that saw it would explain away the action it decides
        return self.vf(batch[Columns.OBS][..., :self._obs_dim]).squeeze(-1)


class LatentMeanPolicyModule(GaussianPolicyModule):
    """The high level with its mean in the skill space (``rl.high_mean_space: latent``): the mean
    network outputs a skill z_mu, and the frozen skill prior maps it into its base space,
    mu = f(z_mu, s). The Gaussian, and with it exploration, PPO's ratios and the env's
    z = f^-1(g, s), stays in g: sampled skills are the prior's shape around z_mu, and acting
    deterministically executes z_mu itself.

    ``model_config["prior"]``: ``skills`` (the skill model's file dict, as the env gets it) and
    ``obs_normalised`` (whether the observations are already the model's normalised state; the
    flow is conditioned on that, the first ``obs_dim`` entries of the observation).
    """

    def setup(self):
        super().setup()

        prior = self.model_config["prior"]
        model = SkillModel.from_file_dict(prior["skills"]).eval().requires_grad_(False)
        # Kept out of the module's parameters and state dict (object.__setattr__ skips
        # nn.Module's registration): the flow is frozen, and ~2M weights would otherwise travel
        # with every weight sync and exported policy; it is rebuilt from model_config instead.
        object.__setattr__(self, "_flow", model.flow if prior["obs_normalised"] else model.prior)
        self._cond_dim = int(model.obs_dim)

    def _dist_inputs(self, obs: torch.Tensor) -> torch.Tensor:
        g, _ = self._flow(self.pi(obs), obs[..., :self._cond_dim])
        return torch.cat([g, self.log_std.expand_as(g)], dim=-1)
