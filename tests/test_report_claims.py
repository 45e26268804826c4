"""The claims table (``pipeline.report.claims``): verdicts from intervals, on summaries that
``final_summary`` computes from evaluation records."""

from __future__ import annotations

import pytest

from pipeline.report import claims
from pipeline.report.claims import NOT_DECIDED, NOT_REPRODUCED, NOT_RUN, REPRODUCED, Rate
from pipeline.rl.evaluation.results import final_summary

EPISODES = 100


def records(method: str, rates: list[float], steps=(1000.0, 2000.0)) -> list[dict]:
    """One record per seed and step: at the last step each seed succeeds in ``rate`` of its
    episodes (before it, in none)."""
    out = []
    for seed, rate in enumerate(rates):
        for step in steps:
            wins = round(rate * EPISODES) if step == steps[-1] else 0
            outcomes = [1] * wins + [0] * (EPISODES - wins)
            out.append({"method": method, "seed": seed, "env_steps": step, "wall_s": step / 100,
                        "success_rate": wins / EPISODES, "successes": outcomes})
    return out


def task_summary(rates: dict[str, list[float]], scripted: tuple[float, float, float]) -> dict:
    recs = [r for method, rs in rates.items() for r in records(method, rs)]
    value, low, high = scripted
    return {"methods": final_summary(recs, list(rates)),
            "scripted": {"controller": "push", "success_rate": value, "ci95": [low, high]}}


def by_claim(verdicts, task="slippery_push") -> dict[str, str]:
    return {v.claim: v.verdict for v in verdicts if v.scope == task}


def test_intervals_decide_a_comparison_only_when_they_lie_apart():
    high, mid, low = Rate("h", 0.9, 0.85, 0.95), Rate("m", 0.6, 0.5, 0.9), Rate("l", 0.1, 0.05, 0.2)
    assert claims.above(high, low) == REPRODUCED
    assert claims.above(low, high) == NOT_REPRODUCED
    assert claims.above(high, mid) == NOT_DECIDED
    assert claims.below(low, 0.3) == REPRODUCED and claims.below(high, 0.3) == NOT_REPRODUCED
    assert claims.below(mid, 0.7) == NOT_DECIDED
    assert claims.combined([REPRODUCED, REPRODUCED]) == REPRODUCED
    assert claims.combined([REPRODUCED, NOT_DECIDED]) == NOT_DECIDED
    assert claims.combined([NOT_DECIDED, NOT_REPRODUCED]) == NOT_REPRODUCED
    assert claims.combined([]) == NOT_RUN


def test_a_run_where_reskill_wins_reproduces_the_paper_and_one_where_it_loses_does_not():
    winning = task_summary({"reskill": [0.95, 0.9, 0.92], "reskill_no_residual": [0.5, 0.45, 0.55],
                            "reskill_no_prior": [0.1, 0.0, 0.05], "spirl": [0.3, 0.35, 0.3],
                            "parrot": [0.2, 0.1, 0.15], "ppo": [0.0, 0.0, 0.0],
                            "sac": [0.0, 0.01, 0.0], "hac": [0.0, 0.0, 0.0],
                            "bc_finetune": [0.2, 0.25, 0.3]}, (0.65, 0.58, 0.71))
    verdicts = claims.decide({"slippery_push": winning}, ["slippery_push"], None, 0.9, 0.1)
    assert by_claim(verdicts) == {c: REPRODUCED for c in "abcdefg"}
    losing = task_summary({"reskill": [0.4, 0.35, 0.38], "reskill_no_residual": [0.6, 0.58, 0.56],
                           "spirl": [0.4, 0.42, 0.36], "ppo": [0.3, 0.3, 0.3]},
                          (0.65, 0.58, 0.71))
    verdicts = claims.decide({"slippery_push": losing}, ["slippery_push"], None, 0.9, 0.1)
    assert by_claim(verdicts) == {
        "a": NOT_REPRODUCED,  # below the scripted controller
        "b": REPRODUCED,
        "c": NOT_REPRODUCED,  # ppo learnt 0.3: not a failure to learn
        "d": NOT_DECIDED,  # level with SPiRL (PaRRot did not run: not needed to decide)
        "e": NOT_REPRODUCED,
        "f": NOT_RUN,
        "g": REPRODUCED,  # no-residual's curve (to 0.58) lies above SPiRL's (to 0.39)
    }


