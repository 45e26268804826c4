"""SAC modules of the off-policy hierarchy (method ``reskill_sac``): RLlib's default SAC module
with a squashed Gaussian that acts deterministically at its squashed mean, and, for the high
level, log-probabilities taken relative to the skill prior.

Both levels act in RLlib's normalised action space u in [-1, 1] (``normalize_actions``): the
env runners map u to the env's bounds, g = limit * u for the high level (``rl.high_action_limit``),
da = u for the residual. Evaluation does the same mapping (``ReSkillSACMethod.act``).

The high level's regulariser. ReSkill's prior is a bijective flow z = f^-1(g, s) with
g ~ N(0, I): the KL of the high level's policy over g to N(0, I) is its KL over z to the skill
prior p(z | s). SAC's soft value uses log pi(u | s); ``PriorRelativeSquashedGaussian`` reports
log pi(u | s) - log p(u) instead, p being N(0, I) over g expressed in u (density
N(limit u; 0, I) * limit^d). RLlib's SAC loss, unchanged, then maximises Q - alpha KL(pi || p),
and its temperature loss with ``target_entropy = -target_divergence`` steers the KL towards
the target (SPiRL's KL-regularised SAC, Pertsch et al. 2020).

RLlib's squashed Gaussian returns the pre-tanh mean from ``to_deterministic()`` (upstream issue
#51544, STACK.md); ``SquashedGaussian`` returns the squashed one.

``SquashedGaussian`` calls RLlib 2.60's private ``TorchSquashedGaussian._squash`` for its
deterministic action and ``PriorRelativeSquashedGaussian`` overrides its ``_squashed_logp``: the
distribution has no public hook for either; ``tests/test_rl_reskill_sac.py`` pins both against
RLlib's own squashing and log-probabilities.
"""

from __future__ import annotations

import math

import torch
from ray.rllib.algorithms.sac.sac_catalog import SACCatalog
from ray.rllib.algorithms.sac.torch.default_sac_torch_rl_module import (
    DefaultSACTorchRLModule,
)
from ray.rllib.core.columns import Columns
from ray.rllib.core.distribution.torch.torch_distribution import (
    TorchDeterministic,
    TorchSquashedGaussian,
)
from ray.rllib.core.models.configs import MLPEncoderConfig

from pipeline.rl.rllib_overrides import check_rllib

check_rllib()  # this module overrides private RLlib methods: fail on an unchecked Ray

PRIOR_LIMIT = "prior_limit"
"""``model_config`` key of a module whose log-probs are relative to N(0, I) over limit * u."""

FIXED_STD = "fixed_std"
"""``model_config`` key: with ``log_std_init``, keep the log-std there (state-independent, never
trained); the actor learns only its mean."""

Q_NETWORK = "q_network"
"""``model_config`` key of ``SACQCatalog``: ``concat`` (one MLP on [s, a]) or ``multi_stream``."""

LOG_STD_INIT = "log_std_init"
"""``model_config`` key: start the policy at mean ~0 with this (pre-tanh) log-std, as the PPO
residual does; RLlib's head starts at log-std ~0, a residual noise that wrecks the decoded
skills once the gate opens."""

class SquashedGaussian(TorchSquashedGaussian):
    """RLlib's squashed Gaussian, deterministic at tanh(mean) (rescaled to its bounds)."""

    def to_deterministic(self) -> TorchDeterministic:
        return TorchDeterministic(loc=self._squash(self.loc))

class PriorRelativeSquashedGaussian(SquashedGaussian):
    """Log-probs relative to N(0, I) over g = ``limit`` * u: log pi(u) - log p(u)."""

    limit: float = 1.0

    def _squashed_logp(self, unsquashed: torch.Tensor) -> torch.Tensor:
        u = self._squash(unsquashed)
        g = self.limit * u
        dim = u.shape[-1]
        log_prior = (-0.5 * (g ** 2).sum(-1) - 0.5 * dim * math.log(2.0 * math.pi)
                     + dim * math.log(self.limit))
        return super()._squashed_logp(unsquashed) - log_prior

def prior_relative(limit: float) -> type[PriorRelativeSquashedGaussian]:
    """The prior-relative distribution class for the high-level action limit ``limit``."""
    return type(f"PriorRelativeSquashedGaussian_{limit:g}", (PriorRelativeSquashedGaussian,),
                {"limit": float(limit)})

