"""The exploration measure of Table 1 and Figure 6 from the methods' own untrained policies."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import Params, load_params
from pipeline.exploration.tables import measure_exploration
from pipeline.skills.exploration import object_moved
from tests.test_rl_methods import skills_blob, skills_file  # noqa: F401


def exploration_params(**changes) -> Params:
    raw = load_params().model_dump(mode="json")
    raw["exploration"].update({"tasks": ["slippery_push", "table_cleanup"], "steps": 60,
                               "figure_task": "slippery_push", "figure_episodes": 1, **changes})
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
        assert entry["steps"] == 60 and 0.0 <= entry["share"] <= 1.0
        assert {t: r["steps"] for t, r in entry["tasks"].items()} == {"slippery_push": 30,
                                                                     "table_cleanup": 30}
        (trace,) = entry["tasks"]["slippery_push"]["traces"]  # 30 steps inside one episode
        assert len(trace["gripper"]) == len(trace["objects"]) == 31
        assert entry["tasks"]["table_cleanup"]["traces"] == []
        starts.add((tuple(trace["gripper"][0]), tuple(trace["objects"][0][0])))
        # the tally is the measure applied to the very states the trace kept
        objects = np.array(trace["objects"])[:, 0]
        moved = sum(bool(object_moved(a, b, [slice(0, 3)], params.skills.exploration.threshold))
                    for a, b in zip(objects[:-1], objects[1:]))
        assert entry["tasks"]["slippery_push"]["moving_steps"] == moved
        for task, r in entry["tasks"].items():  # the per-episode counts add up to the tally
            assert np.sum(r["episode_counts"], axis=0).tolist() == [r["steps"], r["moving_steps"]]
        low, high = entry["share_ci"]
        assert 0.0 <= low <= entry["share"] <= high <= 1.0
    assert len(starts) == 1  # every strategy from the same start state
    # seeded: the same numbers again, and the worker processes change none of them
    assert params.exploration.workers == 2
    in_process = exploration_params(workers=1)
    again = measure_exploration(in_process, {"block": skills_blob})
    assert {s: {t: r["episode_counts"] for t, r in e["tasks"].items()} for s, e in again.items()} \
        == {s: {t: r["episode_counts"] for t, r in e["tasks"].items()} for s, e in results.items()}


def test_the_share_interval_resamples_whole_episodes_per_task():
    from pipeline.exploration.tables import share_interval

    same = [[[10, 3]] * 20, [[10, 3]] * 5]  # every episode alike: no spread to resample
    assert share_interval(same, seed=0) == pytest.approx((0.3, 0.3))
    mixed = [[[10, 0]] * 10 + [[10, 10]] * 10, [[10, 5]] * 10]  # share 0.5 overall
    low, high = share_interval(mixed, seed=0)
    assert low < 0.5 < high and high - low > 0.1
    assert share_interval(mixed, seed=0) == (low, high)  # seeded
    # more episodes of the same kind: a narrower interval
    low4, high4 = share_interval([task * 4 for task in mixed], seed=0)
    assert high4 - low4 < (high - low) * 0.7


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


def test_the_report_draws_table_1_and_figure_6_from_the_measure(measured, tmp_path):
    from pipeline.report.exploration import plot_exploration, table_lines

    params, results = measured
    content = {"params": params.exploration.model_dump(mode="json"), "strategies": results}
    rows = [line for line in table_lines(content) if line.startswith("| ") and "`" in line]
    assert [row.split(" | ")[0] for row in rows] == ["| skill prior", "| skill space",
                                                      "| behaviour prior", "| Gaussian"]
    assert rows[0].endswith("| 45.40% |") and rows[3].endswith("| 0.56% |")
    assert f"{results['gaussian']['share']:.2%}" in rows[3]
    low, high = results["gaussian"]["share_ci"]
    assert f"[{low:.1%}, {high:.1%}]" in rows[3]
    figure = plot_exploration(content, tmp_path / "exploration.png")
    assert figure.stat().st_size > 10_000
