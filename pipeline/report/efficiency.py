"""One method's sample efficiency against another's, at the success both reach.

"Steps to 0.5" says nothing when neither method reaches 0.5 at the budget, which at the default
scale is most tasks. So for each ``report.efficiency_pairs`` entry ``[method, against]`` and task
that runs both, the matched level is the lower of the two final success rates (each the mean over
seeds of the last deterministic evaluation): both curves reach it by construction. The report
gives, for each method, the task steps and training wall time until its mean-over-seeds curve
first reaches that level (``pipeline.rl.evaluation.results.steps_to_reach``), their ratio (``against``'s
steps over ``method``'s: above 1, ``method`` needs that many times fewer), the wall time per task
step of each (the trials' training seconds over their task steps; evaluations excluded) and, for
methods with a residual, how far it had moved the end of a skill, gripper and object, by the
end of training (``skill_drift``, ``pipeline.rl.evaluation.drift``): how much the skills a replayed
decision describes have changed since the gate was closed. Below ``report.efficiency_min_success`` no ratio is given.
"""

from __future__ import annotations

import numpy as np

from pipeline.rl.evaluation.results import final_records, steps_to_reach

DRIFT_PARTS = ("gripper_m", "object_m")


def _final_mean(records: list[dict], method: str) -> float | None:
    finals = final_records(records, method)
    return float(np.mean([r["success_rate"] for r in finals.values()])) if finals else None


def _wall_per_step(records: list[dict], method: str) -> float | None:
    finals = [r for r in final_records(records, method).values()
              if r.get("wall_s") is not None and r["env_steps"] > 0]
    return float(np.mean([r["wall_s"] / r["env_steps"] for r in finals])) if finals else None


def _final_drift(records: list[dict], method: str) -> dict | None:
    drifts = [r["skill_drift"] for r in final_records(records, method).values()
              if "skill_drift" in r]
    return ({part: float(np.mean([d[part] for d in drifts])) for part in DRIFT_PARTS}
            if drifts else None)


def compare(records: list[dict], method: str, against: str, min_success: float) -> dict | None:
    """The matched-success comparison of ``method`` with ``against`` on one task's records;
    ``None`` when either has no records."""
    finals = {m: _final_mean(records, m) for m in (method, against)}
    if any(v is None for v in finals.values()):
        return None
    level = min(finals.values())
    entry = {"method": method, "against": against, "level": level,
             "final": finals,
             "wall_s_per_step": {m: _wall_per_step(records, m) for m in (method, against)},
             "skill_drift": {m: _final_drift(records, m) for m in (method, against)},
             "steps": {}, "ratio": None,
             # steps_to_reach resolves to these: a ratio is only as fine as the grid
             "evaluated_at": sorted({float(r["env_steps"]) for r in records
                                     if r["method"] in (method, against)})}
    walls = entry["wall_s_per_step"]
    entry["wall_ratio"] = (walls[method] / walls[against]
                           if walls[method] and walls[against] else None)
    if level < min_success:
        return entry
    # steps_to_reach reads the same mean-over-seeds curve, so each method reaches its own final
    for m in (method, against):
        entry["steps"][m] = steps_to_reach(records, m, level)
    mine, theirs = entry["steps"][method], entry["steps"][against]
    # None only if seeds end at different steps (the level is then above a held-flat curve);
    # an evaluation before any training has no ratio either
    if mine and theirs and mine["env_steps"] > 0:
        entry["ratio"] = theirs["env_steps"] / mine["env_steps"]
    return entry


def _fmt_reach(reached: dict) -> str:
    wall = f" ({reached['wall_s'] / 60:.1f} min)" if reached.get("wall_s") is not None else ""
    return f"{reached['env_steps'] / 1000:.0f}k{wall}"


def _fmt_drift(drift: dict | None) -> str:
    if drift is None:
        return "-"
    return " / ".join(f"{drift[part] * 100:.1f}" for part in DRIFT_PARTS)


def table_lines(comparisons: dict[str, list[dict]], min_success: float) -> list[str]:
    """The report's section: one row per task and pair."""
    lines = ["## Sample efficiency at matched success", "",
             "Per `report.efficiency_pairs` entry [method, against] and task running both: the "
             "matched level is the lower of the two final deterministic success rates (means "
             "over seeds), which both curves reach; the task steps (training wall time) each "
             "needs to first reach it; *fewer steps* = against's steps / method's (above 1: "
             "method needs that many times fewer); *wall / step*: training seconds per task step "
             "(method's over against's); *drift*: how far the residual moves the end of the first "
             "skill of an episode at the end of training, gripper / farthest-moved object (cm, "
             f"`skill_drift`; `-`: no residual). No ratio below {min_success:.2f}.", "",
             "| task | method vs against | final | matched level | steps to it | fewer steps "
             "| wall / step | drift |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for task, entries in comparisons.items():
        for e in entries:
            m, a = e["method"], e["against"]
            final = f"{e['final'][m]:.2f} vs {e['final'][a]:.2f}"
            if not e["steps"]:
                steps, ratio = "-", f"none (level < {min_success:.2f})"
            else:
                steps = " vs ".join(_fmt_reach(e["steps"][x]) if e["steps"][x] else "not reached"
                                    for x in (m, a))
                ratio = "-" if e["ratio"] is None else f"{e['ratio']:.2f}x"
            walls = e["wall_s_per_step"]
            wall = ("-" if e["wall_ratio"] is None else
                    f"{walls[m] * 1000:.1f} vs {walls[a] * 1000:.1f} ms ({e['wall_ratio']:.1f}x)")
            drift = " vs ".join(_fmt_drift(e["skill_drift"][x]) for x in (m, a))
            lines.append(f"| {task} | `{m}` vs `{a}` | {final} | {e['level']:.2f} | {steps} | "
                         f"{ratio} | {wall} | {drift} |")
    grids = sorted({tuple(e["evaluated_at"]) for entries in comparisons.values() for e in entries})
    if grids:
        points = "; ".join(", ".join(f"{s / 1000:g}k" for s in grid) for grid in grids)
        lines += ["", f"The steps resolve to the evaluation points ({points} task steps: every "
                      "`rl.checkpoint_every` iterations, past a task's budget every "
                      "`method_budgets.<method>.checkpoint_every`): a ratio is only as fine as "
                      "they are."]
    return lines
