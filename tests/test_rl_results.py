"""Evaluation statistics: pooled success rates, bootstrap intervals, steps to a success rate."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.rl.evaluation.results import bootstrap_ci, final_summary, steps_to_reach


def record(method, seed, steps, outcomes, wall=None):
    r = {"method": method, "seed": seed, "env_steps": steps, "success_rate": float(np.mean(outcomes)),
         "successes": outcomes, "stochastic_success_rate": float(np.mean(outcomes[::-1])),
         "stochastic_successes": outcomes[::-1]}
    if wall is not None:
        r["wall_s"] = wall
    return r


def test_bootstrap_interval_holds_the_rate_and_narrows_with_episodes():
    rng = np.random.default_rng(0)
    few = [list(rng.random(20) < 0.3) for _ in range(3)]
    many = [list(rng.random(400) < 0.3) for _ in range(3)]
    (a, b), (c, d) = bootstrap_ci(few), bootstrap_ci(many)
    assert a < 0.3 < b and c < 0.3 < d
    assert d - c < (b - a) / 2


def test_seed_spread_widens_the_interval():
    # same pooled rate 0.5: seeds that disagree (0 / 1) must give a wider interval than seeds
    # that agree, which an interval over pooled episodes alone would not show
    agree = [[1, 0] * 50, [0, 1] * 50, [1, 0] * 50]
    disagree = [[1] * 100, [0] * 100, [1] * 50 + [0] * 50]
    (a, b), (c, d) = bootstrap_ci(agree), bootstrap_ci(disagree)
    assert d - c > 2 * (b - a)


def test_final_summary_uses_each_seeds_last_evaluation():
    records = [record("m", 0, 100, [0] * 10), record("m", 0, 200, [1] * 10),
               record("m", 1, 200, [1] * 5 + [0] * 5)]
    summary = final_summary(records, ["m", "absent"])
    assert set(summary) == {"m"}
    entry = summary["m"]
    assert entry["seeds"] == 2 and entry["deterministic"]["episodes"] == 20
    assert entry["deterministic"]["mean"] == pytest.approx(0.75)
    assert entry["success_rate"] == pytest.approx(0.75) and entry["success_rate_std"] == pytest.approx(0.25)
    low, high = entry["stochastic"]["ci95"]
    assert low <= entry["stochastic"]["mean"] <= high


def test_steps_to_reach_is_the_first_point_of_the_mean_curve():
    records = [record("m", 0, s, [1] * k + [0] * (10 - k), wall=s / 100)
               for s, k in ((10, 0), (20, 4), (30, 8))]
    records += [record("m", 1, s, [1] * k + [0] * (10 - k), wall=s / 50)
                for s, k in ((10, 2), (20, 4), (30, 6))]
    reached = steps_to_reach(records, "m", 0.5)
    assert reached["env_steps"] == 30  # means 0.1, 0.4, 0.7
    assert reached["wall_s"] == pytest.approx((0.3 + 0.6) / 2)
    assert steps_to_reach(records, "m", 0.9) is None


def test_a_mean_of_exactly_the_threshold_reaches_it():
    # (0.48 + 0.57 + 0.45) / 3 is 0.49999999999999994 in floating point
    records = [record("m", seed, 100, [1] * k + [0] * (100 - k))
               for seed, k in enumerate((48, 57, 45))]
    assert steps_to_reach(records, "m", 0.5) == {"env_steps": 100, "wall_s": None}


def test_iqm_trims_a_quarter_of_the_seeds_off_each_end_and_is_the_mean_below_four():
    from pipeline.rl.evaluation.results import interquartile_mean

    assert interquartile_mean([0.0, 0.5, 0.6, 1.0]) == pytest.approx(0.55)  # middle two
    assert interquartile_mean([0.1, 0.2, 0.9]) == pytest.approx(0.4)  # 3 seeds: nothing cut
    # one diverged seed of eight moves the IQM far less than the mean
    scores = [0.8] * 7 + [0.0]
    assert interquartile_mean(scores) == pytest.approx(0.8) and np.mean(scores) == pytest.approx(0.7)
    # rliable's definition, scipy's trim_mean, for any number of seeds
    from scipy.stats import trim_mean

    rng = np.random.default_rng(0)
    for n in range(1, 13):
        values = rng.random(n)
        assert interquartile_mean(values) == pytest.approx(trim_mean(values, 0.25), abs=1e-12)


def test_auc_is_the_curves_average_height_over_the_steps_it_spans():
    from pipeline.rl.evaluation.results import normalized_auc

    rising = [record("m", 0, s, [1] * k + [0] * (10 - k)) for s, k in ((0, 0), (100, 10))]
    assert normalized_auc(rising) == pytest.approx(0.5)
    # the same final rate reached earlier has the larger area
    early = [record("m", 0, s, [1] * k + [0] * (10 - k)) for s, k in ((0, 0), (20, 10), (100, 10))]
    assert normalized_auc(early) == pytest.approx(0.9)
    assert normalized_auc(rising[1:]) == 1.0  # one evaluation: its rate


def test_final_summary_has_iqm_and_auc_with_intervals_over_seeds():
    records = []
    for seed, final in enumerate((2, 6, 7, 9)):
        records += [record("m", seed, 100, [0] * 10),
                    record("m", seed, 200, [1] * final + [0] * (10 - final))]
    entry = final_summary(records, ["m"])["m"]
    assert entry["iqm"]["value"] == pytest.approx(0.65)  # (0.6 + 0.7) / 2
    assert entry["iqm"]["per_seed"] == [0.2, 0.6, 0.7, 0.9]
    assert entry["auc"]["value"] == pytest.approx(np.mean([0.1, 0.3, 0.35, 0.45]))
    for key in ("iqm", "auc"):
        low, high = entry[key]["ci95"]
        assert low <= entry[key]["value"] <= high and low < high


def test_stochastic_rates_sampled_only_at_the_end_reach_the_summary_and_no_earlier_step(tmp_path):
    # rl.evaluation.stochastic = "final": earlier evaluations carry no stochastic keys
    from pipeline.report.summary import write_curves_csv

    records = [record("m", seed, steps, [1] * 3 + [0] * 7) for seed in (0, 1) for steps in (100, 200)]
    for r in records:
        if r["env_steps"] == 100:
            del r["stochastic_success_rate"], r["stochastic_successes"]
    summary = final_summary(records, ["m"])["m"]
    assert summary["stochastic"]["episodes"] == 20 and summary["stochastic"]["mean"] == 0.3
    rows = (write_curves_csv({"t": records}, ["m"], tmp_path / "curves.csv")
            .read_text().splitlines())
    stochastic = {row.split(",")[3]: row.split(",")[-1] for row in rows[1:]}
    assert stochastic == {"100": "", "200": "0.3000"}


def test_matched_success_compares_the_steps_to_the_lower_final_rate_and_the_wall_per_step():
    from pipeline.report.efficiency import compare, table_lines

    def curve(method, seed, rates, wall_per_step, drift=None):
        out = []
        for i, k in enumerate(rates, start=1):
            r = record(method, seed, 1000 * i, [1] * k + [0] * (10 - k), wall=wall_per_step * 1000 * i)
            if drift is not None:
                r["skill_drift"] = {"gripper_m": 2 * drift * i, "object_m": drift * i}
            out.append(r)
        return out

    # fast: mean curve 0.2, 0.5, 0.6, 0.6; slow: 0.0, 0.1, 0.3, 0.4 -> matched level 0.4
    records = (curve("fast", 0, [2, 6, 6, 6], 0.03, drift=0.01) + curve("fast", 1, [2, 4, 6, 6], 0.05, drift=0.02)
               + curve("slow", 0, [0, 1, 3, 4], 0.01) + curve("slow", 1, [0, 1, 3, 4], 0.01))
    entry = compare(records, "fast", "slow", min_success=0.1)
    assert entry["level"] == pytest.approx(0.4)
    assert entry["steps"]["fast"]["env_steps"] == 2000 and entry["steps"]["slow"]["env_steps"] == 4000
    assert entry["ratio"] == pytest.approx(2.0)
    assert entry["wall_s_per_step"]["fast"] == pytest.approx(0.04)
    assert entry["wall_ratio"] == pytest.approx(4.0)
    assert entry["skill_drift"] == {"fast": {"gripper_m": pytest.approx(0.12),
                                             "object_m": pytest.approx(0.06)}, "slow": None}
    # the slower method is the reference: its ratio is the inverse
    assert compare(records, "slow", "fast", min_success=0.1)["ratio"] == pytest.approx(0.5)
    assert entry["evaluated_at"] == [1000, 2000, 3000, 4000]
    lines = table_lines({"t": [entry]}, 0.1)
    row = next(line for line in lines if line.startswith("| t |"))
    assert "0.40" in row and "2.00x" in row and "(4.0x)" in row and "12.0 / 6.0 vs -" in row
    assert "(1k, 2k, 3k, 4k task steps" in lines[-1]

    # a level below the minimum gives no ratio, and a method without records no entry
    flat = curve("flat", 0, [0, 0, 1, 0], 0.01)
    low = compare(records + flat, "fast", "flat", min_success=0.1)
    assert low["level"] == 0.0 and low["ratio"] is None and low["steps"] == {}
    assert any("none (level < 0.10)" in line for line in table_lines({"t": [low]}, 0.1))
    assert compare(records, "fast", "absent", min_success=0.1) is None


def test_rates_by_steps_pool_the_evaluations_every_seed_had():
    from pipeline.rl.evaluation.results import rates_by_steps

    records = [record("m", 0, 10, [1, 0]), record("m", 1, 10, [1, 1]), record("m", 0, 20, [1, 1]),
               record("m", 1, 30, [0, 0]), record("other", 0, 10, [0, 0])]
    rates = rates_by_steps(records, "m")
    assert list(rates) == ["10"]  # 20 and 30: one seed each
    assert rates["10"]["mean"] == 0.75 and rates["10"]["episodes"] == 4
