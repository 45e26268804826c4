"""Parameters of the exploration stage (``params.yaml`` section ``exploration``): the paper's
Table 1 and Figure 6 from the agents' own untrained policies (``pipeline.exploration``)."""

from __future__ import annotations

from pydantic import Field

from pipeline.rl.methods.base import METHODS
from pipeline.sections import NonNegativeInt, PositiveInt, Problem, Section


class ExplorationParams(Section):
    """The paper's exploration evidence from the agents' own untrained policies (dvc stage
    ``exploration``, ``pipeline.exploration.tables``): Table 1 and Figure 6."""

    strategies: dict[str, str] = {"skill_prior": "reskill", "skill_space": "reskill_no_prior",
                                  "behaviour_prior": "parrot", "gaussian": "sac"}
    """Table 1's four strategies, each the method whose untrained policy explores as it does in
    training: the skill prior is ``reskill``'s high level through the flow (its residual's gate
    starts shut), skill space a high level over z (``reskill_no_prior``), the behaviour prior
    PaRRot's flow over actions (``parrot``), Gaussian a flat policy (``sac``)."""
    tasks: list[str] = Field(default=["slippery_push", "table_cleanup", "pyramid_stack",
                                      "complex_hook"], min_length=1)
    """``rl.tasks`` names the steps are spread over (evenly); the paper's Table 1: its four."""
    steps: PositiveInt = 20_000
    """Task steps per strategy and seed, over all ``tasks`` (the paper: the first 20k steps of
    one training run)."""
    seeds: list[NonNegativeInt] = Field(default=[0, 1, 2, 3, 4], min_length=1)
    """Untrained draws of every strategy's networks, each exploring ``steps`` task steps of its
    own: seed s builds the networks from s and, on a task given n of the steps, runs the
    episodes seeded s x n, s x n + 1, ... (the same start states for every strategy, none shared
    between seeds; ``pipeline.exploration.tables.episode_seed``).
    The interval resamples the seeds, then the episodes within each (one seed: the episodes
    alone, and nothing says how another draw of the networks would explore)."""
    figure_task: str = "slippery_push"
    """The task whose start states Figure 6 (``reports/exploration.png``) draws."""
    figure_episodes: PositiveInt = 4
    """Start states (the first episodes of every strategy on ``figure_task``) in Figure 6."""
    workers: PositiveInt = 2
    """Processes the (strategy, task) jobs run in (1 = in the stage's own process)."""

    def cross_checks(self, root: Section) -> list[Problem]:
        problems: list[Problem] = []
        for strategy, method in self.strategies.items():
            if method not in METHODS:
                problems.append((f"exploration.strategies.{strategy}", method,
                                 f"unknown method; allowed: {', '.join(METHODS)}"))
        for task in self.tasks:
            if task not in root.rl.tasks:
                problems.append(("exploration.tasks", task,
                                 f"unknown task; allowed: {', '.join(root.rl.tasks)}"))
        if len(set(self.seeds)) < len(self.seeds):
            problems.append(("exploration.seeds", self.seeds, "a seed is listed twice"))
        if self.figure_task not in self.tasks:
            problems.append(("exploration.figure_task", self.figure_task,
                             f"not in exploration.tasks ({', '.join(self.tasks)})"))
        return problems
