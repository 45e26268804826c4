"""The report: success-rate curves per task and a Markdown summary of the final numbers.

Reads ``results/<task>.json`` (every evaluation of every trial, written by ``rl@<task>``), runs
each task's matching scripted controller for the baseline line (the paper's "scripted
controller"), and writes to ``reports/``:

- ``<task>.png``: success rate against task env steps, one colour per method: the deterministic
  mean over seeds with a band from the lowest to the highest seed, the stochastic mean as
  squares where the trials sampled (``rl.evaluation.stochastic``: the final evaluation);
  the scripted controller dashed.
- ``summary.md``: per task and method the final deterministic and stochastic success rates
  (pooled over seeds x episodes, 95% bootstrap intervals), the IQM and normalised AUC (95%
  intervals over seeds), the task steps and wall time to 0.5 success, the scripted baseline
  (95% Wilson interval), the sample efficiency of ``report.efficiency_pairs`` at matched success
  (``pipeline.report.efficiency``), each seed against the scripted controller
  (``pipeline.report.per_seed``), the paper's claims each with a verdict
  (``pipeline.report.claims``), the exploration table of the skill models, Table 1 from the
  agents' own untrained policies (``results/exploration.json``, dvc stage ``exploration``) with
  the paper's numbers, and links to the figures and videos;
- ``exploration.png``: Figure 6, the strategies' exploratory paths from the same start states;
- ``curves.csv``: the mean curve over seeds of every task and method, for ``dvc plots``;
and ``metrics/report.json``: the same numbers for ``dvc metrics``.
"""

from __future__ import annotations

import csv
import io
import json
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

import pipeline.envs
from pipeline.config import Params
from pipeline.controllers import BASELINE_FOR
from pipeline.controllers.evaluate import evaluate
from pipeline.data.shards import write_json_atomic
from pipeline.paths import REPO_ROOT
from pipeline.report import claims, efficiency, per_seed
from pipeline.report import exploration as exploration_report
from pipeline.rl.stage import summarize


def curves(records: list[dict], method: str, key: str = "success_rate"):
    """(steps, mean, low, high) over seeds; each seed's curve is held flat after its last point."""
    by_seed: dict[int, list[tuple[float, float]]] = {}
    for r in records:
        if r["method"] == method and key in r:
            by_seed.setdefault(r["seed"], []).append((r["env_steps"], r[key]))
    if not by_seed:
        return None
    grid = np.array(sorted({s for points in by_seed.values() for s, _ in points}))
    values = []
    for points in by_seed.values():
        steps, rates = zip(*sorted(points))
        values.append(np.interp(grid, steps, rates))
    values = np.array(values)
    return grid, values.mean(0), values.min(0), values.max(0)


def _sampled_points(records: list[dict], method: str) -> dict[float, float]:
    """Task steps -> mean stochastic success over the seeds that sampled there: only the
    evaluations ``rl.evaluation.stochastic`` ran with sampled actions (by default each seed's
    last), so no seed's rate is carried to steps it was not sampled at."""
    by_steps: dict[float, list[float]] = {}
    for r in records:
        if r["method"] == method and "stochastic_success_rate" in r:
            by_steps.setdefault(float(r["env_steps"]), []).append(r["stochastic_success_rate"])
    return {steps: float(np.mean(rates)) for steps, rates in sorted(by_steps.items())}


CURVES_CSV = "curves.csv"
CURVE_COLUMNS = ("task", "method", "seeds", "env_steps", "success_rate", "success_rate_min",
                 "success_rate_max", "stochastic_success_rate")


