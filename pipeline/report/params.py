"""Parameters of the report (``params.yaml`` section ``report``): the scripted baselines it runs
and the matched-success comparisons it makes (``pipeline.report``)."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from pipeline.rl.methods.base import METHODS
from pipeline.sections import NonNegativeInt, PositiveInt, Problem, Section, UnitFloat


class ReportParams(Section):
    baseline_episodes: PositiveInt = 200
    """Seeded episodes of each task's matching scripted controller (the paper's baseline)."""
    baseline_seed: NonNegativeInt = 0
    baseline_workers: PositiveInt = 2
    """Processes the scripted baselines run in (one env each; 1 = in the report's own)."""
    efficiency_pairs: list[Annotated[tuple[str, str], Field(strict=False)]] = [
        ("reskill_sac", "reskill")]
    """[method, against] pairs the report compares at matched success
    (``pipeline.report.efficiency``): task steps and wall time to the success both reach."""
    efficiency_min_success: UnitFloat = 0.1
    """Below this matched success (the lower of the pair's final rates) no ratio is given:
    a few lucky episodes are no level to compare the steps to."""
    claims_suboptimal_below: UnitFloat = 0.9
    """Claim (b) of the claims table (``pipeline.report.claims``): a scripted controller is
    sub-optimal on a task when its success interval lies below this."""
    claims_fail_below: UnitFloat = 0.1
    """Claim (c): a flat method (SAC, PPO, HAC) fails to learn a task when its final success
    interval lies below this."""

    def cross_checks(self, root: Section) -> list[Problem]:
        problems: list[Problem] = []
        for pair in self.efficiency_pairs:
            for method in pair:
                if method not in METHODS:
                    problems.append(("report.efficiency_pairs", list(pair),
                                     f"unknown method {method!r}; allowed: {', '.join(METHODS)}"))
            if pair[0] == pair[1]:
                problems.append(("report.efficiency_pairs", list(pair),
                                 "compares a method with itself; name two methods"))
        return problems
