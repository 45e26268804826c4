"""Joint training of the VAE skill embedding and the skill prior (CleanRL-style: top to bottom).

    loss = MSE(decoded actions, actions) + beta * KL(q(z | s, a) || N(0, I))     # the VAE
         + NLL of the sampled z under the flow, conditioned on s_0, z detached   # the prior
         + NLL of the detached z under p_Gauss(z | s_0) (or KL(sg(q) || p_Gauss)) # SPiRL's prior
         + NLL of every (s_t, a_t) under a single-step flow p(a | s)             # PaRRot's prior

Two Adam optimisers (VAE: ``lr``; priors: ``prior_lr`` with optional per-epoch exponential decay)
step on one backward pass: each prior's loss reaches only that prior (z and q are detached) and
the VAE's loss only the VAE. Everything random is seeded from ``seeds`` (``stage_seeds``): torch's
initialisation and reparameterisation noise, the split, the fixed validation windows and the
order of training windows.

With a ``checkpoint`` path, the state of training (weights, both Adams, the scheduler, every RNG,
the history) is written there atomically after each epoch, stamped with ``fingerprint``; a later
call given that state (``resume=read_checkpoint(path, fingerprint)``) goes on after its last
finished epoch, and the resumed model is the one an uninterrupted run gives. A non-finite loss stops training with ``NonFiniteLoss`` before the
step that would spread it, leaving the last good checkpoint in place.
"""

from __future__ import annotations

import math
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.skills import windows as W
from pipeline.skills.model import SkillModel, model_config

STAGE_KEY = zlib.crc32(b"skills")
CHECKPOINT_FORMAT = "reskill-skills-checkpoint"
LOSS_NAMES = ("loss", "recon_mse", "kl", "prior_nll", "gaussian_prior_loss", "action_prior_nll")


class NonFiniteLoss(FloatingPointError):
    """A loss of skill training is nan or inf; the message names the epoch, batch and loss."""


def derive_seeds(root_seed: int, stage_key: int, dataset: str,
                 names: tuple[str, ...]) -> dict[str, int]:
    """Independent named seeds of one stage (``stage_key``) on ``dataset``, from ``run.seed``."""
    seq = np.random.SeedSequence(entropy=root_seed,
                                 spawn_key=(stage_key, zlib.crc32(dataset.encode())))
    return {n: int(c.generate_state(1, np.uint32)[0]) for n, c in zip(names, seq.spawn(len(names)))}


def stage_seeds(root_seed: int, dataset: str) -> dict[str, int]:
    """Independent seeds of the skills stage of ``dataset``, derived from ``run.seed``."""
    return derive_seeds(root_seed, STAGE_KEY, dataset,
                        ("torch", "split", "validation", "order", "exploration", "figure"))


@dataclass
class TrainResult:
    model: SkillModel
    history: list[dict[str, float]]
    summary: dict[str, float]
    train: W.Trajectories
    val: W.Trajectories
    val_starts: np.ndarray = field(repr=False)
    resumed_after_epoch: int = 0  # the checkpoint's last finished epoch (0: trained from scratch)


def make_optimisers(model: SkillModel, p) -> tuple[torch.optim.Adam, torch.optim.Adam]:
    """The VAE's Adam, and the priors' (the flow, then SPiRL's Gaussian prior and PaRRot's action
    prior: one parameter group each, so the flow's steps are those of an Adam of its own) at
    their learning rate."""
    return (torch.optim.Adam(model.vae.parameters(), lr=p.lr),
            torch.optim.Adam([{"params": model.flow.parameters()},
                              {"params": model.gaussian_prior.parameters()},
                              {"params": model.action_prior.parameters()}], lr=p.prior_lr))


def train_step(model: SkillModel, vae_opt, prior_opt, obs: torch.Tensor, act: torch.Tensor,
               beta: float, gaussian_prior_loss: str = "nll",
               action_prior_steps: int | None = None) -> dict[str, torch.Tensor]:
    """One SGD step on a batch of windows: the joint loss, one backward pass, both Adams."""
    losses = model.losses(obs, act, beta, gaussian_prior_loss, action_prior_steps)
    if not torch.isfinite(losses["loss"]):  # the sum of the others: one check per batch
        raise NonFiniteLoss(", ".join(f"{name} = {losses[name].item()}" for name in LOSS_NAMES
                                      if not torch.isfinite(losses[name])))
    vae_opt.zero_grad(set_to_none=True)
    prior_opt.zero_grad(set_to_none=True)
    losses["loss"].backward()
    vae_opt.step()
    prior_opt.step()
    return losses


