"""The paper's claims, each decided from this run's numbers: the claims table of the report.

Every claim is a comparison of 95% intervals (the pooled final success rates of
``pipeline.rl.evaluation.results.final_summary``, the scripted controllers' Wilson intervals, the
normalised AUC's interval over seeds, the exploration shares' intervals over episodes):

- "A above B" is *reproduced* when A's interval lies wholly above B's, *not reproduced* when B's
  lies wholly above A's, and *not decided* when they overlap;
- "A below a level" is *reproduced* when A's interval lies wholly below it, *not reproduced* when
  wholly above, else *not decided*;
- a claim over several comparisons (every baseline, every pair of an ordering) is *reproduced*
  when all are, *not reproduced* when any is not, else *not decided*;
- a claim whose methods the run does not have is *not run*;
- two methods that trained for different task steps (``rl.tasks.<task>.method_budgets``) are
  compared at the smaller budget: the longer one's evaluation at that count
  (``at_common_budget``); a scripted controller against ``reskill``'s final rate.

The claims, lettered as in ``docs/results.md``: (a) ReSkill beats every baseline in final success
on each task (the paper's Fig. 5); (b) the scripted controllers are sub-optimal on every task
(below ``report.claims_suboptimal_below``); (c) SAC, PPO and HAC fail to learn (below
``report.claims_fail_below``); (d) PaRRot and SPiRL trail ReSkill; (e) the residual is needed
for high final success (``reskill`` above ``reskill_no_residual``, Fig. 6); (f) the prior is needed
(``reskill`` above ``reskill_no_prior``; PyramidStack above all); (g) ReSkill without residual
converges faster than SPiRL (normalised AUC); (h) Table 1's ordering of the four exploration
strategies (also *not reproduced* where two shares' intervals overlap but rule out the paper's
ratio between them); (i) ``reskill`` above the scripted controller on each held-out variant
(``rl.tasks.<task>.evaluate_on``); (j) ``reskill_sac`` against ``reskill`` in task steps and wall
time to matched success (``pipeline.report.efficiency``; one curve per method, so no interval:
reported, not decided).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

REPRODUCED, NOT_REPRODUCED, NOT_DECIDED, NOT_RUN = (
    "reproduced", "not reproduced", "not decided", "not run")
BASELINES = ("bc_finetune", "ppo", "sac", "hac", "spirl", "parrot")
"""The paper's baselines, against which claim (a) compares ReSkill (the ablations and
``reskill_sac`` have claims of their own)."""
FLAT_RL = ("sac", "ppo", "hac")
SKILL_BASELINES = ("parrot", "spirl")
RESKILL = "reskill"


@dataclass(frozen=True)
class Verdict:
    claim: str
    """The claim's letter."""
    scope: str
    """The task (or variant) it was decided on; empty for a claim over the whole run."""
    test: str
    numbers: str
    verdict: str


@dataclass(frozen=True)
class Rate:
    """A success rate (or another value in [0, 1]) with its 95% interval."""

    name: str
    value: float
    low: float
    high: float

    def __str__(self) -> str:
        return f"{self.name} {self.value:.2f} [{self.low:.2f}, {self.high:.2f}]"


def above(a: Rate, b: Rate) -> str:
    if a.low > b.high:
        return REPRODUCED
    if b.low > a.high:
        return NOT_REPRODUCED
    return NOT_DECIDED


def below(a: Rate, level: float) -> str:
    if a.high < level:
        return REPRODUCED
    if a.low >= level:
        return NOT_REPRODUCED
    return NOT_DECIDED


def combined(verdicts: list[str]) -> str:
    if not verdicts:
        return NOT_RUN
    if NOT_REPRODUCED in verdicts:
        return NOT_REPRODUCED
    return REPRODUCED if all(v == REPRODUCED for v in verdicts) else NOT_DECIDED


def method_rate(entry: dict, method: str, part: str = "deterministic") -> Rate | None:
    rates = entry.get(part) or {}
    if not rates:
        return None
    low, high = rates["ci95"]
    return Rate(method, rates["mean"], low, high)


def scripted_rate(baseline: dict) -> Rate:
    low, high = baseline["ci95"]
    return Rate(f"scripted {baseline['controller']}", baseline["success_rate"], low, high)


