"""The exploration measure of Table 1 and Figure 6 from the methods' own untrained policies."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import Params, load_params
from pipeline.exploration.tables import explore_task, measure_exploration
from pipeline.rl.methods import get_method
from pipeline.skills.exploration import object_moved
from tests.test_rl_methods import skills_blob, skills_file  # noqa: F401


def exploration_params(**changes) -> Params:
    raw = load_params().model_dump(mode="json")
    raw["exploration"].update({"tasks": ["slippery_push", "table_cleanup"], "steps": 60,
                               "seeds": [0, 1], "figure_task": "slippery_push",
                               "figure_episodes": 1, **changes})
    return Params.model_validate(raw)


@pytest.fixture(scope="module")
def measured(skills_blob):  # noqa: F811
    params = exploration_params()
    return params, measure_exploration(params, {"block": skills_blob})


def test_every_strategy_explores_the_same_start_states_for_its_steps(measured, skills_blob):  # noqa: F811
    params, results = measured
    assert list(results) == ["skill_prior", "skill_space", "behaviour_prior", "gaussian"]
    starts = set()
    for strategy, entry in results.items():
        assert entry["method"] == params.exploration.strategies[strategy]
        assert entry["steps"] == 2 * 60 and 0.0 <= entry["share"] <= 1.0  # two seeds
        assert {t: r["steps"] for t, r in entry["tasks"].items()} == {"slippery_push": 60,
                                                                     "table_cleanup": 60}
        assert len(entry["share_per_seed"]) == 2
        # the first seed's first episode is traced, 30 steps inside one episode
        (trace,) = entry["tasks"]["slippery_push"]["traces"]
        assert len(trace["gripper"]) == len(trace["objects"]) == 31
        assert entry["tasks"]["table_cleanup"]["traces"] == []
        starts.add((tuple(trace["gripper"][0]), tuple(trace["objects"][0][0])))
        # the tally is the measure applied to the very states the trace kept
        objects = np.array(trace["objects"])[:, 0]
        moved = sum(bool(object_moved(a, b, [slice(0, 3)], params.skills.exploration.threshold))
                    for a, b in zip(objects[:-1], objects[1:]))
        for task, r in entry["tasks"].items():  # the per-episode counts add up to the tally
            assert [s["seed"] for s in r["seeds"]] == [0, 1]
            counts = [c for s in r["seeds"] for c in s["episode_counts"]]
            assert np.sum(counts, axis=0).tolist() == [r["steps"], r["moving_steps"]]
            assert [s["steps"] for s in r["seeds"]] == [30, 30]
        first = entry["tasks"]["slippery_push"]["seeds"][0]
        assert first["moving_steps"] == moved  # the traced episode is the first seed's
        low, high = entry["share_ci"]
        assert 0.0 <= low <= entry["share"] <= high <= 1.0
    assert len(starts) == 1  # every strategy from the same start state
    # seeded: the same numbers again, and the worker processes change none of them
    assert params.exploration.workers == 2
    in_process = exploration_params(workers=1)
    again = measure_exploration(in_process, {"block": skills_blob})
    assert counts_of(again) == counts_of(results)


def counts_of(results: dict, seeds: slice = slice(None)) -> dict:
    """Per strategy and task the episodes' [steps, moving] of the ``seeds``-th seeds."""
    return {strategy: {task: [seed["episode_counts"] for seed in r["seeds"][seeds]]
                       for task, r in entry["tasks"].items()}
            for strategy, entry in results.items()}