def train_skill_model(
    trajs: W.Trajectories,
    p,  # pipeline.config.SkillsParams
    seeds: dict[str, int],
    on_epoch: Callable[[dict[str, float]], None] | None = None,
    progress: bool = False,
    checkpoint: Path | None = None,
    fingerprint: str = "",
    checkpoint_extra: dict[str, Any] | None = None,
    resume: dict[str, Any] | None = None,
) -> TrainResult:
    torch.manual_seed(seeds["torch"])
    H = p.horizon

    # --- data: split by trajectory, normalisation, fixed validation windows ---
    train_t, val_t = W.split_by_trajectory(trajs, H, p.val_fraction,
                                           np.random.default_rng(seeds["split"]))
    val_starts = W.validation_starts(val_t, H, p.val_windows,
                                     np.random.default_rng(seeds["validation"]))
    val_obs, val_act = (torch.from_numpy(x) for x in W.gather(val_t, val_starts, H))
    order_rng = np.random.default_rng(seeds["order"])

    # --- model and optimisers ---
    model = SkillModel(model_config(p, trajs.obs_dim, trajs.act_dim))
    if p.normalize_observations:
        model.normalizer.set(*W.normalization_stats(train_t))
    vae_opt, prior_opt = make_optimisers(model, p)
    prior_sched = torch.optim.lr_scheduler.ExponentialLR(prior_opt, gamma=p.prior_lr_decay)

    # the baseline a reconstruction has to beat: the training set's mean action at every step
    mean_action = torch.from_numpy(trajs.act[W.rows(train_t)].mean(0))
    mean_action_mse = (val_act - mean_action).pow(2).mean().item()

    history: list[dict[str, float]] = []
    windows_seen, train_seconds, done = 0, 0.0, 0
    state = resume
    if state is not None:
        model.load_state_dict(state["model"])
        vae_opt.load_state_dict(state["vae_opt"])
        prior_opt.load_state_dict(state["prior_opt"])
        prior_sched.load_state_dict(state["prior_sched"])
        order_rng.bit_generator.state = state["order_rng"]
        torch.set_rng_state(state["torch_rng"])
        history, done = list(state["history"]), int(state["epoch"])
        windows_seen, train_seconds = int(state["windows_seen"]), float(state["train_seconds"])
    epochs = range(done + 1, p.epochs + 1)
    if progress:
        from tqdm import tqdm

        epochs = tqdm(epochs, desc="skills", unit="epoch")
    for epoch in epochs:
        model.train()
        starts = W.sample_starts(train_t, H, p.windows_per_trajectory, order_rng)
        sums = dict.fromkeys(LOSS_NAMES, 0.0)
        n_epoch = 0
        t0 = time.perf_counter()
        for i in range(0, len(starts), p.batch_size):
            batch = starts[i:i + p.batch_size]
            if len(batch) < 2:  # batch norm needs two samples
                continue
            obs, act = (torch.from_numpy(x) for x in W.gather(train_t, batch, H))
            try:
                losses = train_step(model, vae_opt, prior_opt, obs, act, p.beta,
                                    p.gaussian_prior_loss, p.action_prior_steps_per_window)
            except NonFiniteLoss as err:
                kept = f"; the checkpoint of epoch {done} is kept" if done and checkpoint else ""
                raise NonFiniteLoss(f"skill training, epoch {epoch}, batch "
                                    f"{i // p.batch_size + 1}: {err}{kept}") from None
            for k in sums:
                sums[k] += losses[k].item() * len(batch)
            n_epoch += len(batch)
        seconds = time.perf_counter() - t0
        train_seconds += seconds
        windows_seen += n_epoch
        prior_lr = prior_opt.param_groups[0]["lr"]
        prior_sched.step()

        val = model.evaluate(val_obs, val_act)
        row = {"epoch": epoch}
        row.update({f"train_{k}": v / max(n_epoch, 1) for k, v in sums.items()})
        row.update({f"val_{k}": v for k, v in val.items()})
        row.update({"windows_per_s": n_epoch / max(seconds, 1e-9), "prior_lr": prior_lr})
        history.append(row)
        done = epoch
        if checkpoint is not None:
            save_checkpoint(checkpoint, {
                "format": CHECKPOINT_FORMAT, "fingerprint": fingerprint, "epoch": epoch,
                "model": model.state_dict(), "vae_opt": vae_opt.state_dict(),
                "prior_opt": prior_opt.state_dict(), "prior_sched": prior_sched.state_dict(),
                "order_rng": order_rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
                "history": history, "windows_seen": windows_seen, "train_seconds": train_seconds,
                "extra": dict(checkpoint_extra or {}),
            })
        if on_epoch is not None:
            on_epoch(row)
        if progress:
            epochs.set_postfix(recon=f"{row['val_recon_mse']:.4f}",
                               nll=f"{row['val_prior_nll']:.2f}")

    model.eval()
    last = history[-1]
    summary = {
        "val_recon_mse": last["val_recon_mse"],
        "val_mean_action_mse": mean_action_mse,
        "val_prior_nll": last["val_prior_nll"],
        "val_gaussian_prior_nll": last["val_gaussian_prior_nll"],
        "val_action_prior_nll": last["val_action_prior_nll"],
        "val_action_normal_nll": last["val_action_normal_nll"],
        "val_normal_nll": last["val_normal_nll"],
        "val_kl": last["val_kl"],
        "train_windows": windows_seen,
        "train_seconds": train_seconds,
        "train_windows_per_s": windows_seen / max(train_seconds, 1e-9),
        "train_trajectories": len(train_t),
        "val_trajectories": len(val_t),
        "val_windows": len(val_starts),
    }
    return TrainResult(model, history, summary, train_t, val_t, val_starts,
                       resumed_after_epoch=int(state["epoch"]) if state is not None else 0)


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Write ``state`` to ``path`` atomically (temp name, then rename): a kill mid-write leaves
    the previous checkpoint."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(state, tmp)
    tmp.replace(path)


def read_checkpoint(path: Path | None, fingerprint: str) -> dict[str, Any] | None:
    """The checkpoint at ``path`` if it belongs to ``fingerprint`` (same params and data) and is
    readable; else None (training starts over; an unreadable one is not worth a failure)."""
    if path is None or not Path(path).exists():
        return None
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:  # truncated by a crash of the file system, or another format
        return None
    if (not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT
            or state.get("fingerprint") != fingerprint
            or not all(math.isfinite(v) for row in state["history"] for v in row.values())):
        return None
    return state