def decide(summary: dict, tasks: list[str], exploration: dict | None, suboptimal_below: float,
           fail_below: float) -> list[Verdict]:
    """Every claim's verdicts from the report's ``summary`` (per task: ``methods``, ``scripted``,
    ``scripted_variants``, ``efficiency``) and ``results/exploration.json``."""
    verdicts: list[Verdict] = []
    for task in tasks:
        if task not in summary:
            continue
        entries = summary[task]["methods"]
        methods = {m: r for m, e in entries.items() if (r := method_rate(e, m)) is not None}
        scripted = scripted_rate(summary[task]["scripted"])
        verdicts += [
            _above_all("a", task, entries, [*BASELINES, scripted], "reskill above every baseline "
                       "and the scripted controller"),
            Verdict("b", task, f"scripted controller below {suboptimal_below:.2f}", str(scripted),
                    below(scripted, suboptimal_below)),
            _below_all("c", task, methods, FLAT_RL, fail_below),
            _above_all("d", task, entries, list(SKILL_BASELINES), "reskill above PaRRot and "
                       "SPiRL"),
            _above_all("e", task, entries, ["reskill_no_residual"],
                       "reskill above reskill_no_residual"),
            _above_all("f", task, entries, ["reskill_no_prior"],
                       "reskill above reskill_no_prior"),
            _converges_faster(task, summary[task]["methods"]),
            *_held_out(task, summary[task]),
            *_efficiency(task, summary[task]),
        ]
    verdicts.append(_exploration_order(exploration))
    return [v for v in verdicts if v is not None]


def rate_at(entry: dict, method: str, steps: float) -> Rate | None:
    """``method``'s pooled deterministic success at its last evaluation of every seed at or
    before ``steps`` task steps (``by_steps`` of the summary), named with that count."""
    reached = [key for key in entry.get("by_steps", {}) if float(key) <= steps * (1 + 1e-6)]
    if not reached:
        return None
    key = max(reached, key=float)
    low, high = entry["by_steps"][key]["ci95"]
    return Rate(f"{method} at {float(key) / 1000:.0f}k", entry["by_steps"][key]["mean"], low, high)


def at_common_budget(entries: dict, a: str, b: str) -> tuple[Rate | None, Rate | None]:
    """``a``'s and ``b``'s rates to compare: their final ones where they trained for the same
    task steps, else each at the smaller of the two budgets (``rl.tasks.<task>.method_budgets``
    gives a method more steps than the methods it is compared with; the comparison is fair only
    at a budget both had)."""
    steps_a, steps_b = entries[a]["env_steps"], entries[b]["env_steps"]
    if abs(steps_a - steps_b) <= 1e-6 * max(steps_a, steps_b):
        return method_rate(entries[a], a), method_rate(entries[b], b)
    common = min(steps_a, steps_b)
    return (method_rate(entries[a], a) if steps_a == common else rate_at(entries[a], a, common),
            method_rate(entries[b], b) if steps_b == common else rate_at(entries[b], b, common))


def _above_all(claim: str, task: str, entries: dict, others: list, test: str) -> Verdict:
    """``reskill`` above each of ``others`` (a method name, or a scripted controller's Rate),
    each method at the budget both had (``at_common_budget``)."""
    mine = method_rate(entries[RESKILL], RESKILL) if RESKILL in entries else None
    pairs = []
    for other in others:
        if isinstance(other, Rate):
            pairs.append((mine, other))
        elif other in entries and method_rate(entries[other], other) is not None:
            pairs.append(at_common_budget(entries, RESKILL, other))
    if mine is None or not pairs:
        return Verdict(claim, task, test, "-", NOT_RUN)
    # a pair without an evaluation at the shared budget cannot be told apart
    verdicts = [above(a, b) if a and b else NOT_DECIDED for a, b in pairs]
    verdict = combined(verdicts)
    # shown: the strongest rival among the pairs that give the verdict
    deciding = [pair for pair, v in zip(pairs, verdicts) if v == verdict and pair[0] and pair[1]]
    if not deciding:
        return Verdict(claim, task, test, f"{mine}; no evaluation at a shared budget", verdict)
    ours, strongest = max(deciding, key=lambda pair: pair[1].value)
    shown = str(strongest) if len(pairs) == 1 else f"strongest: {strongest}"
    return Verdict(claim, task, test, f"{ours}; {shown}", verdict)


def _below_all(claim: str, task: str, methods: dict[str, Rate], names: tuple, level: float
               ) -> Verdict:
    test = f"{', '.join(names)} each below {level:.2f}"
    ran = [methods[n] for n in names if n in methods]
    if not ran:
        return Verdict(claim, task, test, "-", NOT_RUN)
    return Verdict(claim, task, test, "; ".join(map(str, ran)),
                   combined([below(r, level) for r in ran]))


def _converges_faster(task: str, entries: dict) -> Verdict:
    test = "reskill_no_residual's normalised AUC above SPiRL's"
    aucs = {}
    for method in ("reskill_no_residual", "spirl"):
        auc = (entries.get(method) or {}).get("auc")
        if auc:
            aucs[method] = Rate(f"{method} AUC", auc["value"], *auc["ci95"])
    if len(aucs) < 2:
        return Verdict("g", task, test, "-", NOT_RUN)
    steps = "; ".join(f"{m} to 0.5: " + (f"{r['env_steps'] / 1000:.0f}k" if (
        r := entries[m].get("steps_to_0.5")) else "not reached") for m in aucs)
    return Verdict("g", task, test, f"{aucs['reskill_no_residual']}; {aucs['spirl']}; {steps}",
                   above(aucs["reskill_no_residual"], aucs["spirl"]))