def test_the_numbers_of_a_verdict_name_the_strongest_rival_and_the_intervals():
    summary = task_summary({"reskill": [0.9, 0.9], "spirl": [0.2, 0.3], "parrot": [0.5, 0.6]},
                           (0.1, 0.05, 0.2))
    (d,) = [v for v in claims.decide({"t": summary}, ["t"], None, 0.9, 0.1) if v.claim == "d"]
    assert d.numbers.startswith("reskill 0.90 [") and "strongest: parrot 0.55 [" in d.numbers
    lines = claims.table_lines([d])
    assert lines[2] == f"| (d) | t | {d.test} | {d.numbers} | reproduced |"


def test_the_numbers_show_the_rival_that_gives_the_verdict_not_the_strongest_one_beaten():
    summary = task_summary({"reskill": [0.5, 0.45], "parrot": [0.4, 0.5]}, (0.25, 0.2, 0.3))
    (a,) = [v for v in claims.decide({"t": summary}, ["t"], None, 0.9, 0.1) if v.claim == "a"]
    # above the controller, level with PaRRot: PaRRot is what leaves it undecided
    assert a.verdict == NOT_DECIDED and "strongest: parrot 0.45 [" in a.numbers


def test_held_out_variants_and_the_exploration_order_are_decided_by_their_intervals():
    recs = records("reskill", [0.9, 0.8, 0.85])
    for r in recs:  # the held-out objects: half the train objects' success
        r["variants"] = {"held_out": {"success_rate": r["success_rate"] / 2,
                                      "successes": [s if i % 2 else 0
                                                    for i, s in enumerate(r["successes"])]}}
    summary = {"methods": final_summary(recs, ["reskill"]),
               "scripted": {"controller": "hook", "success_rate": 0.5, "ci95": [0.43, 0.57]},
               "scripted_variants": {"held_out": {"controller": "hook", "success_rate": 0.1,
                                                  "ci95": [0.06, 0.15]}}}
    exploration = {"strategies": {
        "skill_prior": {"share": 0.40, "share_ci": [0.35, 0.45], "paper_share": 0.454},
        "skill_space": {"share": 0.12, "share_ci": [0.09, 0.15], "paper_share": 0.0939},
        "behaviour_prior": {"share": 0.10, "share_ci": [0.08, 0.13], "paper_share": 0.0800},
        "gaussian": {"share": 0.01, "share_ci": [0.0, 0.02], "paper_share": 0.0056}}}
    verdicts = claims.decide({"complex_hook": summary}, ["complex_hook"], exploration, 0.9, 0.1)
    (held_out,) = [v for v in verdicts if v.claim == "i"]
    assert (held_out.scope, held_out.verdict) == ("complex_hook: held_out", REPRODUCED)
    (order,) = [v for v in verdicts if v.claim == "h"]
    # skill space and behaviour prior overlap, and their intervals allow the paper's 1.17x
    assert order.verdict == NOT_DECIDED and order.numbers.startswith("skill_prior 40.0%")
    assert "skill_space / behaviour_prior at most 1.88x (paper 1.17x)" in order.numbers
    exploration["strategies"]["behaviour_prior"].update(share=0.05, share_ci=[0.03, 0.07])
    (order,) = [v for v in claims.decide({}, [], exploration, 0.9, 0.1) if v.claim == "h"]
    assert order.verdict == REPRODUCED and "at most" not in order.numbers


@pytest.mark.parametrize("skill_space_ci, behaviour_prior_ci, verdict", [
    ([0.29, 0.32], [0.30, 0.32], NOT_REPRODUCED),  # at most 1.07x: the paper's 1.99x ruled out
    ([0.20, 0.45], [0.20, 0.40], NOT_DECIDED),     # at most 2.25x: the paper's 1.99x allowed
])
def test_overlapping_shares_that_rule_out_the_papers_ratio_do_not_reproduce_the_order(
        skill_space_ci, behaviour_prior_ci, verdict):
    exploration = {"strategies": {  # Table 1's shares; ours level but for the Gaussian
        "skill_space": {"share": 0.30, "share_ci": skill_space_ci, "paper_share": 0.0939},
        "behaviour_prior": {"share": 0.31, "share_ci": behaviour_prior_ci,
                            "paper_share": 0.0472},
        "gaussian": {"share": 0.015, "share_ci": [0.011, 0.020], "paper_share": 0.0056}}}
    (order,) = [v for v in claims.decide({}, [], exploration, 0.9, 0.1) if v.claim == "h"]
    assert order.verdict == verdict
    assert "(paper 1.99x)" in order.numbers


