"""Evaluation records of a sweep (``results/<task>.json``) turned into the numbers people compare.

A record is one evaluation of one trial: ``method``, ``seed``, ``env_steps``, ``wall_s`` (training
seconds so far), ``success_rate`` / ``stochastic_success_rate`` and the per-episode outcomes
``successes`` / ``stochastic_successes`` (1 = success at the episode's last step; the stochastic
keys only where that evaluation sampled, ``rl.evaluation.stochastic``: by default the final one);
a final record may carry ``variants`` (``rl.tasks.<task>.evaluate_on``), each with the same keys.

- ``final_summary``: per method, the last evaluation of every seed pooled: the success rate over
  seeds x episodes with a 95% confidence interval from a two-level bootstrap (seeds resampled,
  then episodes within each drawn seed), deterministic and stochastic; and the mean and spread
  over seeds.
- ``rates_by_steps``: the pooled deterministic success at each evaluation every seed had.
- ``steps_to_reach``: the task env steps (and training wall time) at which the mean over seeds
  first reaches a success rate, or ``None``.
- ``interquartile_mean`` and ``normalized_auc``, per method in ``final_summary`` with 95%
  bootstrap intervals over seeds: the IQM of the seeds' final deterministic success rates
  (Agarwal et al. 2021, as rliable computes it: ``scipy.stats.trim_mean(x, 0.25)``; with fewer
  than 4 seeds nothing is trimmed and it is the mean) and the area under each seed's
  deterministic curve divided by the steps it spans (its average height, in [0, 1]).

Records written before per-episode outcomes existed carry only the rates; their interval is then
over seeds alone.
"""

from __future__ import annotations

import numpy as np

BOOTSTRAP_RESAMPLES = 2000
CONFIDENCE = 0.95


def final_records(records: list[dict], method: str) -> dict[int, dict]:
    """The last evaluation of every seed of ``method``."""
    finals: dict[int, dict] = {}
    for r in records:
        if r["method"] == method and r["env_steps"] >= finals.get(r["seed"], {}).get("env_steps", -1):
            finals[r["seed"]] = r
    return finals


def bootstrap_ci(outcomes: list[list[int]], seed: int = 0) -> tuple[float, float]:
    """95% interval of the pooled success rate: seeds resampled, then episodes within them."""
    rng = np.random.default_rng(seed)
    groups = [np.asarray(o, dtype=float) for o in outcomes if len(o)]
    if not groups:
        return (float("nan"), float("nan"))
    means = np.empty(BOOTSTRAP_RESAMPLES)
    for i in range(BOOTSTRAP_RESAMPLES):
        drawn = rng.integers(len(groups), size=len(groups))
        means[i] = np.mean(np.concatenate(
            [groups[j][rng.integers(len(groups[j]), size=len(groups[j]))] for j in drawn]))
    tail = (1 - CONFIDENCE) / 2
    return (float(np.quantile(means, tail)), float(np.quantile(means, 1 - tail)))


def interquartile_mean(values) -> float:
    """Mean of the middle 50%: ``int(0.25 n)`` values cut off each end, as scipy's
    ``trim_mean(values, 0.25)`` does. In numpy: the report bootstraps it ~50,000 times, and
    scipy's argument handling made that 48 s of the report stage's 2.4 min."""
    ordered = np.sort(np.asarray(values, dtype=float))
    cut = int(0.25 * len(ordered))
    return float(ordered[cut:len(ordered) - cut].mean())


def normalized_auc(records: list[dict], key: str = "success_rate") -> float:
    """Trapezoid area under one seed's curve over the task steps it spans, divided by that span
    (a single evaluation: its rate)."""
    points = sorted((r["env_steps"], r[key]) for r in records if key in r)
    if not points:
        return float("nan")
    steps, rates = (np.asarray(v, dtype=float) for v in zip(*points))
    if len(points) == 1 or steps[-1] == steps[0]:
        return float(rates[-1])
    return float(np.sum((rates[1:] + rates[:-1]) / 2 * np.diff(steps)) / (steps[-1] - steps[0]))


def seed_bootstrap(values, statistic, seed: int = 0) -> dict:
    """``statistic`` of per-seed ``values`` with a 95% interval from resampling the seeds."""
    values = np.asarray(values, dtype=float)
    rng = np.random.default_rng(seed)
    draws = [statistic(values[rng.integers(len(values), size=len(values))])
             for _ in range(BOOTSTRAP_RESAMPLES)]
    tail = (1 - CONFIDENCE) / 2
    return {"value": float(statistic(values)), "ci95": [float(np.quantile(draws, tail)),
                                                       float(np.quantile(draws, 1 - tail))],
            "per_seed": [float(v) for v in values]}


