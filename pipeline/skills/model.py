"""``SkillModel``: the VAE skill embedding + the conditional real NVP prior + state normalisation,
saved to and loaded from one self-describing file.

What the downstream RL agent calls (raw observations in, normalisation happens inside)::

    from pipeline.skills import SkillModel
    model = SkillModel.load("models/skills/block/skill_model.pt")   # eval mode, frozen
    z = model.prior.inverse(g, obs)        # high-level action g (B, 4) + state (B, obs) -> skill z
    a = model.decode(obs_t, z)             # closed-loop decoder: state at step t + z -> action
    z = model.prior.sample(obs)            # a skill from p(z | s)
    g, log_det = model.prior.forward(z, obs)
    z = model.raw_gaussian_prior.inverse(g, obs)   # SPiRL's Gaussian p(z | s), the same API
    a = model.raw_action_prior.inverse(u, obs)     # PaRRot's behaviour prior p(a | s): one step
    mu, logvar = model.encode(obs_window, act_window)   # (B, H, obs), (B, H, act)

Model file format (``torch.save`` of a plain dict; read with ``torch.load(path,
weights_only=True)``, no pickled classes)::

    {
      "format": "reskill.skill_model",     # identifies the file
      "format_version": 2,                 # 2: + SPiRL's and PaRRot's priors (1 is refused)
      "config": {                          # everything needed to rebuild the networks
        "obs_dim": int, "act_dim": int, "latent_dim": int, "horizon": int,
        "encoder_lstm_hidden": int, "encoder_mlp": [int], "decoder_mlp": [int],
        "activation": "relu" | "leaky_relu", "batch_norm": bool,
        "flow_layers": int, "flow_hidden": int, "flow_hidden_layers": int,
        "flow_scale_clamp": float, "normalize_observations": bool,
        "gaussian_prior_hidden": [int], "action_prior_hidden": int,
      },
      "normalization": {"mean": [float] * obs_dim, "std": [float] * obs_dim},
                                            # states are fed as (obs - mean) / std
                                            # (mean 0 / std 1 when normalisation is off)
      "state_dict": {name: tensor},        # SkillModel.state_dict() (VAE, flow, Gaussian prior,
                                            # action prior, the stats)
      "state_sha256": str,                 # state_digest(state_dict): checked on load
      "dataset": {                         # what it was trained on
        "name": str, "manifest_sha256": str,     # sha256 of the data set's manifest.json file
        "fingerprint": str, "trajectories": int, "rows": int, ...
      },
      "training": {...},                   # params of the run, final metrics, seed, git commit
    }
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import torch
from torch import nn

from pipeline.skills.flow import ConditionalRealNVP, standard_normal_log_prob
from pipeline.skills.gaussian_prior import GaussianSkillPrior
from pipeline.skills.vae import SkillVAE, kl_to_standard_normal

FORMAT = "reskill.skill_model"
FORMAT_VERSION = 2
MODEL_FILE = "skill_model.pt"

CONFIG_KEYS = (
    "obs_dim", "act_dim", "latent_dim", "horizon", "encoder_lstm_hidden", "encoder_mlp",
    "decoder_mlp", "activation", "batch_norm", "flow_layers", "flow_hidden",
    "flow_hidden_layers", "flow_scale_clamp", "normalize_observations", "gaussian_prior_hidden",
    "action_prior_hidden",
)


def model_config(skills_params, obs_dim: int, act_dim: int) -> dict[str, Any]:
    """The file's ``config`` block from ``pipeline.config.SkillsParams`` and the data's sizes."""
    p = skills_params
    return {
        "obs_dim": int(obs_dim), "act_dim": int(act_dim), "latent_dim": p.latent_dim,
        "horizon": p.horizon, "encoder_lstm_hidden": p.encoder_lstm_hidden,
        "encoder_mlp": list(p.encoder_mlp), "decoder_mlp": list(p.decoder_mlp),
        "activation": p.activation, "batch_norm": p.batch_norm, "flow_layers": p.flow_layers,
        "flow_hidden": p.flow_hidden, "flow_hidden_layers": p.flow_hidden_layers,
        "flow_scale_clamp": float(p.flow_scale_clamp),
        "normalize_observations": p.normalize_observations,
        "gaussian_prior_hidden": list(p.gaussian_prior_hidden),
        "action_prior_hidden": p.action_prior_hidden,
    }


class ObsNormalizer(nn.Module):
    def __init__(self, obs_dim: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(obs_dim))
        self.register_buffer("std", torch.ones(obs_dim))

    def set(self, mean, std) -> None:
        self.mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.std.copy_(torch.as_tensor(std, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs - self.mean) / self.std


class RawStatePrior:
    """A skill prior on raw observations: ``model.prior`` (the flow) and
    ``model.raw_gaussian_prior`` (SPiRL's Gaussian). Same API as ``ConditionalRealNVP``."""

    def __init__(self, model: "SkillModel", prior: nn.Module):
        self._m = model
        self._prior = prior

    def forward(self, z: torch.Tensor, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(z, raw state) -> (g, log |det dg/dz|)."""
        return self._prior(z, self._m.normalizer(s))

    __call__ = forward

    def inverse(self, g: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """(g, raw state) -> z = f^-1(g, s)."""
        return self._prior.inverse(g, self._m.normalizer(s))

    def sample(self, s: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return self._prior.sample(self._m.normalizer(s), generator=generator)

    def log_prob(self, z: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        return self._prior.log_prob(z, self._m.normalizer(s))


def state_digest(state_dict: dict[str, torch.Tensor]) -> str:
    """SHA-256 over every tensor's name, dtype, shape and bytes, in name order: a flipped bit
    anywhere in the weights changes it (torch's zip reader checks no checksum of its own)."""

    digest = hashlib.sha256()
    for name in sorted(state_dict):
        tensor = state_dict[name].detach().cpu().contiguous()
        digest.update(f"{name}|{tensor.dtype}|{tuple(tensor.shape)}|".encode())
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes() if tensor.numel() else b"")
    return digest.hexdigest()


class SkillModel(nn.Module):
    def __init__(self, config: dict[str, Any]):
        super().__init__()
        missing = [k for k in CONFIG_KEYS if k not in config]
        if missing:
            raise ValueError(f"skill model config lacks {', '.join(missing)}")
        self.config = {k: config[k] for k in CONFIG_KEYS}
        c = self.config
        self.horizon, self.latent_dim = c["horizon"], c["latent_dim"]
        self.obs_dim, self.act_dim = c["obs_dim"], c["act_dim"]
        self.normalizer = ObsNormalizer(c["obs_dim"])
        self.vae = SkillVAE(
            c["obs_dim"], c["act_dim"], c["latent_dim"], c["encoder_lstm_hidden"],
            tuple(c["encoder_mlp"]), tuple(c["decoder_mlp"]), c["activation"], c["batch_norm"],
        )
        self.flow = ConditionalRealNVP(
            c["latent_dim"], c["obs_dim"], c["flow_layers"], c["flow_hidden"],
            c["flow_hidden_layers"], c["flow_scale_clamp"],
        )
        # The baselines' priors are built on a forked RNG: the VAE's and the flow's
        # initialisation and training noise are the same as in a model without them (format 1).
        with torch.random.fork_rng(devices=[]):
            self.gaussian_prior = GaussianSkillPrior(  # SPiRL's p(z | s)
                c["latent_dim"], c["obs_dim"], c["gaussian_prior_hidden"], c["flow_scale_clamp"])
            self.action_prior = ConditionalRealNVP(  # PaRRot's single-step p(a | s)
                c["act_dim"], c["obs_dim"], c["flow_layers"], c["action_prior_hidden"],
                c["flow_hidden_layers"], c["flow_scale_clamp"])
        self.prior = RawStatePrior(self, self.flow)
        self.raw_gaussian_prior = RawStatePrior(self, self.gaussian_prior)
        self.raw_action_prior = RawStatePrior(self, self.action_prior)
        self.dataset: dict[str, Any] = {}
        self.training_info: dict[str, Any] = {}

    # --- the API on raw observations -------------------------------------------------------

    def encode(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Windows (B, H, obs), (B, H, act) -> posterior mean and log-variance (B, latent)."""
        return self.vae.encode(self.normalizer(obs), act)

    def decode(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Closed-loop decoder: state(s) (..., obs) and skill(s) (..., latent) -> action(s)."""
        return self.vae.decode(self.normalizer(obs), z)

    def losses(self, obs: torch.Tensor, act: torch.Tensor, beta: float,
               gaussian_prior_loss: str = "nll",
               action_prior_steps: int | None = None) -> dict[str, torch.Tensor]:
        """The joint training objective on a batch of raw windows.

        ``loss = recon_mse + beta * kl + prior_nll + gaussian_prior_loss + action_prior_nll``;
        the flow sees the sampled z detached, so its loss moves only the flow (the paper's
        stopped gradient into z); SPiRL's Gaussian prior sees the posterior detached, fitted by
        the NLL of the detached sample (``gaussian_prior_loss = "nll"``, SPiRL's default) or by
        KL(sg(q) || p(z | s_0)) (``"kl"``, its alternative): either moves only it; PaRRot's
        action prior fits (s_t, a_t) pairs of the windows, -log p(a | s): every step, or with
        ``action_prior_steps`` = n only n per window, at offsets (k + j) mod H for the k-th window
        of the batch, j < n (no random draw, so the other parts train to the same weights).
        """
        s = self.normalizer(obs)
        mu, logvar = self.vae.encode(s, act)
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar)
        recon = self.vae.decode_window(s, z)
        recon_mse = (recon - act).pow(2).mean()
        kl = kl_to_standard_normal(mu, logvar).mean()
        prior_nll = -self.flow.log_prob(z.detach(), s[:, 0]).mean()
        if gaussian_prior_loss == "nll":
            gaussian = -self.gaussian_prior.log_prob(z.detach(), s[:, 0]).mean()
        elif gaussian_prior_loss == "kl":
            gaussian = self.gaussian_prior.kl_from_posterior(mu.detach(), logvar.detach(),
                                                             s[:, 0]).mean()
        else:
            raise ValueError(f"gaussian_prior_loss = {gaussian_prior_loss!r}: expected nll or kl")
        action_prior_nll = -self.action_prior.log_prob(*_steps_per_window(
            act, s, action_prior_steps)).mean()
        loss = recon_mse + beta * kl + prior_nll + gaussian + action_prior_nll
        return {"loss": loss, "recon_mse": recon_mse, "kl": kl, "prior_nll": prior_nll,
                "gaussian_prior_loss": gaussian, "action_prior_nll": action_prior_nll}

    @torch.no_grad()
    def evaluate(self, obs: torch.Tensor, act: torch.Tensor, batch_size: int = 1024) -> dict:
        """Validation metrics (eval mode; z = posterior mean), averaged over windows:
        ``recon_mse``, ``prior_nll`` (-log p(mu | s_0) under the flow), ``gaussian_prior_nll``
        (the same under SPiRL's Gaussian prior) and ``normal_nll`` (-log N(mu; 0, I), the same
        skills under the VAE's fixed prior), ``kl``; per step, ``action_prior_nll`` (-log p(a | s)
        under PaRRot's action prior) and ``action_normal_nll`` (the same actions under N(0, I))."""
        was_training = self.training
        self.eval()
        sums = {"recon_mse": 0.0, "prior_nll": 0.0, "gaussian_prior_nll": 0.0, "normal_nll": 0.0,
                "kl": 0.0, "action_prior_nll": 0.0, "action_normal_nll": 0.0}
        n = obs.shape[0]
        for i in range(0, n, batch_size):
            o, a = obs[i:i + batch_size], act[i:i + batch_size]
            s = self.normalizer(o)
            mu, logvar = self.vae.encode(s, a)
            recon = self.vae.decode_window(s, mu)
            sums["recon_mse"] += (recon - a).pow(2).mean(dim=(1, 2)).sum().item()
            sums["prior_nll"] += -self.flow.log_prob(mu, s[:, 0]).sum().item()
            sums["gaussian_prior_nll"] += -self.gaussian_prior.log_prob(mu, s[:, 0]).sum().item()
            # per window: the mean over its H steps, so that every sum is over windows
            sums["action_prior_nll"] += -self.action_prior.log_prob(a, s).mean(-1).sum().item()
            sums["action_normal_nll"] += -standard_normal_log_prob(a).mean(-1).sum().item()
            sums["normal_nll"] += -standard_normal_log_prob(mu).sum().item()
            sums["kl"] += kl_to_standard_normal(mu, logvar).sum().item()
        self.train(was_training)
        return {k: v / n for k, v in sums.items()}

    # --- the file ----------------------------------------------------------------------------

    def to_file_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "config": dict(self.config),
            "normalization": {
                "mean": [float(x) for x in self.normalizer.mean],
                "std": [float(x) for x in self.normalizer.std],
            },
            "state_dict": (state := {k: v.detach().cpu().clone()
                                     for k, v in self.state_dict().items()}),
            "state_sha256": state_digest(state),
            "dataset": dict(self.dataset),
            "training": dict(self.training_info),
        }

    def save(self, path: str | Path) -> Path:
        """Write the self-describing model file (atomically: temp name, then rename)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        torch.save(self.to_file_dict(), tmp)
        tmp.replace(path)
        return path

    @classmethod
    def from_file_dict(cls, blob: dict[str, Any]) -> "SkillModel":
        if blob.get("format") != FORMAT:
            raise ValueError(f"not a skill model file (format = {blob.get('format')!r})")
        if blob.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"skill model format version {blob.get('format_version')} "
                             f"is not supported (this code reads {FORMAT_VERSION}: version 2 "
                             f"added SPiRL's Gaussian prior); train it again with "
                             f"`dvc repro skills@<data set>`")
        # files written before the checksum existed have none; any other file must match it
        if "state_sha256" in blob and state_digest(blob["state_dict"]) != blob["state_sha256"]:
            raise ValueError("its weights do not match the checksum stored with them "
                             "(the file is corrupt)")
        model = cls(blob["config"])
        model.load_state_dict(blob["state_dict"])
        model.dataset = dict(blob.get("dataset", {}))
        model.training_info = dict(blob.get("training", {}))
        return model

    @classmethod
    def load(cls, path: str | Path, map_location: str | torch.device = "cpu",
             frozen: bool = True) -> "SkillModel":
        """Load a model file (``torch.load(weights_only=True)``); eval mode, frozen by default."""
        path = Path(path)
        if path.is_dir():
            path = path / MODEL_FILE
        blob = torch.load(path, map_location=map_location, weights_only=True)
        model = cls.from_file_dict(blob)
        model.eval()
        if frozen:
            model.requires_grad_(False)
        return model


def _steps_per_window(act: torch.Tensor, s: torch.Tensor,
                      n: int | None) -> tuple[torch.Tensor, torch.Tensor]:
    """(a, s) pairs of a batch of windows (B, H, .): every step (``n`` None or H), else n steps of
    each window, at offsets (k + j) mod H for window k and j < n, so that every offset is fitted
    equally often across a batch."""
    B, H = act.shape[:2]
    if n is None or n >= H:
        return act, s
    offsets = (torch.arange(B)[:, None] + torch.arange(n)[None, :]) % H
    rows = torch.arange(B)[:, None]
    return act[rows, offsets], s[rows, offsets]