class ConcatQEncoder(torch.nn.Module):
    """The SAC paper's Q-function input (Haarnoja et al. 2018; SpinningUp, CleanRL): one MLP on
    the concatenated [s, a], in place of RLlib's multi-stream encoder."""

    def __init__(self, mlp: torch.nn.Module):
        super().__init__()
        self.mlp = mlp

    def forward(self, batch: dict, **kwargs) -> dict:
        joint = torch.cat([batch[Columns.OBS], batch[Columns.ACTIONS]], dim=-1)
        return self.mlp({Columns.OBS: joint})

def sac_model_config(level, **extra) -> dict:
    """The ``model_config`` of a SAC module built by ``SACQCatalog`` from one method's section
    (``hidden``, ``q_network``): ReLU MLPs, no extra head layers; ``extra`` adds keys."""
    return {"fcnet_hiddens": list(level.hidden), "fcnet_activation": "relu",
            "head_fcnet_hiddens": [], "head_fcnet_activation": None,
            Q_NETWORK: level.q_network, **extra}

class SACQCatalog(SACCatalog):
    """RLlib's SAC catalog, whose continuous Q-functions follow ``model_config["q_network"]``.

    RLlib 2.60 encodes s and a by separate MLPs (``fcnet_hiddens`` each) and fuses them by a
    dense tanh network (``fusionnet_hiddens``, [256, 256] by default, each layer seeing both
    embeddings again): ~9x the multiply-adds of the SAC paper's Q at [256, 256], and flat SAC's
    trials ~1.9x as long on 2 cores (docs/decisions.md#sac-q-network). ``concat`` builds the paper's.
    """

    def _build_qf_encoder_continuous(self, framework: str):
        choice = self._model_config_dict.get(Q_NETWORK, "multi_stream")
        if choice == "multi_stream":
            return super()._build_qf_encoder_continuous(framework)
        if choice != "concat":
            raise ValueError(f"model_config[{Q_NETWORK!r}] = {choice!r}: expected 'concat' or "
                             "'multi_stream'")
        spaces = (self.observation_space, self.action_space)
        if any(len(getattr(space, "shape", ()) or ()) != 1 for space in spaces):
            raise ValueError(f"{Q_NETWORK} 'concat' needs 1-D Box observations and actions, "
                             f"got {self.observation_space} and {self.action_space}")
        hidden = self._model_config_dict["fcnet_hiddens"]
        activation = self._model_config_dict["fcnet_activation"]
        mlp = MLPEncoderConfig(
            input_dims=[self.observation_space.shape[0] + self.action_space.shape[0]],
            hidden_layer_dims=hidden[:-1], hidden_layer_activation=activation,
            output_layer_dim=self.latent_dims[0], output_layer_activation=activation,
        )
        return ConcatQEncoder(mlp.build(framework=framework))

class HierarchySACModule(DefaultSACTorchRLModule):
    """RLlib's default SAC module (twin Q, target networks, learned temperature) acting with
    ``SquashedGaussian``; with ``model_config["prior_limit"]`` its training log-probs are
    prior-relative (the high level of ``reskill_sac``)."""

    def setup(self):
        super().setup()
        self.action_dist_cls = SquashedGaussian
        limit = self.model_config.get(PRIOR_LIMIT)
        self._train_dist_cls = prior_relative(limit) if limit else SquashedGaussian
        if self.model_config.get(LOG_STD_INIT) is not None:
            self._start_near_zero(float(self.model_config[LOG_STD_INIT]),
                                  fixed=bool(self.model_config.get(FIXED_STD)))

    def _start_near_zero(self, log_std: float, fixed: bool) -> None:
        last = [m for m in self.pi.modules() if isinstance(m, torch.nn.Linear)][-1]
        dim = last.out_features // 2  # the head's outputs: mean, then log-std
        with torch.no_grad():
            last.weight.mul_(0.01)
            last.bias[:dim] = 0.0
            last.bias[dim:] = log_std
            if fixed:
                last.weight[dim:] = 0.0
        if fixed:  # the log-std rows never get a gradient: Adam leaves them where they are
            mask = torch.ones_like(last.bias)
            mask[dim:] = 0.0
            last.weight.register_hook(lambda grad: grad * mask[:, None])
            last.bias.register_hook(lambda grad: grad * mask)

    def get_train_action_dist_cls(self):
        return self._train_dist_cls
