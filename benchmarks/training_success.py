"""Success in the training episodes, per method and seed, from a sweep's MLflow runs.

The paper's learning curves (its Figures 5 and 6) plot success during training, with the
policies' exploration noise; the report's rates come from separate seeded evaluations
(deterministic and stochastic). Every sweep trial logs ``train_success_rate`` to MLflow at every
iteration (experiment ``rl-<task>``, step = task env steps): the share of successes among the
last 100 finished training episodes. This script reads those histories for the trials in the
sweep's folder (``runs/rl/<task>/trials``: each trial's MLflow run is the one tagged with its
fingerprint) and prints, per method and seed, the logged rate averaged over the iterations of
each ``--window`` of task steps and over the trial's last ``--last`` task steps, then each
method's mean over its seeds with the seeds' lowest and highest. Seeds are the unit that varies
here: each per-seed mean spans hundreds of episodes or more (SlipperyPush: ~1,000 per 100k task
steps), so compare methods seed by seed, not by one pooled number.

    .venv/bin/python benchmarks/training_success.py --task slippery_push \\
        --methods reskill reskill_no_residual [--window 100000] [--last 100000]

The store is ``MLFLOW_TRACKING_URI`` if set, else the project's (``pipeline.runtime``); for
another checkout's run give its store and ``--runs-dir <checkout>/runs/rl``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
from pathlib import Path

from pipeline.paths import REPO_ROOT
from pipeline.rl.sweep.trial_files import TRIAL_FILE

METRIC = "train_success_rate"


def current_trials(run_dir: Path, methods: list[str]) -> dict[str, dict[int, str]]:
    """method -> seed -> fingerprint of the trials in the sweep folder ``run_dir``
    (``runs/rl/<task>``): the ones the last sweep trained or kept."""
    out: dict[str, dict[int, str]] = {}
    for method in methods:
        for folder in sorted((run_dir / "trials" / method).glob("seed-*")):
            spec = json.loads((folder / TRIAL_FILE).read_text())
            out.setdefault(method, {})[int(spec["seed"])] = spec["fingerprint"]
        if method not in out:
            raise SystemExit(f"--methods: no trial of {method!r} in {run_dir / 'trials'}")
    return out


def histories(task: str, trials: dict[str, dict[int, str]]
              ) -> dict[str, dict[int, list[tuple[int, float]]]]:
    """method -> seed -> [(task env steps, logged rate)] of each trial's MLflow run (the run
    tagged with the trial's fingerprint, in experiment ``rl-<task>``)."""
    import mlflow

    from pipeline.mlflow_ui import sqlite_path
    from pipeline.runtime import mlflow_tracking_uri

    uri = mlflow_tracking_uri()
    database = sqlite_path(uri)
    if database is not None and not database.is_file():  # MLflow would create an empty one
        raise SystemExit(f"no MLflow store at {database} (run `dvc repro rl@{task}` first, or "
                         "set MLFLOW_TRACKING_URI)")
    client = mlflow.MlflowClient(tracking_uri=uri)
    experiment = client.get_experiment_by_name(f"rl-{task}")
    if experiment is None:
        raise SystemExit(f"--task {task!r}: no MLflow experiment rl-{task} in {uri} "
                         f"(run `dvc repro rl@{task}` first)")
    out: dict[str, dict[int, list[tuple[int, float]]]] = {}
    for method, seeds in trials.items():
        for seed, fingerprint in seeds.items():
            runs = client.search_runs([experiment.experiment_id],
                                      filter_string=f"tags.fingerprint = '{fingerprint}'")
            if not runs:
                raise SystemExit(f"{method} seed {seed}: no MLflow run with its fingerprint "
                                 f"{fingerprint[:12]} in rl-{task} (is MLFLOW_TRACKING_URI the "
                                 "store of this sweep?)")
            history = client.get_metric_history(runs[0].info.run_id, METRIC)
            out.setdefault(method, {})[seed] = sorted((m.step, m.value) for m in history)
    return out


def window_means(points: list[tuple[int, float]], window: int) -> list[float]:
    """The mean logged rate of the iterations whose step falls in (k window, (k + 1) window]."""
    means, end = [], window
    while points and end <= points[-1][0] + window - 1:
        inside = [v for s, v in points if end - window < s <= end]
        means.append(statistics.fmean(inside) if inside else float("nan"))
        end += window
    return means


def last_mean(points: list[tuple[int, float]], last: int) -> float:
    final = points[-1][0]
    return statistics.fmean(v for s, v in points if s > final - last)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="slippery_push", help="rl.tasks name")
    parser.add_argument("--methods", nargs="+", default=["reskill", "reskill_no_residual"])
    parser.add_argument("--window", type=int, default=100_000, help="task env steps")
    parser.add_argument("--last", type=int, default=100_000, help="task env steps")
    parser.add_argument("--runs-dir", type=Path, default=REPO_ROOT / "runs" / "rl",
                        help="where the sweeps' folders are (<runs-dir>/<task>/trials/...)")
    args = parser.parse_args()
    for name in ("window", "last"):
        if getattr(args, name) <= 0:
            raise SystemExit(f"--{name} {getattr(args, name)}: must be a positive number of "
                             "task env steps")
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    found = histories(args.task, current_trials(args.runs_dir / args.task, args.methods))
    print(f"{args.task}: training success (the last 100 training episodes' rate, averaged over "
          f"each {args.window:,}-step window's iterations)")
    for method, seeds in found.items():
        for seed, points in sorted(seeds.items()):
            if not points:
                print(f"  {method} seed {seed}: no {METRIC} logged")
                continue
            curve = " ".join(f"{v:.2f}" for v in window_means(points, args.window))
            print(f"  {method} seed {seed} (to {points[-1][0]:,}): {curve}; "
                  f"last {args.last:,}: {last_mean(points, args.last):.3f}")
    for method, seeds in found.items():
        lasts = [last_mean(p, args.last) for p in seeds.values() if p]
        if lasts:
            print(f"{method}: last {args.last:,} task steps, mean over {len(lasts)} seeds "
                  f"{statistics.fmean(lasts):.3f} (seeds {min(lasts):.3f} to {max(lasts):.3f})")


if __name__ == "__main__":
    main()