def _held_out(task: str, entry: dict) -> list[Verdict]:
    mine = entry["methods"].get(RESKILL, {}).get("variants", {})
    out = []
    for variant, baseline in entry.get("scripted_variants", {}).items():
        test = f"reskill above the scripted controller on {variant}"
        rate = method_rate(mine.get(variant, {}), RESKILL)
        scripted = scripted_rate(baseline)
        if rate is None:
            out.append(Verdict("i", f"{task}: {variant}", test, "-", NOT_RUN))
            continue
        out.append(Verdict("i", f"{task}: {variant}", test, f"{rate}; {scripted}",
                           above(rate, scripted)))
    return out


def _efficiency(task: str, entry: dict) -> list[Verdict]:
    out = []
    for comparison in entry.get("efficiency", []):
        if (comparison["method"], comparison["against"]) != ("reskill_sac", RESKILL):
            continue
        ratio, wall = comparison.get("ratio"), comparison.get("wall_ratio")
        numbers = (f"matched success {comparison['level']:.2f}; reskill's task steps / "
                   "reskill_sac's: " + (f"{ratio:.2f}" if ratio else "-")
                   + "; wall time per task step, reskill_sac / reskill: "
                   + (f"{wall:.2f}" if wall else "-"))
        out.append(Verdict("j", task, "reskill_sac against reskill at matched success",
                           numbers, NOT_DECIDED))
    return out


def _exploration_order(exploration: dict | None) -> Verdict:
    test = ("the strategies' shares in Table 1's order, each interval above the next; not "
            "reproduced where the next is above, or where the largest ratio the two intervals "
            "allow is below the paper's")
    strategies = (exploration or {}).get("strategies", {})
    ranked = sorted((s for s, e in strategies.items() if e.get("paper_share") is not None),
                    key=lambda s: -strategies[s]["paper_share"])
    rates = {}
    for s in ranked:
        entry = strategies[s]
        low, high = entry.get("share_ci") or (entry["share"], entry["share"])
        rates[s] = Rate(s, entry["share"], low, high)
    if len(ranked) < 2:
        return Verdict("h", "", test, "-", NOT_RUN)
    pairs = list(zip(ranked, ranked[1:]))
    paper = {(a, b): strategies[a]["paper_share"] / strategies[b]["paper_share"]
             if strategies[b]["paper_share"] > 0 else float("inf") for a, b in pairs}
    verdicts = [_above_by_paper_ratio(rates[a], rates[b], paper[a, b]) for a, b in pairs]
    shares = ", ".join(f"{s} {rates[s].value:.1%} [{rates[s].low:.1%}, {rates[s].high:.1%}]"
                       for s in ranked) + " (Table 1's order)"
    ratios = "; ".join(
        f"{a} / {b} at most {_largest_ratio(rates[a], rates[b]):.2f}x "
        f"(paper {paper[a, b]:.2f}x)"
        for a, b in pairs if above(rates[a], rates[b]) == NOT_DECIDED)
    return Verdict("h", "", test, shares + (f"; {ratios}" if ratios else ""), combined(verdicts))


def _largest_ratio(a: Rate, b: Rate) -> float:
    """The largest a / b the two intervals allow: a's upper end over b's lower end."""
    return a.high / b.low if b.low > 0 else float("inf")


def _above_by_paper_ratio(a: Rate, b: Rate, paper_ratio: float) -> str:
    """``above``, and where the intervals overlap, *not reproduced* when they rule out the
    paper's ratio: Table 1 claims margins (45.4 % against 9.39 %), and two level shares with
    tight intervals exclude such a margin, which "the intervals overlap" alone would call
    undecided."""
    verdict = above(a, b)
    if verdict == NOT_DECIDED and _largest_ratio(a, b) < paper_ratio:
        return NOT_REPRODUCED
    return verdict


def table_lines(verdicts: list[Verdict]) -> list[str]:
    """The claims table (Markdown), one row per claim and task."""
    return ["| claim | task | our test | numbers (95% intervals) | verdict |",
            "| --- | --- | --- | --- | --- |",
            *(f"| ({v.claim}) | {v.scope or 'all'} | {v.test} | {v.numbers} | {v.verdict} |"
              for v in verdicts)]


def as_records(verdicts: list[Verdict]) -> list[dict]:
    return [asdict(v) for v in verdicts]
