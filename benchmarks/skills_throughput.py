"""Skill-model training throughput (windows/s) with 1 and 2 torch threads, measured in one run.

One training step = gather a batch of H-step windows from the trajectory arrays, then
``pipeline.skills.train.train_step`` (the joint VAE + flow prior loss, backward, two Adam steps),
as ``train_skill_model`` runs it, at the sizes of ``params.yaml`` (``skills``). The
thread counts are interleaved in rounds so that machine noise hits both alike. From the faster
setting it estimates how long the paper's budget takes here: 40k trajectories, one window per
trajectory per epoch (the reference code's epoch), 200 epochs. Prints a table and writes
``benchmarks/results/skills_throughput.json``.

    .venv/bin/python benchmarks/skills_throughput.py [--data data/trajectories/block]
                                                     [--rounds 3] [--steps 30]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from pipeline.paths import REPO_ROOT
from pipeline.config import load_params
from pipeline.skills import synthetic
from pipeline.skills import windows as W
from pipeline.skills.model import SkillModel, model_config
from pipeline.skills.train import make_optimisers, train_step

RESULTS = Path(__file__).resolve().parent / "results" / "skills_throughput.json"
PAPER_TRAJECTORIES, PAPER_EPOCHS = 40_000, 200


def measure(trajs, p, threads: int, steps: int, seed: int) -> float:
    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = SkillModel(model_config(p, trajs.obs_dim, trajs.act_dim))
    model.train()
    vae_opt, prior_opt = make_optimisers(model, p)

    def step() -> None:
        starts = W.sample_starts(trajs, p.horizon, 1, rng)[: p.batch_size]
        obs, act = (torch.from_numpy(x) for x in W.gather(trajs, starts, p.horizon))
        train_step(model, vae_opt, prior_opt, obs, act, p.beta)

    for _ in range(3):  # warm-up
        step()
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return steps * p.batch_size / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=str(REPO_ROOT / "data" / "trajectories" / "block"),
                        help="data set folder (a synthetic one is made if it is missing)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=30, help="training steps per measurement")
    args = parser.parse_args()

    p = load_params().skills
    data = Path(args.data)
    source = str(data)
    if not (data / "manifest.json").exists():
        data = synthetic.write_dataset(Path(tempfile.mkdtemp()) / "syn", episodes=500)
        source = "synthetic (28-D, like the block data)"
    trajs = W.load_trajectories(data)
    trajs = trajs.subset(np.flatnonzero(trajs.lengths >= p.horizon))

    results: dict[int, list[float]] = {1: [], 2: []}
    for r in range(args.rounds):
        for threads in results:
            results[threads].append(measure(trajs, p, threads, args.steps, seed=r))
    median = {t: statistics.median(v) for t, v in results.items()}
    best = max(median, key=median.get)
    paper_windows = PAPER_TRAJECTORIES * PAPER_EPOCHS
    paper_hours = paper_windows / median[best] / 3600
    # if an epoch visited every window instead (windows per trajectory as in this data set)
    per_traj = float(np.mean(trajs.lengths - p.horizon + 1))
    paper_all_hours = paper_hours * per_traj

    print(f"skill-model training, batch {p.batch_size}, H = {p.horizon}, data: {source}")
    print(f"{'torch threads':>14} {'windows/s (median)':>20} {'all rounds':>30}")
    for t, v in results.items():
        print(f"{t:>14} {median[t]:>20.0f} {', '.join(f'{x:.0f}' for x in v):>30}")
    print(f"2 vs 1 thread: {median[2] / median[1]:.2f}x")
    print(f"paper setting ({PAPER_TRAJECTORIES} trajectories x {PAPER_EPOCHS} epochs = "
          f"{paper_windows / 1e6:.0f}M windows) at {median[best]:.0f} windows/s: "
          f"{paper_hours:.1f} h")
    print(f"  with every window in every epoch ({per_traj:.1f} windows per trajectory here): "
          f"{paper_all_hours:.1f} h")

    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        "benchmark": "skills_throughput",
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                    "torch": torch.__version__},
        "data": source,
        "batch_size": p.batch_size,
        "horizon": p.horizon,
        "steps_per_measurement": args.steps,
        "windows_per_s": {str(t): v for t, v in results.items()},
        "windows_per_s_median": {str(t): v for t, v in median.items()},
        "speedup_2_vs_1_threads": median[2] / median[1],
        "paper_setting": {"trajectories": PAPER_TRAJECTORIES, "epochs": PAPER_EPOCHS,
                          "windows": paper_windows, "threads": best, "hours": paper_hours,
                          "windows_per_trajectory_all": per_traj,
                          "hours_every_window_every_epoch": paper_all_hours},
    }, indent=2) + "\n")
    print(f"wrote {RESULTS.relative_to(REPO_ROOT)}")


if __name__ == "__main__":
    main()
