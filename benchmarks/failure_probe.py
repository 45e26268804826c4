"""How do trained policies fail? Their evaluation episodes, traced step by step.

Replays the exported policies of ``rl@<task>`` (``models/rl/<task>/<method>/seed-<n>/``) on the
episodes of their final evaluation (``rl.evaluation.seed`` and ``episodes``, deterministic,
the residual gate as trained: the same outcomes as the trial's last evaluation) and records at
every task step whether the task counts as solved and the task object's xy distance to the goal.
Per method and seed, and pooled:

- ``success``: solved at the last step (the evaluation's criterion), with its 95 % interval (per
  seed Wilson's; pooled the RL results' two-level bootstrap over seeds and episodes,
  ``pipeline.rl.evaluation.results.bootstrap_ci``);
- ``ever``: solved at some step; ``lost``: solved at some step but not at the end (a block that
  slid or was pushed off the goal again);
- ``first``: the median task step (1 = the first) at which it is first solved;
- of the failed episodes, the median final and closest object-goal distance: a failure that came
  within a few millimetres of ``envs.<task>.distance_threshold`` is a near miss (precision), one
  that ended far away never got the object there.

    .venv/bin/python benchmarks/failure_probe.py --task slippery_push \
        --methods reskill reskill_no_residual [--seeds 0 1 2] [--episodes 100] [--out FILE]

Reads what ``dvc repro rl@<task>`` exported (and the skill model each policy recorded); writes
``benchmarks/results/failure_probe-<task>.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

from pipeline.controllers.evaluate import wilson_interval
from pipeline.rl.evaluation.evaluate import run_batched, torch_threads
from pipeline.rl.evaluation.export import PolicyFileError, load_policy
from pipeline.rl.evaluation.results import bootstrap_ci
from pipeline.rl.evaluation.rollout import policy_folder

RESULTS = Path(__file__).resolve().parent / "results"


class StepTrace(gym.Wrapper):
    """Records, after every task step, whether the task counts as solved and the task object's
    xy distance to the goal (the base task's own checks), per episode seed."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.records: dict[int, tuple[list[bool], list[float]]] = {}
        self._current: tuple[list[bool], list[float]] = ([], [])

    def reset(self, *, seed=None, **kwargs):
        self._current = self.records[seed] = ([], [])
        return self.env.reset(seed=seed, **kwargs)

    def step(self, action):
        result = self.env.step(action)
        task = self.env.unwrapped
        self._current[0].append(bool(task._is_success_now()))
        self._current[1].append(task._object_xy_distance())
        return result


def traced_env(policy, config: dict):
    """The method's env with a ``StepTrace`` on its task: under the hierarchy (which steps its
    task H times per skill without a residual), else around the flat env."""
    env = policy.method.make_env(config)
    if hasattr(env, "task"):
        env.task = trace = StepTrace(env.task)
        return env, trace
    trace = StepTrace(env)
    return trace, trace


def probe(task: str, method: str, seeds: list[int], episodes: int | None) -> dict:
    """Per trial seed, one record per evaluation episode: run as the trial's final evaluation
    (``rl.evaluation.batch_envs`` side by side), so the outcomes are that evaluation's."""
    per_seed = {}
    for seed in seeds:
        policy = load_policy(policy_folder(task, method, seed))
        evaluation = policy.params.rl.evaluation
        config = dict(policy.env_config(evaluation.seed), residual_weight=policy.residual_weight)
        count = evaluation.episodes if episodes is None else episodes
        episode_seeds = list(range(evaluation.seed, evaluation.seed + count))
        envs, traces = zip(*(traced_env(policy, config)
                             for _ in range(min(evaluation.batch_envs, count))))
        try:
            with torch_threads(policy.params.rl.torch_threads):  # as the trial evaluated
                outcomes, _ = run_batched(policy.method, list(envs), policy.modules,
                                          episode_seeds, stochastic=False)
        finally:
            for env in envs:
                env.close()
        records = {s: r for trace in traces for s, r in trace.records.items()}
        per_seed[seed] = [episode_record(outcome, *records[s])
                          for outcome, s in zip(outcomes, episode_seeds)]
    return per_seed


def episode_record(outcome: int, solved: list[bool], distance: list[float]) -> dict:
    first = solved.index(True) + 1 if any(solved) else None
    return {"success": bool(outcome), "ever": first is not None, "first": first,
            "final_distance": distance[-1], "closest_distance": min(distance)}


def summary(episodes: list[dict], interval: tuple[float, float] | None = None) -> dict:
    """The counts of ``episodes``; ``interval``: the success rate's 95 % interval (default
    Wilson's, for the episodes of one seed)."""
    failed = [e for e in episodes if not e["success"]]
    successes = sum(e["success"] for e in episodes)
    firsts = [e["first"] for e in episodes if e["first"] is not None]
    return {
        "episodes": len(episodes),
        "success": successes / len(episodes),
        "success_95": list(interval or wilson_interval(successes, len(episodes))),
        "ever": sum(e["ever"] for e in episodes) / len(episodes),
        "lost": sum(e["ever"] and not e["success"] for e in episodes) / len(episodes),
        "first_step_median": float(np.median(firsts)) if firsts else None,
        "failed_final_distance_median": (float(np.median([e["final_distance"] for e in failed]))
                                         if failed else None),
        "failed_closest_distance_median": (float(np.median([e["closest_distance"] for e in failed]))
                                           if failed else None),
    }


def _cm(value) -> str:
    return "-" if value is None else f"{100 * value:.1f} cm"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--methods", nargs="+", required=True)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--episodes", type=int, default=None,
                        help="default: the trial's rl.evaluation.episodes")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    if args.episodes is not None and args.episodes < 1:
        parser.error(f"--episodes {args.episodes}: must be at least 1")

    report = {}
    print("method / seed | success [95 %] | ever | lost | first success (step) | failed: final, "
          "closest distance")
    for method in args.methods:
        try:
            per_seed = probe(args.task, method, args.seeds, args.episodes)
        except PolicyFileError as err:
            raise SystemExit(f"error: {err}") from None
        rows = {str(seed): summary(episodes) for seed, episodes in per_seed.items()}
        outcomes = [[int(e["success"]) for e in episodes] for episodes in per_seed.values()]
        rows["pooled"] = summary([e for episodes in per_seed.values() for e in episodes],
                                 interval=bootstrap_ci(outcomes))
        report[method] = {"summary": rows, "episodes": {str(s): e for s, e in per_seed.items()}}
        for name, row in rows.items():
            low, high = row["success_95"]
            print(f"{method} / {name} | {row['success']:.2f} [{low:.2f}, {high:.2f}] | "
                  f"{row['ever']:.2f} | {row['lost']:.2f} | {row['first_step_median']} | "
                  f"{_cm(row['failed_final_distance_median'])}, "
                  f"{_cm(row['failed_closest_distance_median'])}")
    out = args.out or RESULTS / f"failure_probe-{args.task}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"task": args.task, "methods": report}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
