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

The residual's burn-in. While the gate w is small the residual's actions barely change the
outcome, its Q is flat in them and its actor drifts (its noise grew from std 0.08 to ~0.4 and
BlockCollect's training success fell to 0 as w opened; docs/offpolicy.md). As residual policy
learning does (Silver et al. 2018: critic burn-in), ``ReSkillSACLearner`` trains only the
residual's critics until w reaches ``learner_config_dict["residual_actor_from_weight"]``; the
callbacks send it w after every iteration.

The order of the modules. RLlib's ``MultiAgentEpisodeReplayBuffer`` draws every module's transitions from
one generator, visiting the modules in the order of a set of their ids; a set of strings
iterates in the order of their hashes, which Python salts per process, so the same trial seed
replayed different batches from process to process, and its SAC learner samples the modules'
actions in the order of a batch built the same way. ``SortedModuleReplayBuffer`` and
``ReSkillSACLearner`` visit them in sorted order; the buffer samples each module's transitions
as RLlib does, faster (``pipeline.rl.replay.FastMultiAgentEpisodeReplayBuffer``).
"""

from __future__ import annotations

import math

import torch
from ray.rllib.algorithms.sac.torch.default_sac_torch_rl_module import DefaultSACTorchRLModule
from ray.rllib.algorithms.dqn.dqn_learner import DQNLearner
from ray.rllib.algorithms.sac.sac_catalog import SACCatalog
from ray.rllib.algorithms.sac.torch.sac_torch_learner import SACTorchLearner
from ray.rllib.core import ALL_MODULES
from ray.rllib.core.columns import Columns
from ray.rllib.core.models.configs import MLPEncoderConfig
from ray.rllib.core.rl_module.apis import TargetNetworkAPI
from ray.rllib.utils.metrics import (LAST_TARGET_UPDATE_TS, NUM_ENV_STEPS_SAMPLED_LIFETIME,
                                     NUM_TARGET_UPDATES)
from ray.rllib.core.distribution.torch.torch_distribution import (
    TorchDeterministic,
    TorchSquashedGaussian,
)

from pipeline.rl.faults import FiniteLossLearner
from pipeline.rl.hierarchy import RESIDUAL
from pipeline.rl.replay import (FastMultiAgentEpisodeReplayBuffer, one_step_train_batch,
                                only_modules)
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
    trials ~1.9x as long on 2 cores (docs/learning.md 5l). ``concat`` builds the paper's.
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


RESIDUAL_ACTOR_FROM_WEIGHT = "residual_actor_from_weight"
BURN_IN_OPTIMIZERS = ("policy", "alpha")
"""Optimizers of the residual that wait for the gate (its critics train from the start)."""


class FiniteSACLearner(FiniteLossLearner, SACTorchLearner):
    """RLlib's SAC learner, refusing a non-finite loss (``pipeline.rl.faults``), with three of
    its per-update costs cut, each doing what RLlib's code does (the same batches, gradients,
    optimizer steps and target weights, bit for bit; ``tests/test_rl_replay.py``):

    - The fast buffers' batches (``pipeline.rl.replay.FastEpisodeReplayBuffer``, and the
      multi-agent one of ``reskill_sac`` and ``spirl``) come with their numpy columns; RLlib's
      learner connector would take ~15-30 ms to gather the same from 256 one-step episodes
      (``pipeline.rl.replay.one_step_train_batch``).
    - RLlib's ``apply_gradients`` checks each of the ~40 gradients for nan/inf one tensor at a
      time, twice (~16 ms an update for SAC's 1.4M parameters here); one sum per gradient finds
      them all finite in ~0.5 ms, and then RLlib's steps follow: each gradient as it is, each
      optimizer stepped. Anything else (a nan/inf, or a sum that overflows) goes to RLlib's code.
    - Its Polyak update of the target networks builds a new state dict and copies it in; here
      the same products and sum are taken in place.
    """

    def _make_batch_if_necessary(self, training_data):
        batch = one_step_train_batch(self, training_data)
        return batch if batch is not None else super()._make_batch_if_necessary(training_data)

    def apply_gradients(self, gradients_dict) -> None:
        if self._grad_scalers is not None or self._lr_scheduler_classes is not None or any(
                grad is None for grad in gradients_dict.values()):
            return super().apply_gradients(gradients_dict)
        for pid, grad in gradients_dict.items():  # as RLlib does for finite gradients
            self._params[pid].grad = grad
        optimizers = [self.get_optimizer(module_id, name)
                      for module_id, names in self._module_optimizers.items() for name in names]
        # what RLlib checks: the gradients given, then those of every optimizer's parameters
        grads = {id(grad): grad for grad in gradients_dict.values()}
        grads.update((id(p.grad), p.grad) for optim in optimizers for group in optim.param_groups
                     for p in group["params"] if p.grad is not None)
        if grads and not bool(torch.isfinite(torch.stack(
                [grad.sum() for grad in grads.values()])).all()):
            return super().apply_gradients(gradients_dict)
        for optim in optimizers:
            optim.step()

    def after_gradient_based_update(self, *, timesteps) -> None:
        # DQNLearner's (Ray 2.60), the Polyak update in place (polyak_update)
        super(DQNLearner, self).after_gradient_based_update(timesteps=timesteps)
        timestep = timesteps.get(NUM_ENV_STEPS_SAMPLED_LIFETIME, 0)
        for module_id, module in self.module._rl_modules.items():
            config = self.config.get_config_for_module(module_id)
            if (timestep - self.last_update_ts_by_mid[module_id]
                    >= config.target_network_update_freq
                    and isinstance(module.unwrapped(), TargetNetworkAPI)):
                for main_net, target_net in module.unwrapped().get_target_network_pairs():
                    polyak_update(main_net, target_net, config.tau)
                self.metrics.log_value((module_id, NUM_TARGET_UPDATES), 1, reduce="lifetime_sum")
                self.last_update_ts_by_mid[module_id] = timestep
                self.metrics.log_value((module_id, LAST_TARGET_UPDATE_TS), timestep, reduce="max")


def polyak_update(main_net: torch.nn.Module, target_net: torch.nn.Module, tau: float) -> None:
    """RLlib's ``update_target_network``: target = tau * main + (1 - tau) * target, the same
    float32 products and sum, written into the target's tensors instead of a new state dict."""
    main = main_net.state_dict()
    with torch.no_grad():
        for name, target in target_net.state_dict().items():
            update = tau * main[name]
            target.mul_(1 - tau).add_(update)


class ReSkillSACLearner(FiniteSACLearner):
    """RLlib's SAC learner; the ``residual`` module's actor and temperature wait for the gate.

    It holds only the SAC modules (those with target networks): a PPO residual
    (``reskill_sac`` with ``residual_learner: ppo``) is in the Algorithm's module spec, for the
    env runners, but is trained by its own learner group (``pipeline.rl.algorithm.ReSkillSAC``);
    RLlib's SAC learner would fail on it (``configure_optimizers``, STACK.md).
    """

    def _make_module(self):
        module = super()._make_module()
        for module_id in [m for m in module.keys() if not isinstance(module[m], TargetNetworkAPI)]:
            module.remove_module(module_id)
        return module

    def _update(self, batch, **kwargs):
        # SAC's forward pass samples each module's actions from torch's one global stream, in
        # the order of the batch's modules, which RLlib builds from a set of their ids (string
        # hashes, salted per process): in a fixed order, a seed trains the same from process
        # to process.
        return super()._update({module_id: batch[module_id] for module_id in sorted(batch)},
                               **kwargs)


    def build(self) -> None:
        super().build()
        self._residual_weight = 0.0

    def set_residual_weight(self, w: float) -> None:
        self._residual_weight = float(w)

    def _waiting(self, module_id) -> bool:
        if module_id != RESIDUAL:
            return False
        start = self.config.get_config_for_module(module_id).learner_config_dict.get(
            RESIDUAL_ACTOR_FROM_WEIGHT, 0.0)
        return self._residual_weight < start

    def compute_gradients(self, loss_per_module, **kwargs):
        # As RLlib's SACTorchLearner, skipping a waiting residual's actor and temperature.
        grads = {}
        for module_id in set(loss_per_module) - {ALL_MODULES}:
            waiting = self._waiting(module_id)
            for name, optim in self.get_optimizers_for_module(module_id):
                loss = self._temp_losses.pop((module_id, name + "_loss"))
                if waiting and name in BURN_IN_OPTIMIZERS:
                    continue
                optim.zero_grad(set_to_none=True)
                loss.backward(retain_graph=True)
                grads.update({pid: p.grad for pid, p in
                              self.filter_param_dict_for_optimizer(self._params, optim).items()})
        assert not self._temp_losses
        return grads


class SortedModuleReplayBuffer(FastMultiAgentEpisodeReplayBuffer):
    """RLlib's multi-agent episode buffer, sampling the modules in sorted order (see above), each
    module's transitions as RLlib does, without its per-transition episode constructor
    (``pipeline.rl.replay.FastMultiAgentEpisodeReplayBuffer``)."""

    _kept_modules: frozenset | None = None
    """The modules whose transitions are stored (``keep_only``); None: all of them."""
    _added: list | None = None

    def keep_only(self, modules) -> None:
        """From now on store only ``modules``' agents' transitions (the SAC levels), and keep every
        episode ``add`` is given whole until ``take_added`` (for the learner of the others: the
        PPO residual of ``reskill_sac``, ``pipeline.rl.algorithm.ReSkillSAC``)."""
        self._kept_modules = frozenset(modules)
        self._added = []

    @property
    def added(self) -> list:
        """The episodes (whole) added since the last ``take_added``."""
        return self._added

    def take_added(self) -> list:
        """The episodes (whole) added since the last call."""
        added, self._added = self._added, []
        return added

    def add(self, episodes) -> None:
        if self._kept_modules is None:
            return super().add(episodes)
        episodes = episodes if isinstance(episodes, list) else [episodes]
        self._added.extend(episodes)
        return super().add([only_modules(episode, self._kept_modules) for episode in episodes])

    def sample(self, num_items=None, *, modules_to_sample=None, **kwargs):
        modules = sorted(modules_to_sample or self._module_to_indices)
        return super().sample(num_items, modules_to_sample=modules, **kwargs)
