"""Each seed against the scripted controller (``pipeline.report.per_seed``): the report's view of
a target such as "above the controller on 2 of 3 seeds"."""

from __future__ import annotations

import pytest

from pipeline.config import load_params
from pipeline.controllers.evaluate import wilson_interval
from pipeline.report import per_seed
from pipeline.report.summary import seeds_lines

EPISODES = 100
CONTROLLER = {"controller": "pick_and_place", "success_rate": 0.0,
              "ci95": list(wilson_interval(0, 200))}


def records(method: str, wins_per_seed: list[int], steps=(60e3, 700e3)) -> list[dict]:
    """At the last step seed i succeeds in ``wins_per_seed[i]`` of its episodes, before it in
    all of them (so that a seed's earlier evaluation cannot be the one counted)."""
    out = []
    for seed, wins in enumerate(wins_per_seed):
        for step in steps:
            won = wins if step == steps[-1] else EPISODES
            out.append({"method": method, "seed": seed, "env_steps": step,
                        "success_rate": won / EPISODES,
                        "successes": [1] * won + [0] * (EPISODES - won)})
    return out


def test_a_seed_is_above_the_controller_only_when_its_own_interval_is():
    # 2 successes in 100: above the controller's rate, but its interval reaches below 0.019
    entry = per_seed.against_scripted(records("reskill", [0, 15, 27, 2]), "reskill", CONTROLLER)
    assert [s["above_scripted"] for s in entry["seeds"]] == [False, True, True, False]
    assert entry["above_scripted"] == 2
    seed_1 = entry["seeds"][1]
    assert seed_1["env_steps"] == 700e3 and seed_1["success_rate"] == pytest.approx(0.15)
    assert seed_1["ci95"] == pytest.approx(list(wilson_interval(15, EPISODES)))
    assert per_seed.against_scripted(records("reskill", [50]), "spirl", CONTROLLER) is None


def test_the_table_gives_each_seed_and_the_count_above():
    entry = per_seed.against_scripted(records("reskill", [0, 15, 27]), "reskill", CONTROLLER)
    lines = per_seed.table_lines({"table_cleanup": [entry]}, {"table_cleanup": CONTROLLER})
    row = lines[-1]
    assert row.startswith("| table_cleanup | reskill | 700k | 0: 0.00 [0.00, 0.04]; 1: 0.15")
    assert "0.15 [0.09, 0.23]*" in row and "0.00 [0.00, 0.04];" in row
    assert "| 2 of 3 (scripted pick_and_place 0.00 [0.00, 0.02]) |" in row


def test_the_report_splits_the_multi_seed_methods_on_the_claims_tasks():
    params = load_params()
    multi = [m for m in params.rl.methods if len(params.rl.seeds_of(m)) > 1]
    single = [m for m in params.rl.methods if len(params.rl.seeds_of(m)) == 1]
    assert multi and single
    tasks = ("block_collect", "table_cleanup")
    recs = {task: [r for m in params.rl.methods_of(task) for r in records(m, [20, 0, 30])]
            for task in tasks}
    summary = {task: {"scripted": CONTROLLER} for task in params.rl.tasks}
    lines = seeds_lines(params, summary, recs)
    rows = [line for line in lines if line.startswith("| table_cleanup")]
    assert [row.split(" | ")[1] for row in rows] == [
        m for m in params.rl.methods_of("table_cleanup") if m in multi]
    assert not any(line.startswith("| block_collect") for line in lines)  # the skills' own task
    stored = summary["table_cleanup"]["seeds_against_scripted"]
    assert {e["method"] for e in stored} <= set(multi)
    assert all(e["above_scripted"] == 2 for e in stored)
