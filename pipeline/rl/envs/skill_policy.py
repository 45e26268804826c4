"""The frozen skill model as the hierarchy env uses it: numpy in, numpy out, one state at a time.

The env runs on RLlib env runners that may sit on other nodes than the model file, so the model
travels inside the env config as its file dict (``SkillModel.to_file_dict()``: plain tensors and
numbers, a few hundred kB), not as a path.

Inference runs in numpy on weights exported once from the torch model, with each batch norm
(eval mode: fixed running statistics) folded into the linear layer before it. The env calls the
decoder at every task step and the flow's inverse at every skill, each on a single state: at
batch size 1, torch's per-op dispatch cost dominated (0.7 ms per decoder call, 3 ms per inverse,
a fifth of a hierarchy step; ``benchmarks/rl_throughput.py``), where the same matrix products in
numpy take a few microseconds. ``tests/test_rl_hierarchy.py`` checks both paths agree.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from pipeline.skills.model import SkillModel

Layer = tuple[np.ndarray, np.ndarray]  # (weight (in, out), bias (out,)): x @ W + b


def _linear(linear: nn.Linear, norm: nn.BatchNorm1d | None = None) -> Layer:
    weight = linear.weight.detach().double().T.clone()
    bias = linear.bias.detach().double().clone()
    if norm is not None:  # y = (x W + b - mean) * gamma / sqrt(var + eps) + beta
        scale = norm.weight.detach().double() / torch.sqrt(norm.running_var.double() + norm.eps)
        weight = weight * scale
        bias = (bias - norm.running_mean.double()) * scale + norm.bias.detach().double()
    return weight.numpy().astype(np.float32), bias.numpy().astype(np.float32)


def _hidden_layers(body: nn.Sequential) -> list[Layer]:
    """The (Linear [, BatchNorm1d], activation) blocks of ``pipeline.skills.vae.mlp``, folded."""
    modules = list(body)
    layers = []
    for i, module in enumerate(modules):
        if isinstance(module, nn.Linear):
            after = modules[i + 1] if i + 1 < len(modules) else None
            layers.append(_linear(module, after if isinstance(after, nn.BatchNorm1d) else None))
    return layers


def _mlp_layers(net: nn.Sequential) -> list[Layer]:
    return [_linear(m) for m in net if isinstance(m, nn.Linear)]


def _relu_mlp(layers: list[Layer], x: np.ndarray, negative_slope: float = 0.0) -> np.ndarray:
    for weight, bias in layers[:-1]:
        x = x @ weight + bias
        x = np.where(x > 0.0, x, negative_slope * x)
    weight, bias = layers[-1]
    return x @ weight + bias


Coupling = tuple[np.ndarray, list[Layer], list[Layer], float]  # keep mask, scale, shift, clamp


def _couplings(flow: nn.Module) -> list[Coupling]:
    return [(layer.keep.numpy().copy(), _mlp_layers(layer.scale_net),
             _mlp_layers(layer.shift_net), float(layer.scale_clamp)) for layer in flow.layers]


def _flow_inverse(couplings: list[Coupling], g: np.ndarray, s: np.ndarray) -> np.ndarray:
    """x = f^-1(g, s) of a ``ConditionalRealNVP`` for one point and one normalised state."""
    x = np.asarray(g, dtype=np.float32).copy()
    for keep, scale_net, shift_net, clamp in reversed(couplings):
        h = np.concatenate([x[keep], s])
        log_scale = clamp * np.tanh(_relu_mlp(scale_net, h) / clamp)
        x[~keep] = (x[~keep] - _relu_mlp(shift_net, h)) * np.exp(-log_scale)
    return x


_FROM_CONFIG: dict[int, tuple[dict, "FrozenSkills"]] = {}
_FROM_CONFIG_SIZE = 4  # file dicts kept (a process holds a trial's one or two skill models)


class FrozenSkills:
    def __init__(self, model: SkillModel):
        self.model = model.eval().requires_grad_(False)
        self.horizon = int(model.horizon)
        self.latent_dim = int(model.latent_dim)
        self.obs_mean = model.normalizer.mean.numpy().astype(np.float32)
        self.obs_std = model.normalizer.std.numpy().astype(np.float32)
        vae = model.vae
        self.decoder = _hidden_layers(vae.decoder_mlp.body) + [_linear(vae.decoder_head)]
        self.negative_slope = next(  # ReLU: 0
            (m.negative_slope for m in vae.decoder_mlp.body if isinstance(m, nn.LeakyReLU)), 0.0
        )
        self.couplings = _couplings(model.flow)
        self.action_couplings = _couplings(model.action_prior)
        gaussian = model.gaussian_prior
        self.gaussian = (_mlp_layers(gaussian.net), gaussian.log_std_clamp,
                         next(m.negative_slope for m in gaussian.net if isinstance(m, nn.LeakyReLU)))

    @classmethod
    def from_file(cls, path: str | Path) -> "FrozenSkills":
        return cls(SkillModel.load(path))

    def to_config(self) -> dict[str, Any]:
        return self.model.to_file_dict()

    @classmethod
    def from_config(cls, blob: dict[str, Any]) -> "FrozenSkills":
        """The model of a file dict. Envs built from one env config (an env runner's sub-envs,
        an evaluation's batch) share one instance: it is read-only, and building one took
        ~0.25 s, most of an env's construction."""
        cached = _FROM_CONFIG.get(id(blob))
        if cached is not None and cached[0] is blob:
            return cached[1]
        skills = cls(SkillModel.from_file_dict(blob))
        if len(_FROM_CONFIG) >= _FROM_CONFIG_SIZE:
            _FROM_CONFIG.pop(next(iter(_FROM_CONFIG)))
        _FROM_CONFIG[id(blob)] = (blob, skills)  # holding the blob keeps its id unique
        return skills

    def normalise(self, obs: np.ndarray) -> np.ndarray:
        """(obs - mean) / std with the statistics the model was trained with."""
        return (np.asarray(obs, dtype=np.float32) - self.obs_mean) / self.obs_std

    def decode(self, obs: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Closed-loop decoder a = decoder(s, z) for one raw state (obs,) and skill (latent,)."""
        x = np.concatenate([self.normalise(obs), np.asarray(z, dtype=np.float32)])
        for weight, bias in self.decoder[:-1]:
            x = x @ weight + bias
            x = np.where(x > 0.0, x, self.negative_slope * x)
        weight, bias = self.decoder[-1]
        return np.tanh(x @ weight + bias).astype(np.float32)

    def prior_inverse(self, g: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """z = f^-1(g, s) of the skill prior for one base-space action g (latent,) and raw state."""
        return _flow_inverse(self.couplings, g, self.normalise(obs))

    def action_prior_inverse(self, u: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """a = f^-1(u, s) of PaRRot's action prior for one base-space action u (act,), raw state."""
        return _flow_inverse(self.action_couplings, u, self.normalise(obs))

    def gaussian_prior_inverse(self, g: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """z = mu(s) + sigma(s) g of SPiRL's Gaussian prior for one base-space action and raw state."""
        layers, clamp, negative_slope = self.gaussian
        mean, log_std = np.split(_relu_mlp(layers, self.normalise(obs), negative_slope), 2)
        log_std = clamp * np.tanh(log_std / clamp)
        return (mean + np.exp(log_std) * np.asarray(g, dtype=np.float32)).astype(np.float32)
