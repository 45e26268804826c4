"""Each seed of a method against the task's scripted controller.

The pooled rate of the summary hides how the seeds split: on a task that a method solves only
when a seed finds one move (TableCleanup's lift over the tray's rim), two seeds well above the
controller and one at zero pool to an interval that reaches 0. Here every seed's final
deterministic rate gets its own 95 % Wilson interval over its episodes, and a seed counts as
above the controller when that interval lies above the controller's.
"""

from __future__ import annotations

from pipeline.controllers.evaluate import wilson_interval
from pipeline.rl.evaluation.results import final_records


def against_scripted(records: list[dict], method: str, scripted: dict) -> dict | None:
    """``method``'s seeds (their last evaluations in ``records``) against ``scripted`` (a
    controller's result with ``ci95``); None when the method has no results."""
    finals = final_records(records, method)
    if not finals:
        return None
    scripted_high = scripted["ci95"][1]
    seeds = []
    for seed, record in sorted(finals.items()):
        outcomes = record["successes"]
        low, high = wilson_interval(sum(outcomes), len(outcomes))
        seeds.append({"seed": seed, "env_steps": record["env_steps"],
                      "success_rate": record["success_rate"], "ci95": [low, high],
                      "above_scripted": low > scripted_high})
    return {"method": method, "seeds": seeds,
            "above_scripted": sum(s["above_scripted"] for s in seeds)}


def table_lines(rows: dict[str, list[dict]], scripted: dict[str, dict]) -> list[str]:
    """The report's section: per task (``rows``: task -> ``against_scripted`` entries) one line
    per method, its seeds' rates and how many are above the task's controller."""
    lines = ["## Each seed against the scripted controller", "",
             "The final deterministic success of every seed of the methods run on more than one "
             "seed, with its 95% Wilson interval over the seed's episodes; a seed marked * is "
             "above the scripted controller (its interval lies above the controller's).", "",
             "| task | method | task steps | per seed | seeds above the controller |",
             "| --- | --- | --- | --- | --- |"]
    for task, entries in rows.items():
        baseline = scripted[task]
        low, high = baseline["ci95"]
        for entry in entries:
            cells = "; ".join(
                f"{s['seed']}: {s['success_rate']:.2f} [{s['ci95'][0]:.2f}, {s['ci95'][1]:.2f}]"
                + ("*" if s["above_scripted"] else "") for s in entry["seeds"])
            steps = ", ".join(sorted({f"{s['env_steps'] / 1000:.0f}k" for s in entry["seeds"]}))
            lines.append(f"| {task} | {entry['method']} | {steps} | {cells} | "
                         f"{entry['above_scripted']} of {len(entry['seeds'])} (scripted "
                         f"{baseline['controller']} {baseline['success_rate']:.2f} "
                         f"[{low:.2f}, {high:.2f}]) |")
    return lines