def write_curves_csv(records_by_task: dict[str, list[dict]], methods: list[str],
                     path: Path) -> Path:
    """Every task's and method's mean curve over seeds in one long table: what ``dvc plots``
    draws (dvc.yaml's top-level ``plots``, template ``.dvc/plots/methods.json``: a panel per
    task, a line per method, a dash per revision in ``dvc plots diff``)."""

    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CURVE_COLUMNS)
    for task, records in records_by_task.items():
        for method in methods:
            curve = curves(records, method)
            if curve is None:
                continue
            stochastic = _sampled_points(records, method)
            seeds = len({r["seed"] for r in records if r["method"] == method})
            for i, steps in enumerate(curve[0]):
                sampled = stochastic.get(float(steps))
                writer.writerow([task, method, seeds, int(steps), *(f"{v[i]:.4f}" for v in curve[1:]),
                                 f"{sampled:.4f}" if sampled is not None else ""])
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(".csv.tmp")
    temporary.write_text(buffer.getvalue())
    temporary.replace(path)
    return path


def plot_task(task: str, records: list[dict], methods: list[str], baseline: dict | None,
              path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    for method in methods:
        curve = curves(records, method)
        if curve is None:
            continue
        steps, mean, low, high = curve
        seeds = len({r["seed"] for r in records if r["method"] == method})
        (line,) = ax.plot(steps, mean, marker="o", markersize=3, label=f"{method} ({seeds} seeds)")
        ax.fill_between(steps, low, high, color=line.get_color(), alpha=0.2)
        stochastic = _sampled_points(records, method)
        if stochastic:  # by default the final evaluation only: a marker, no curve
            ax.plot(list(stochastic), list(stochastic.values()), linestyle=":", marker="s",
                    markersize=4, markerfacecolor="none", color=line.get_color())
    if baseline is not None:
        ax.axhline(baseline["success_rate"], color="black", linestyle="--",
                   label=f"scripted {baseline['controller']}")
    ax.set(title=task, xlabel="task env steps",
           ylabel="success rate (solid: deterministic, squares: stochastic)", ylim=(-0.02, 1.02))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def scripted_baseline(params: Params, env_id: str) -> dict:
    controller = BASELINE_FOR[env_id]
    result = evaluate(env_id, controller, params.report.baseline_episodes,
                      params.report.baseline_seed, params.envs)
    return {"controller": controller, "success_rate": result["success_rate"],
            "episodes": result["episodes"], "ci95": list(result["success_rate_ci95"])}


def scripted_baselines(params: Params) -> dict[tuple[str, str | None], dict]:
    """``scripted_baseline`` of every task's env (key ``(task, None)``) and of each of its
    ``evaluate_on`` variants (``(task, variant)``), in ``report.baseline_workers`` processes.

    The controllers' episodes were ~70% of the report stage, one process on a 2-core machine.
    Each result depends only on its own params and seeds, so the pool changes no number."""

    jobs: dict[tuple[str, str | None], tuple[Params, str]] = {}
    for task, spec in params.rl.tasks.items():
        jobs[(task, None)] = (params, spec.env)
        for variant, changes in spec.evaluate_on.items():
            envs = pipeline.envs.with_task_params(params.envs, spec.env, changes)
            jobs[(task, variant)] = (params.model_copy(update={"envs": envs}), spec.env)
    workers = min(params.report.baseline_workers, len(jobs))
    if workers <= 1:
        return {key: scripted_baseline(*job) for key, job in jobs.items()}
    # spawn, not fork: this process may hold torch's and MuJoCo's threads
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        futures = {key: pool.submit(scripted_baseline, *job) for key, job in jobs.items()}
        return {key: future.result() for key, future in futures.items()}


def generalisation_lines(params: Params, summary: dict,
                         baselines: dict[tuple[str, str | None], dict]) -> list[str]:
    """Per task with ``rl.tasks.<task>.evaluate_on``: every method's final deterministic /
    stochastic success in the training env and in each variant, the scripted controller's in
    each (from ``baselines``, ``scripted_baselines``; added to
    ``summary[task]["scripted_variants"]``)."""

    lines: list[str] = []
    for task, spec in params.rl.tasks.items():
        if not spec.evaluate_on or task not in summary:
            continue
        variants = list(spec.evaluate_on)
        trained = pipeline.envs.task_params(spec.env, params.envs)
        changed = ", ".join(f"{k} = {getattr(trained, k)!r}" for k in
                            sorted({k for c in spec.evaluate_on.values() for k in c}))
        lines += ["", f"## Generalisation: {task}", "",
                  f"Final success in the training env ({changed}) and in each of "
                  "`rl.tasks." + task + ".evaluate_on` (" + "; ".join(
                      f"{v}: {', '.join(f'{k} = {x!r}' for k, x in c.items())}"
                      for v, c in spec.evaluate_on.items()) + "), the same episode seeds, "
                  "deterministic / stochastic" + ("." if params.rl.evaluation.variants_stochastic
                                                  else " (the variants deterministic only: "
                                                  "`rl.evaluation.variants_stochastic`)."), "",
                  "| method | seeds | trained env | " + " | ".join(variants) + " |",
                  "| --- | --- | --- | " + " | ".join("---" for _ in variants) + " |"]
        for method, entry in summary[task]["methods"].items():
            cells = [f"{_fmt_rate(entry['deterministic'])} / {_fmt_rate(entry['stochastic'])}"]
            for variant in variants:
                result = entry.get("variants", {}).get(variant)
                cells.append(f"{_fmt_rate(result['deterministic'])} / "
                             f"{_fmt_rate(result['stochastic'])}" if result else "-")
            lines.append(f"| {method} | {entry['seeds']} | " + " | ".join(cells) + " |")
        scripted = {variant: baselines[(task, variant)] for variant in variants}
        summary[task]["scripted_variants"] = scripted
        baseline = summary[task]["scripted"]
        lines.append(f"| scripted {baseline['controller']} | - | {_fmt_wilson(baseline)} | "
                     + " | ".join(_fmt_wilson(scripted[v]) for v in variants) + " |")
    return lines


def efficiency_lines(params: Params, summary: dict, records_by_task: dict[str, list[dict]]
                     ) -> list[str]:
    """``pipeline.report.efficiency`` per task and ``report.efficiency_pairs`` entry the task
    runs both methods of; stored in ``summary[task]["efficiency"]``."""

    comparisons: dict[str, list[dict]] = {}
    for task in params.rl.tasks:
        task_methods = params.rl.methods_of(task)
        for method, against in params.report.efficiency_pairs:
            if method not in task_methods or against not in task_methods:
                continue
            entry = efficiency.compare(records_by_task.get(task, []), method, against,
                            params.report.efficiency_min_success)
            if entry is not None:
                comparisons.setdefault(task, []).append(entry)
                summary.setdefault(task, {}).setdefault("efficiency", []).append(entry)
    if not comparisons:
        return []
    return ["", *efficiency.table_lines(comparisons, params.report.efficiency_min_success)]


def seeds_lines(params: Params, summary: dict, records_by_task: dict[str, list[dict]]
                ) -> list[str]:
    """``pipeline.report.per_seed`` for every method run on more than one seed, on the claims'
    tasks; stored in ``summary[task]["seeds_against_scripted"]``."""
    rows: dict[str, list[dict]] = {}
    for task in claim_tasks(params):
        for method in params.rl.methods_of(task):
            if len(params.rl.seeds_of(method)) < 2:
                continue
            entry = per_seed.against_scripted(records_by_task.get(task, []), method,
                                              summary[task]["scripted"])
            if entry is not None:
                rows.setdefault(task, []).append(entry)
                summary[task].setdefault("seeds_against_scripted", []).append(entry)
    if not rows:
        return []
    return ["", *per_seed.table_lines(rows, {task: summary[task]["scripted"] for task in rows})]


def claim_tasks(params: Params) -> list[str]:
    """The tasks the paper's claims are about: the downstream ones, not a task on a collection
    data set's own env (the ladder's ``block_collect``, where the skills were collected)."""
    collection_envs = {dataset.env for dataset in params.collect.datasets.values()}
    return [task for task, spec in params.rl.tasks.items() if spec.env not in collection_envs]


def claims_lines(params: Params, summary: dict, exploration: dict | None) -> list[str]:
    """The claims table (``pipeline.report.claims``); the verdicts stored in
    ``summary["claims"]``."""
    verdicts = claims.decide(summary, claim_tasks(params), exploration,
                             params.report.claims_suboptimal_below,
                             params.report.claims_fail_below)
    summary["claims"] = claims.as_records(verdicts)
    counts = {v: sum(x.verdict == v for x in verdicts) for v in
              (claims.REPRODUCED, claims.NOT_REPRODUCED, claims.NOT_DECIDED, claims.NOT_RUN)}
    return ["", "## The paper's claims", "",
            "Each claim decided from the numbers above by their 95% intervals: *reproduced* when "
            "the intervals lie apart in the claimed direction, *not reproduced* when apart the "
            "other way, *not decided* when they overlap, *not run* when the run lacks a method "
            "the claim names (`pipeline/report/claims.py`); on the downstream tasks, not on "
            "the skills' own collection task. Two methods with different budgets "
            "(`rl.tasks.<task>.method_budgets`) are compared at the smaller one (\"at 60k\": the "
            "longer trial's evaluation there); a scripted controller against `reskill`'s final "
            "rate. "
            + ", ".join(f"{n} {v}" for v, n in counts.items()) + ".", "",
            *claims.table_lines(verdicts)]


def _fmt_wilson(baseline: dict) -> str:
    low, high = baseline["ci95"]
    return f"{baseline['success_rate']:.2f} [{low:.2f}, {high:.2f}]"


def _fmt_rate(entry: dict) -> str:
    if not entry:
        return "-"
    low, high = entry["ci95"]
    return f"{entry['mean']:.2f} [{low:.2f}, {high:.2f}]"


def _fmt_value(entry: dict | None) -> str:
    if not entry:
        return "-"
    low, high = entry["ci95"]
    return f"{entry['value']:.2f} [{low:.2f}, {high:.2f}]"


def _fmt_steps(reached: dict | None) -> str:
    if reached is None:
        return "not reached"
    wall = f", {reached['wall_s'] / 60:.1f} min" if reached.get("wall_s") is not None else ""
    return f"{reached['env_steps'] / 1000:.0f}k{wall}"


def write_report(params: Params, out_dir: Path = REPO_ROOT / "reports",
                 metrics_path: Path = REPO_ROOT / "metrics" / "report.json") -> dict:
    methods = list(params.rl.methods)
    summary: dict = {}
    ev = params.rl.evaluation
    lines = ["# ReSkill results", "",
             f"Scale `{params.scale}`. Success = the task's success flag at the last step of an "
             f"episode, at each trial's last evaluation ({ev.episodes} seeded episodes per seed, "
             "the same episode seeds for every method), pooled over seeds x episodes, with a 95% "
             "confidence interval from a two-level bootstrap (seeds, then episodes); "
             "*deterministic* acts with the policies' means, *stochastic* samples as in training. "
             "*Steps to 0.5*: task env steps (and training wall time) until the mean over seeds "
             "first reaches 0.5 deterministic success. *IQM*: interquartile mean of the seeds' "
             "final deterministic rates (with fewer than 4 seeds, their mean); *AUC*: area under "
             "each seed's deterministic curve over the steps it spans, divided by them (the "
             "curve's average height; up to the task's own budget, where a method trained for "
             "longer), averaged over seeds; both with 95% intervals from "
             "resampling seeds. Scripted controller: "
             f"{params.report.baseline_episodes} seeded episodes, 95% Wilson interval.", "",
             "| task | method | seeds | task steps | deterministic | stochastic | IQM | AUC | "
             "steps to 0.5 |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    fewer = {m: params.rl.seeds_of(m) for m in methods
             if len(params.rl.seeds_of(m)) < len(params.rl.seeds)}
    if fewer:
        listed = ", ".join(f"`{m}` ({len(s)} seed{'s' if len(s) > 1 else ''})"
                           for m, s in fewer.items())
        lines[-2:-2] = [f"Run on fewer seeds than `rl.seeds` ({len(params.rl.seeds)}), by "
                        f"`rl.method_seeds`: {listed}; their intervals cover the episodes of "
                        "those seeds only.", ""]
    records_by_task: dict[str, list[dict]] = {}
    baselines = scripted_baselines(params)
    for task, spec in params.rl.tasks.items():
        results_file = REPO_ROOT / "results" / f"{task}.json"
        records = json.loads(results_file.read_text()) if results_file.exists() else []
        records_by_task[task] = records
        task_methods = params.rl.methods_of(task)
        final = summarize(records, task_methods, params.rl.env_steps_of(task))
        baseline = baselines[(task, None)]
        plot_task(task, records, task_methods, baseline, out_dir / f"{task}.png")
        summary[task] = {"methods": final, "scripted": baseline}
        for method in task_methods:
            entry = final.get(method)
            if entry is None:
                lines.append(f"| {task} | {method} | 0 | - | - | - | - | - | - |")
                continue
            lines.append(f"| {task} | {method} | {entry['seeds']} | "
                         f"{entry['env_steps'] / 1000:.0f}k | "
                         f"{_fmt_rate(entry['deterministic'])} | {_fmt_rate(entry['stochastic'])} | "
                         f"{_fmt_value(entry.get('iqm'))} | {_fmt_value(entry.get('auc'))} | "
                         f"{_fmt_steps(entry['steps_to_0.5'])} |")
        low, high = baseline["ci95"]
        lines.append(f"| {task} | scripted {baseline['controller']} | - | "
                     f"- | {baseline['success_rate']:.2f} [{low:.2f}, {high:.2f}] | - | - | - | - |")

    write_curves_csv(records_by_task, methods, out_dir / CURVES_CSV)
    lines += generalisation_lines(params, summary, baselines)
    lines += efficiency_lines(params, summary, records_by_task)
    lines += seeds_lines(params, summary, records_by_task)
    exploration_file = REPO_ROOT / "results" / "exploration.json"
    exploration = (json.loads(exploration_file.read_text()) if exploration_file.exists()
                   else None)
    lines += claims_lines(params, summary, exploration)

    lines += ["", "## Success-rate curves", ""]
    for task in params.rl.tasks:
        lines.append(f"![{task}]({task}.png)")
        videos = sorted((REPO_ROOT / "results" / "videos" / task).glob("*.gif"))
        if videos:
            links = ", ".join(f"[{v.stem}](../results/videos/{task}/{v.name})" for v in videos)
            lines.append(f"Videos of one evaluated episode: {links}.")
        lines.append("")

    if exploration is not None:
        lines += ["## Exploration of the agents' own untrained policies (the paper's Table 1)", "",
                  *exploration_report.table_lines(exploration), ""]
        figure = exploration_report.FIGURE
        if exploration_report.plot_exploration(exploration, out_dir / figure) is not None:
            lines += [f"![exploration]({figure})", "",
                      "Figure 6 of the paper: the exploratory paths of the four strategies from "
                      "the same start states.", ""]
        summary["exploration_agents"] = {
            strategy: {"method": entry["method"], "share": entry["share"],
                       "paper_share": entry["paper_share"]}
            for strategy, entry in exploration["strategies"].items()}
    lines += ["## Exploration by random sampling from the skill models", "",
              "Share of env steps that move a task object, from reset states of the downstream "
              "tasks, sampling at random (the skills stage's measure; paper, block tasks: prior "
              "45.4 %, skill space 9.39 %, Gaussian 0.56 %).", "",
              "| skill model | prior | skill space | Gaussian |", "| --- | --- | --- | --- |"]
    for dataset in params.collect.datasets:
        metrics_file = REPO_ROOT / "models" / "skills" / dataset / "metrics.json"
        if metrics_file.exists():
            m = json.loads(metrics_file.read_text())
            lines.append(f"| {dataset} | {m['interaction_prior']:.1%} | "
                         f"{m['interaction_skill_space']:.1%} | {m['interaction_gaussian']:.1%} |")
            summary.setdefault("exploration", {})[dataset] = {
                k: m[k] for k in ("interaction_prior", "interaction_skill_space",
                                  "interaction_gaussian")}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "summary.md").write_text("\n".join(lines) + "\n")
    metrics_path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(metrics_path, summary)
    return summary
