"""Behaviour cloning on a collection data set: the start of the ``bc_finetune`` baseline.

The policy is the mean network of the PPO policy module (``pipeline.rl.modules.ppo.mlp``: tanh
hidden layers, ``bc.hidden``), fitted by mean squared error to the data set's executed actions
(every row of every kept trajectory, read through ``pipeline.data``), on inputs normalised with
the statistics of the data set's skill model: the same inputs the flat methods' env gives the
policy (``pipeline.rl.envs.task_env.FlatTaskEnv``). Validation is on held-out trajectories; the
epoch with the lowest validation error is kept.

The policy file (``models/bc/<dataset>/policy.pt``, the DVC output of ``bc@<dataset>``) is
weights-only: ``torch.load(weights_only=True)`` reads it, and it carries its config, the
normalisation it was trained with and its fit.
"""

from __future__ import annotations

import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.data.shards import write_json_atomic
from pipeline.skills import windows as W
from pipeline.skills.model import SkillModel
from pipeline.skills.train import derive_seeds

FORMAT = "reskill-bc-policy"
FORMAT_VERSION = 1
STAGE_KEY = zlib.crc32(b"bc")


def stage_seeds(root_seed: int, dataset: str) -> dict[str, int]:
    """Independent seeds of the BC stage of ``dataset``, derived from ``run.seed``."""

    return derive_seeds(root_seed, STAGE_KEY, dataset, ("torch", "split", "order"))


def fit(obs: np.ndarray, act: np.ndarray, train_rows: np.ndarray, val_rows: np.ndarray,
        bc, seeds: dict[str, int], progress=None) -> tuple[dict, dict[str, Any], list[dict]]:
    """Fit the policy; returns (best state dict, summary, per-epoch history). ``obs`` are
    normalised states, ``bc`` the ``bc`` params section."""
    from pipeline.rl.modules.ppo import mlp  # RLlib's module classes: only where a policy is fit

    torch.manual_seed(seeds["torch"])
    policy = mlp(obs.shape[1], list(bc.hidden), act.shape[1])
    optimizer = torch.optim.Adam(policy.parameters(), lr=bc.lr)
    x, y = torch.from_numpy(np.array(obs, np.float32)), torch.from_numpy(np.array(act, np.float32))
    x_val, y_val = x[val_rows], y[val_rows]
    order_rng = np.random.default_rng(seeds["order"])
    baseline = float(((y_val - y[train_rows].mean(0)) ** 2).mean())
    best, best_val, history = None, float("inf"), []
    for epoch in range(1, bc.epochs + 1):
        started = time.perf_counter()
        policy.train()
        total, count = 0.0, 0
        for batch in np.array_split(order_rng.permutation(train_rows),
                                    max(1, len(train_rows) // bc.batch_size)):
            loss = ((policy(x[batch]) - y[batch]) ** 2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total, count = total + float(loss.detach()) * len(batch), count + len(batch)
        with torch.no_grad():
            val = float(((policy(x_val) - y_val) ** 2).mean())
        if not np.isfinite(val):
            raise FloatingPointError(f"bc: validation MSE is {val} at epoch {epoch}")
        history.append({"epoch": epoch, "train_mse": total / count, "val_mse": val,
                        "seconds": time.perf_counter() - started})
        if val < best_val:
            best_val = val
            best = {k: v.detach().clone() for k, v in policy.state_dict().items()}
        if progress is not None:
            progress(epoch, history[-1])
    summary = {"val_mse": best_val, "val_mean_action_mse": baseline,
               "best_epoch": int(min(history, key=lambda h: h["val_mse"])["epoch"]),
               "train_rows": int(len(train_rows)), "val_rows": int(len(val_rows))}
    return best, summary, history


def save_policy(path: Path, state_dict: dict, config: dict, normalization: dict,
                summary: dict) -> Path:
    """Write the weights-only policy file atomically (temp name, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save({"format": FORMAT, "format_version": FORMAT_VERSION, "config": dict(config),
                "normalization": dict(normalization), "state_dict": state_dict,
                "fit": dict(summary)}, tmp)
    tmp.replace(path)
    return path


def load_policy(path: str | Path) -> dict[str, Any]:
    """The policy file as a dict (``state_dict``: the ``mlp`` weights); raises ``ValueError``
    naming the file when it is not a BC policy of this format version."""
    path = Path(path)
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # truncated, corrupt, or not a torch file
        raise ValueError(f"{path}: not a readable BC policy file ({err})") from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise ValueError(f"{path}: not a BC policy file")
    if blob.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path}: BC policy format version {blob.get('format_version')} is not "
                         f"supported (this code reads {FORMAT_VERSION}); run `dvc repro bc@...`")
    return blob


def run_bc_stage(params, dataset: str, data_dir: Path, skills_file: Path, out_dir: Path,
                 progress: bool = True) -> dict[str, Any]:
    """Fit the BC policy of ``dataset`` and write ``policy.pt`` and ``metrics.json`` to
    ``out_dir``; returns the metrics."""

    bc = params.bc
    seeds = stage_seeds(params.run.seed, dataset)
    torch.set_num_threads(1)
    trajs = W.load_trajectories(data_dir)
    skills = SkillModel.load(skills_file)
    mean = skills.normalizer.mean.numpy().astype(np.float32)
    std = skills.normalizer.std.numpy().astype(np.float32)
    obs = ((trajs.obs - mean) / std).astype(np.float32)
    train, val = W.split_by_trajectory(trajs, 1, bc.val_fraction,
                                       np.random.default_rng(seeds["split"]))
    report = None
    if progress:
        def report(epoch, row):
            print(f"bc@{dataset}: epoch {epoch}/{bc.epochs} train MSE {row['train_mse']:.4f} "
                  f"val MSE {row['val_mse']:.4f}", flush=True)
    started = time.perf_counter()
    state, summary, history = fit(obs, trajs.act, W.rows(train), W.rows(val), bc, seeds, report)
    summary["seconds"] = time.perf_counter() - started
    config = {"obs_dim": int(trajs.obs_dim), "act_dim": int(trajs.act_dim),
              "hidden": list(bc.hidden), "dataset": dataset}
    normalization = {"mean": [float(v) for v in mean], "std": [float(v) for v in std]}
    save_policy(out_dir / "policy.pt", state, config, normalization, summary)
    write_json_atomic(out_dir / "history.json", history)
    write_json_atomic(out_dir / "metrics.json", summary)
    return summary