def _rate_and_ci(finals: list[dict], rate_key: str, outcome_key: str) -> dict:
    per_seed = [r[rate_key] for r in finals if rate_key in r]
    if not per_seed:
        return {}
    outcomes = [r[outcome_key] if outcome_key in r else [r[rate_key]] for r in finals
                if rate_key in r]
    pooled = np.concatenate([np.asarray(o, dtype=float) for o in outcomes])
    low, high = bootstrap_ci(outcomes)
    return {"mean": float(pooled.mean()), "ci95": [low, high],
            "seed_mean": float(np.mean(per_seed)), "seed_std": float(np.std(per_seed)),
            "episodes": int(sum(len(o) for o in outcomes))}


def _variants(finals: list[dict]) -> dict:
    """Per ``rl.tasks.<task>.evaluate_on`` variant evaluated at every seed's end: its pooled
    deterministic and stochastic success (as the final evaluation's)."""
    names = set.intersection(*(set(r.get("variants", {})) for r in finals)) if finals else set()
    return {name: {"deterministic": _rate_and_ci([r["variants"][name] for r in finals],
                                                 "success_rate", "successes"),
                   "stochastic": _rate_and_ci([r["variants"][name] for r in finals],
                                              "stochastic_success_rate", "stochastic_successes")}
            for name in sorted(names)}


def steps_to_reach(records: list[dict], method: str, threshold: float,
                   key: str = "success_rate") -> dict | None:
    """First evaluation point where the mean over seeds reaches ``threshold`` (each seed's curve
    interpolated on the union of evaluation steps); ``None`` if it never does."""
    by_seed: dict[int, list[dict]] = {}
    for r in records:
        if r["method"] == method and key in r:
            by_seed.setdefault(r["seed"], []).append(r)
    if not by_seed:
        return None
    grid = np.array(sorted({r["env_steps"] for rs in by_seed.values() for r in rs}))
    rates, walls = [], []
    for rs in by_seed.values():
        rs = sorted(rs, key=lambda r: r["env_steps"])
        steps = [r["env_steps"] for r in rs]
        rates.append(np.interp(grid, steps, [r[key] for r in rs]))
        walls.append(np.interp(grid, steps, [r.get("wall_s", np.nan) for r in rs]))
    mean = np.mean(rates, axis=0)
    # a mean of rates such as (0.48 + 0.57 + 0.45) / 3 lands a hair below 0.5 in floating point
    hits = np.flatnonzero(mean >= threshold - 1e-9)
    if not len(hits):
        return None
    i = int(hits[0])
    return {"env_steps": float(grid[i]), "wall_s": float(np.nanmean(np.array(walls)[:, i]))
            if not np.all(np.isnan(np.array(walls)[:, i])) else None}


def rates_by_steps(records: list[dict], method: str) -> dict[str, dict]:
    """``method``'s pooled deterministic success (95% CI) at each task-step count where every
    one of its seeds was evaluated, keyed by the count (a string, as JSON keys are): where
    methods trained for different budgets, the claims compare them at a count both reached."""
    by_seed: dict[int, dict[float, dict]] = {}
    for r in records:
        if r["method"] == method and "success_rate" in r:
            by_seed.setdefault(r["seed"], {})[r["env_steps"]] = r
    if not by_seed:
        return {}
    shared = set.intersection(*(set(evaluations) for evaluations in by_seed.values()))
    return {f"{steps:.0f}": _rate_and_ci([by_seed[seed][steps] for seed in sorted(by_seed)],
                                         "success_rate", "successes")
            for steps in sorted(shared)}


def final_summary(records: list[dict], methods: list[str], auc_until: float | None = None
                  ) -> dict:
    """Per method: final deterministic and stochastic success (pooled, 95% CI, over seeds),
    steps to 0.5, the IQM of the final rates, the normalised AUC (95% CIs over seeds; over the
    evaluations up to ``auc_until`` task steps where given: the budget every method of the task
    has, so that a method trained for longer is not compared on a longer curve) and the
    deterministic success at each evaluation (``rates_by_steps``)."""
    summary: dict = {}
    for method in methods:
        finals = list(final_records(records, method).values())
        if not finals:
            continue
        curve = [r for r in records if r["method"] == method
                 and (auc_until is None or r["env_steps"] <= auc_until)]
        deterministic = _rate_and_ci(finals, "success_rate", "successes")
        summary[method] = {
            # the seed mean and spread keep the names metrics/rl-<task>.json always had
            "success_rate": deterministic["seed_mean"],
            "success_rate_std": deterministic["seed_std"],
            "seeds": len(finals),
            "env_steps": float(np.mean([r["env_steps"] for r in finals])),
            "deterministic": deterministic,
            "stochastic": _rate_and_ci(finals, "stochastic_success_rate", "stochastic_successes"),
            "variants": _variants(finals),
            "steps_to_0.5": steps_to_reach(records, method, 0.5),
            "iqm": seed_bootstrap([r["success_rate"] for r in finals], interquartile_mean),
            "auc": seed_bootstrap(
                [normalized_auc([r for r in curve if r["seed"] == seed])
                 for seed in sorted(final_records(records, method))], np.mean),
            "by_steps": rates_by_steps(records, method),
        }
    return summary