def test_each_seed_draws_its_own_networks_and_start_states(measured, skills_blob):  # noqa: F811
    from pipeline.exploration.tables import episode_seed

    params, results = measured
    # a seed explores as it does alone: its draws do not depend on the other seeds listed
    alone = measure_exploration(exploration_params(seeds=[1]), {"block": skills_blob})
    assert counts_of(alone) == counts_of(results, slice(1, 2))
    # and the two seeds start from other states
    traced = [explore_task(get_method("reskill"), params, "slippery_push", skills_blob, 10, seed,
                           traced_episodes=1)["traces"][0] for seed in (0, 1)]
    assert [t["seed"] for t in traced] == [0, 10]
    assert traced[0]["objects"][0] != traced[1]["objects"][0]
    # no start state is shared between seeds: a job runs at most its steps in episodes
    steps = 30
    starts = [{episode_seed(seed, steps, e) for e in range(steps)} for seed in (0, 1, 2)]
    assert not (starts[0] & starts[1]) and not (starts[1] & starts[2])
    assert min(starts[0]) == 0


def test_the_share_interval_resamples_seeds_then_whole_episodes_per_task():
    from pipeline.exploration.tables import share_interval

    same = [[[[10, 3]] * 20, [[10, 3]] * 5]]  # one seed, every episode alike: no spread
    assert share_interval(same, seed=0) == pytest.approx((0.3, 0.3))
    mixed = [[[[10, 0]] * 10 + [[10, 10]] * 10, [[10, 5]] * 10]]  # share 0.5 overall
    low, high = share_interval(mixed, seed=0)
    assert low < 0.5 < high and high - low > 0.1
    assert share_interval(mixed, seed=0) == (low, high)  # seeded
    # more episodes of the same kind: a narrower interval
    low4, high4 = share_interval([[task * 4 for task in mixed[0]]], seed=0)
    assert high4 - low4 < (high - low) * 0.7
    # two seeds that disagree: the interval spans the seeds, which the same episodes pooled
    # as one seed would hide
    apart = [[[[10, 2]] * 50], [[[10, 8]] * 50]]
    low, high = share_interval(apart, seed=0)
    assert low == pytest.approx(0.2) and high == pytest.approx(0.8)
    pooled = [[[[10, 2]] * 50 + [[10, 8]] * 50]]
    low1, high1 = share_interval(pooled, seed=0)
    assert high1 - low1 < 0.2


def test_a_strategy_that_hides_task_steps_is_refused_by_name(skills_blob):  # noqa: F811
    params = exploration_params(strategies={"skill_prior": "reskill_no_residual"})
    with pytest.raises(ValueError, match="reskill_no_residual runs 10 task steps in one env step"):
        measure_exploration(params, {"block": skills_blob})


def test_exploration_params_name_unknown_methods_and_tasks():
    with pytest.raises(ValueError, match=r"exploration.strategies.gaussian = 'bogus': unknown method"):
        exploration_params(strategies={"gaussian": "bogus"})
    with pytest.raises(ValueError, match=r"exploration.figure_task = 'complex_hook': not in "
                                         r"exploration.tasks \(slippery_push, table_cleanup\)"):
        exploration_params(figure_task="complex_hook")
    with pytest.raises(ValueError, match=r"exploration.seeds = \[0, 1, 0\]: a seed is listed twice"):
        exploration_params(seeds=[0, 1, 0])


def test_the_report_draws_table_1_and_figure_6_from_the_measure(measured, tmp_path):
    from pipeline.report.exploration import plot_exploration, table_lines

    params, results = measured
    content = {"params": params.exploration.model_dump(mode="json"), "strategies": results}
    rows = [line for line in table_lines(content) if line.startswith("| ") and "`" in line]
    assert [row.split(" | ")[0] for row in rows] == ["| skill prior", "| skill space",
                                                      "| behaviour prior", "| Gaussian"]
    assert rows[0].endswith("| 45.40% |") and rows[3].endswith("| 0.56% |")
    per_seed = " / ".join(f"{share:.1%}" for share in results["skill_prior"]["share_per_seed"])
    assert f"| {per_seed} |" in rows[0]
    assert f"{results['gaussian']['share']:.2%}" in rows[3]
    low, high = results["gaussian"]["share_ci"]
    assert f"[{low:.1%}, {high:.1%}]" in rows[3]
    figure = plot_exploration(content, tmp_path / "exploration.png")
    assert figure.stat().st_size > 10_000
