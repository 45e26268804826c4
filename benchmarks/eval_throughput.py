"""Evaluation episodes/s one at a time against ``rl.evaluation.batch_envs`` side by side.

A trial's evaluations (100 seeded episodes, deterministic, and sampled at the final one) were a
fifth of the default ``make run``. ``pipeline.rl.evaluation.evaluate.run_batched`` steps a batch of
episodes in lockstep, each in its own env, so that each level acts for all of them in one
forward pass. This script runs the same seeded evaluation both ways, for the hierarchy
(``reskill``) and a flat method (``ppo``), on the same task, with the methods' untrained
modules and a freshly initialised skill model (the cost does not depend on training), and
prints the episodes/s of each, their ratio, and how many episode outcomes the two agree on (the
batch's actions differ from single ones by float rounding only, ~1e-7; a contact-rich episode
can still end differently).

The two ways alternate, ``--repeats`` times each, so machine noise hits them alike.

    .venv/bin/python benchmarks/eval_throughput.py [--task slippery_push] [--episodes 40]

Prints a table and writes ``benchmarks/results/eval_throughput.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch

import pipeline.envs
from pipeline.config import load_params
from pipeline.rl.evaluation.evaluate import evaluate
from pipeline.exploration.tables import untrained_modules
from pipeline.rl.methods import get_method
from pipeline.rl.envs.skill_policy import FrozenSkills
from pipeline.rl.trial import Trial
from pipeline.skills.model import SkillModel, model_config

RESULTS = Path(__file__).resolve().parent / "results" / "eval_throughput.json"
METHODS = ("reskill", "ppo")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="slippery_push")
    parser.add_argument("--episodes", type=int, default=40, help="per evaluation")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--batch-envs", type=int, default=None,
                        help="default: rl.evaluation.batch_envs")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for name in ("episodes", "repeats", "batch_envs"):
        value = getattr(args, name)
        if value is not None and value < 1:
            parser.error(f"--{name.replace('_', '-')} {value}: must be at least 1")

    params = load_params()
    batch = args.batch_envs or params.rl.evaluation.batch_envs
    torch.set_num_threads(1)  # as in a sweep trial
    torch.manual_seed(args.seed)
    env_id = params.rl.tasks[args.task].env
    obs_dim = pipeline.envs.make_env(env_id).observation_space.shape[0]
    blob = FrozenSkills(SkillModel(model_config(params.skills, obs_dim, 4))).to_config()
    seed = params.rl.evaluation.seed

    rows = []
    for name in METHODS:
        method = get_method(name)
        modules = untrained_modules(method, Trial(params, args.task, args.seed, blob))
        config = method.env_config(Trial(params, args.task, seed, blob))
        seconds: dict[int, list[float]] = {1: [], batch: []}
        outcomes: dict[int, dict] = {}
        for _ in range(args.repeats):
            for envs in (1, batch):
                start = time.perf_counter()
                outcomes[envs] = evaluate(method, config, modules, args.episodes, seed,
                                          gate=0.5, batch_envs=envs)
                seconds[envs].append(time.perf_counter() - start)
        rate = {envs: 2 * args.episodes / statistics.median(s) for envs, s in seconds.items()}
        agree = {key: sum(a == b for a, b in zip(outcomes[1][key], outcomes[batch][key]))
                 for key in ("successes", "stochastic_successes")}
        rows.append({"method": name, "episodes_per_s_one_at_a_time": rate[1],
                     "episodes_per_s_batched": rate[batch], "ratio": rate[batch] / rate[1],
                     "agreeing_outcomes": agree, "episodes": args.episodes})

    print(f"{args.task}, {args.episodes} seeded episodes deterministic + {args.episodes} "
          f"sampled, batch_envs {batch} against 1 (median of {args.repeats})")
    print(f"{'method':10s} {'one at a time':>14s} {'batched':>9s} {'ratio':>6s}  agreeing outcomes")
    for row in rows:
        agree = row["agreeing_outcomes"]
        print(f"{row['method']:10s} {row['episodes_per_s_one_at_a_time']:11.2f}/s "
              f"{row['episodes_per_s_batched']:7.2f}/s {row['ratio']:5.2f}x  "
              f"{agree['successes']}/{args.episodes} deterministic, "
              f"{agree['stochastic_successes']}/{args.episodes} sampled")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"task": args.task, "batch_envs": batch, "rows": rows},
                                  indent=2) + "\n")


if __name__ == "__main__":
    main()
