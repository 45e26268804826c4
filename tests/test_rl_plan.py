"""``python -m stages.rl --plan``: the sweep's trials, task steps, core-hours and wall time."""

from __future__ import annotations

import pytest

from pipeline.config import load_params
from pipeline.rl.sweep.plan import PlannedMethod, plan, wall_seconds
from stages.rl import main


def test_the_plan_holds_every_trial_of_the_grid_with_its_budget():
    params = load_params(scale="paper")
    planned = plan(params)
    rl = params.rl
    assert [(p.task, p.method) for p in planned] == [
        (task, method) for task in rl.tasks for method in rl.methods_of(task)]
    for p in planned:
        assert p.seeds == len(rl.seeds_of(p.method))
        assert p.task_steps == rl.env_steps_of(p.task, p.method)
        assert p.cpus == 1 + rl.num_env_runners
        assert p.trial_seconds > 0
    by_method = {p.method: p.trial_seconds for p in planned if p.task == "slippery_push"}
    # the costlier a method per task step, the longer its trials
    assert by_method["reskill_sac"] > by_method["sac"] > by_method["reskill"]


def test_the_plan_gives_each_method_its_own_budget_and_each_task_its_physics():
    params = load_params()
    planned = {(p.task, p.method): p for p in plan(params)}
    long, short = planned["slippery_push", "reskill"], planned["slippery_push", "reskill_no_prior"]
    factor = params.rl.tasks["slippery_push"].method_budgets["reskill"].env_steps_factor
    assert short.task_steps == params.rl.env_steps
    assert long.task_steps == round(factor * params.rl.env_steps) > 5 * short.task_steps
    assert long.trial_seconds > 5 * short.trial_seconds
    # the same trials, 50 MuJoCo substeps per task step against 20
    ratio = (planned["pyramid_stack", "reskill_no_prior"].trial_seconds
             / planned["table_cleanup", "reskill_no_prior"].trial_seconds)
    assert 1.3 < ratio < 2.0


def test_trials_pack_onto_the_slots_that_free_first():
    rows = [PlannedMethod("t", "a", seeds=3, task_steps=1, cpus=2, trial_seconds=10.0),
            PlannedMethod("t", "b", seeds=1, task_steps=1, cpus=2, trial_seconds=25.0),
            PlannedMethod("u", "a", seeds=2, task_steps=1, cpus=2, trial_seconds=7.0)]
    assert wall_seconds(rows, nodes=1, cores=2) == {"t": 55.0, "u": 14.0}  # one slot: in turn
    assert wall_seconds(rows, nodes=1, cores=5) == {"t": 30.0, "u": 7.0}  # 2 slots: 25 | 10+10+10
    assert wall_seconds(rows, nodes=4, cores=2) == {"t": 25.0, "u": 7.0}  # one slot each
    with pytest.raises(ValueError, match="--cores 1"):
        wall_seconds(rows, nodes=8, cores=1)


def test_plan_command_prints_the_papers_grid_and_trains_nothing(capsys, tmp_path):
    params = load_params(scale="paper")
    total = sum(len(params.rl.seeds_of(m)) * params.rl.env_steps_of(t)
                for t in params.rl.tasks for m in params.rl.methods_of(t))
    assert main(["--plan", "--scale", "paper", "--nodes", "4", "--cores", "32"]) == 0
    out = capsys.readouterr().out
    assert f"{total:,}" in out.splitlines()[-2]
    assert "wall time on 4 node(s) x 32 cores" in out


def test_plan_command_refuses_a_bad_cluster_shape_by_name(capsys):
    assert main(["--plan", "--nodes", "0"]) == 2
    assert "--nodes 0" in capsys.readouterr().err
    assert main(["--plan", "--task", "nowhere"]) == 2
    assert "--task 'nowhere'" in capsys.readouterr().err


def test_a_sweep_without_plan_still_needs_a_task():
    with pytest.raises(SystemExit) as err:
        main([])
    assert err.value.code == 2