@pytest.mark.parametrize("level", [0.0, 1.0])
def test_the_levels_are_parameters(level):
    summary = task_summary({"reskill": [0.5, 0.5]}, (0.5, 0.45, 0.55))
    verdicts = by_claim(claims.decide({"slippery_push": summary}, ["slippery_push"], None,
                                      level, level))
    assert verdicts["b"] == (NOT_REPRODUCED if level == 0.0 else REPRODUCED)


def test_the_claims_are_about_the_downstream_tasks_not_the_skills_own_task():
    from pipeline.config import load_params
    from pipeline.report.summary import claim_tasks

    params = load_params()
    tasks = claim_tasks(params)
    assert "block_collect" in params.rl.tasks and "block_collect" not in tasks
    assert tasks == [t for t in params.rl.tasks if t != "block_collect"]


def curve(method: str, rates_by_step: dict[float, list[float]]) -> list[dict]:
    """Records of ``method``: at each step, each seed succeeds in its ``rate`` of the episodes."""
    out = []
    for step, rates in rates_by_step.items():
        for seed, rate in enumerate(rates):
            wins = round(rate * EPISODES)
            out.append({"method": method, "seed": seed, "env_steps": step, "wall_s": step / 100,
                        "success_rate": wins / EPISODES,
                        "successes": [1] * wins + [0] * (EPISODES - wins)})
    return out


def test_methods_with_different_budgets_are_compared_at_the_smaller_one():
    # reskill trained 10x longer: far above SPiRL at its own end, below it at SPiRL's budget
    k = 1000.0
    recs = (curve("reskill", {30 * k: [0.1] * 3, 60 * k: [0.2] * 3, 300 * k: [0.9] * 3,
                              600 * k: [0.95] * 3})
            + curve("reskill_no_residual", {30 * k: [0.1] * 3, 60 * k: [0.3] * 3, 600 * k: [0.5] * 3})
            + curve("spirl", {30 * k: [0.5] * 3, 60 * k: [0.7] * 3}))
    summary = {"methods": final_summary(recs, ["reskill", "reskill_no_residual", "spirl"], 60 * k),
               "scripted": {"controller": "push", "success_rate": 0.6, "ci95": [0.55, 0.65]}}
    assert summary["methods"]["reskill"]["by_steps"]["60000"]["mean"] == pytest.approx(0.2)
    verdicts = {v.claim: v for v in claims.decide({"t": summary}, ["t"], None, 0.9, 0.1)
                if v.scope == "t"}
    assert verdicts["d"].verdict == NOT_REPRODUCED  # 0.20 at 60k against SPiRL's 0.70 at 60k
    assert "reskill at 60k 0.20" in verdicts["d"].numbers and "spirl 0.70" in verdicts["d"].numbers
    assert verdicts["e"].verdict == REPRODUCED  # the same budget: the finals, 0.95 against 0.50
    assert "reskill 0.95" in verdicts["e"].numbers
    assert verdicts["a"].verdict == NOT_REPRODUCED  # SPiRL is a baseline, at 60k
    # against a scripted controller (no budget) reskill's final rate counts
    assert claims._above_all("a", "t", summary["methods"], [claims.scripted_rate(
        summary["scripted"])], "test").verdict == REPRODUCED
    # the AUC spans the budget both had: reskill's 300k and 600k evaluations are left out
    assert summary["methods"]["reskill"]["auc"]["value"] == pytest.approx((0.1 + 0.2) / 2)


def test_a_longer_trial_without_an_evaluation_at_the_shared_budget_is_not_decided():
    recs = (curve("reskill", {600e3: [0.95] * 3})
            + curve("reskill_no_residual", {60e3: [0.1] * 3}))
    summary = {"methods": final_summary(recs, ["reskill", "reskill_no_residual"]),
               "scripted": {"controller": "push", "success_rate": 0.6, "ci95": [0.55, 0.65]}}
    verdict = next(v for v in claims.decide({"t": summary}, ["t"], None, 0.9, 0.1)
                   if v.claim == "e")
    assert verdict.verdict == NOT_DECIDED and "no evaluation at a shared budget" in verdict.numbers
