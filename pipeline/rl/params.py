"""The shared settings of every RL trial (``params.yaml`` section ``rl``, less the methods' own
sections): the tasks, the grid of methods x seeds, the budget, the inputs every method sees and
the evaluation. Each method's own section (``rl.ppo``, ``rl.high``, ``rl.reskill_sac``, ...) is
defined in its module under ``pipeline.rl.methods`` and added to this class by
``pipeline.config`` (``Method.sections``); ``pipeline.rl.algorithms.ppo_params.PPOLevelParams``
is the section of one PPO level, which several methods use.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, ValidationError

import pipeline.envs
from pipeline.sections import (
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    Problem,
    Section,
)


class MethodBudget(Section):
    """One method's own budget on one task (``rl.tasks.<task>.method_budgets.<method>``)."""

    env_steps_factor: PositiveFloat
    """The method's trials of the task train for ``rl.env_steps`` x this task steps, instead of
    the task's ``env_steps_factor``."""
    checkpoint_every: PositiveInt | None = None
    """Training iterations between checkpoints (each evaluated) past the task's own budget
    (null: ``rl.checkpoint_every``). Up to that budget the trial keeps ``rl.checkpoint_every``,
    so it is also evaluated where the task's other methods stop: the claims compare there."""


class RLTaskParams(Section):
    env: str
    """Gymnasium id of the downstream task."""
    skills: str
    """Data set whose skill model the agent uses (models/skills/<skills>/)."""
    methods: list[str] | None = None
    """Registered methods this task's sweep may train: it trains those of ``rl.methods`` that are
    listed here (null: all of ``rl.methods``)."""
    evaluate_on: dict[str, dict[str, Any]] = {}
    """Named extra evaluations of each trial's final policy, each a change to this task's own
    ``envs`` section for that evaluation only, e.g. ``{held_out: {object_set: held_out}}`` on
    ComplexHook: success on objects the agent never trained on, beside the usual evaluation
    in the training env. Same episodes and modes as the final evaluation."""
    env_steps_factor: PositiveFloat = 1.0
    """This task's trials train for ``rl.env_steps`` x this task steps (a factor rather than a
    count, so that every scale's budget applies to it in proportion)."""
    method_budgets: dict[str, MethodBudget] = {}
    """Methods of this task that train for longer (or shorter) than ``env_steps_factor``: the
    claims a budget decides need it only for the methods they compare there (e.g. the two
    ReSkill rungs on SlipperyPush), and the rest keep the task's budget."""


class RLEvaluationParams(Section):
    episodes: PositiveInt = 100
    """Seeded episodes per evaluation, each run with the policies' means and sampled."""
    seed: NonNegativeInt = 1_000_000
    """Evaluation episodes use seeds seed .. seed + episodes - 1 (apart from training seeds)."""
    video: Literal["lowest_seed", "every_seed", "none"] = "lowest_seed"
    """Render the first episode of a trial's final evaluation to a GIF: for each method's lowest
    seed only (the GIF ``results/videos/<task>/<method>.gif`` publishes; rendering is in
    software without a GPU, ~7 s per 50-step episode), for every trial, or for none."""
    stochastic: Literal["final", "every"] = "final"
    """When the episodes are also run with sampled actions: at the trial's final evaluation
    only (the report's stochastic rate), or at every one (a stochastic curve, at ~1.5x the
    evaluation time). Evaluation is about a third of a ReSkill trial's wall time at the default
    scale (each evaluation's own time is recorded as ``eval_s``)."""
    variants_stochastic: bool = False
    """Whether the ``rl.tasks.<task>.evaluate_on`` variants (ComplexHook's held-out objects) also
    run their episodes with sampled actions. Off by default: the held-out objects' stochastic
    rate cost ~2 min of the default ``make run`` and the report's generalisation table leads
    with the deterministic one; the training env's final evaluation always has both."""
    drift_states: NonNegativeInt = 20
    """Start states from which each evaluation of a method with a residual measures how far
    the residual moves the first skill's end positions (``pipeline.rl.evaluation.drift``); 0 = not
    measured."""
    batch_envs: PositiveInt = 10
    """Episodes an evaluation steps side by side, in as many envs: each level acts for all of
    them in one forward pass (``pipeline.rl.evaluation.evaluate.run_batched``); 1 = one at a time. A
    batch's actions match one-at-a-time ones to float rounding (~1e-7)."""


class RLParams(Section):
    tasks: dict[str, RLTaskParams] = {
        "block_collect": RLTaskParams(
            env="ReSkill/BlockCollect-v0", skills="block",
            methods=["reskill", "reskill_no_residual"],
            method_budgets={"reskill_no_residual": MethodBudget(env_steps_factor=3,
                                                                checkpoint_every=15)}),
        "slippery_push": RLTaskParams(
            env="ReSkill/SlipperyPush-v0", skills="block",
            method_budgets={m: MethodBudget(env_steps_factor=8.333333, checkpoint_every=50)
                            for m in ("reskill", "reskill_no_residual")}),
        "table_cleanup": RLTaskParams(
            env="ReSkill/TableCleanup-v0", skills="block",
            methods=["reskill", "reskill_no_prior", "reskill_no_residual", "reskill_sac", "spirl",
                     "parrot", "bc_finetune"],
            method_budgets={"reskill": MethodBudget(env_steps_factor=11.666667,
                                                    checkpoint_every=50)}),
        "pyramid_stack": RLTaskParams(env="ReSkill/PyramidStack-v0", skills="block",
                                      methods=["reskill", "reskill_no_prior"]),
        "complex_hook": RLTaskParams(
            env="ReSkill/ComplexHook-v0", skills="hook",
            evaluate_on={"held_out": {"object_set": "held_out"}},
            method_budgets={m: MethodBudget(env_steps_factor=5, checkpoint_every=50)
                            for m in ("reskill", "parrot")}),
    }
    """The RL tasks; ``rl@<name>`` in dvc.yaml runs one sweep per task. ``block_collect`` is the
    sanity check: the skills' own collection env, where the agent must match the controllers.
    The budgets and methods per task: docs/decisions.md#method-budgets."""
    methods: list[str] = Field(
        default=["reskill", "reskill_no_prior", "reskill_no_residual", "reskill_sac", "spirl",
                 "parrot", "hac", "ppo", "sac", "bc_finetune"],
        min_length=1,
    )
    """Names of registered methods (``pipeline.rl.methods``: ``reskill``, ``reskill_no_prior``,
    ``reskill_no_residual``, ``ppo``, and any ``register``-ed); each (method, seed) is a trial."""
    seeds: list[NonNegativeInt] = Field(default=[0, 1, 2], min_length=1)
    method_seeds: dict[str, list[NonNegativeInt]] = {
        "ppo": [0], "sac": [0], "bc_finetune": [0], "reskill_no_prior": [0], "reskill_sac": [0],
        "spirl": [0], "parrot": [0], "hac": [0]}
    """Seeds of a method instead of ``seeds`` (e.g. ``{sac: [0]}`` for a baseline too slow for
    every seed at this scale); the report gives each method's number of seeds."""
    env_steps: PositiveInt = 60_000
    """Task env steps per trial (the reference: ~24M)."""
    task_steps_per_iteration: PositiveInt = 2_000
    """Task env steps sampled per PPO iteration, whatever the method (RLlib counts a high-level
    decision as an env step too; ``pipeline.rl.algorithms`` converts)."""
    num_env_runners: NonNegativeInt = 0
    """0 = sample in the trial's own process (fastest on 2 cores, STACK.md)."""
    num_envs_per_env_runner: PositiveInt = 8
    """Envs each env runner steps together, one batched forward pass for all of them: RLlib's
    per-step overhead is shared: 4 gave 1.3-1.6x the task steps/s of one env
    (``benchmarks/rl_throughput.py``), 8 another 1.15x for ``reskill`` and ``ppo`` trials
    (docs/decisions.md#num-envs-per-env-runner)."""
    reuse_trial_processes: bool = False
    """Run a sweep's trials one after another in the same worker processes (Tune's
    ``reuse_actors``) instead of a new process per trial: ~6 s of start-up saved per trial, the
    same results, but a trial process keeps the memory its iterations grew, so long trials in
    reused processes ran out of memory (docs/decisions.md#trial-processes). On for the smoke
    scale's two-iteration trials."""
    torch_threads: PositiveInt | None = 1
    """torch intra-op threads in each trial's process (null: torch's default, all cores). Two
    trials run side by side on 2 cores; with torch's default each would start 2 threads that
    fight for them (as measured for the skill model, ``benchmarks/skills_throughput.py``), and
    the same seed did not always give the same curve across runs."""
    normalize_observations: bool = True
    """Both levels (policies and critics) see the task state as (s - mean) / std with the skill
    model's statistics of the collection data: Fetch scales velocities by dt (~1e-3), so raw
    inputs hide exactly what a policy needs to stop a sliding block. Reference code: raw."""
    time_aware: bool = True
    """Append the share of the episode left, 1 - t / T, to both levels' inputs (every method's).
    Episodes end only at the time limit, and success is judged at its last step; without the
    time a policy cannot tell a state with 5 steps left from one with 50, nor a critic value it
    (Pardo et al. 2018). Paper and reference: no (``params/paper.yaml``); measured on BlockCollect's
    no-residual rung, 0.77 -> 0.83 (docs/decisions.md#time-aware)."""
    time_limit: Literal["bootstrap", "terminal"] = "bootstrap"
    """What the episode's time limit is to every method's learner. ``bootstrap`` (paper,
    reference code: SpinningUp bootstraps at a timeout): a truncation, valued with V(s_T) as if
    the episode went on. ``terminal``: the end of the task (no value after it), which Pardo et
    al. 2018 prescribe when the time left is an input; needs ``time_aware: true``. With SAC's
    high level the bootstrapped limit values a state at the goal as ~1/(1 - gamma) more
    decisions of reward (docs/decisions.md#time-limit)."""
    high_action_limit: PositiveFloat = 3.0
    """High-level actions are clipped to [-limit, limit] (in the flow's N(0, I) base space)."""
    high_mean_space: Literal["base", "latent"] = "base"
    """Where the high level's policy mean is computed (``reskill``, ``reskill_no_residual``).
    ``base`` (paper, reference code): a Gaussian over g whose mean network outputs g.
    ``latent``: the mean network outputs a skill z and the frozen prior maps it to the mean
    f(z, s) in g; the noise (exploration) stays in g (``pipeline.rl.modules.ppo``)."""
    checkpoint_every: PositiveInt = 15
    """Training iterations between checkpoints (each one is evaluated)."""
    evaluation: RLEvaluationParams = RLEvaluationParams()

    def env_steps_of(self, task: str, method: str | None = None) -> int:
        """Task env steps per trial of ``task``: ``env_steps`` x its ``env_steps_factor``, or x
        ``method``'s own factor where ``method_budgets`` gives it one."""
        spec = self.tasks[task]
        budget = spec.method_budgets.get(method) if method is not None else None
        factor = budget.env_steps_factor if budget is not None else spec.env_steps_factor
        return max(1, round(self.env_steps * factor))

    def evaluates_at(self, task: str, method: str, iteration: int, task_steps: float) -> bool:
        """Whether a trial of ``method`` on ``task`` checkpoints and evaluates after training
        ``iteration`` (its ``task_steps`` so far), its last one aside (always evaluated): every
        ``checkpoint_every`` iterations up to the task's own budget, then every
        ``method_budgets.<method>.checkpoint_every``."""
        budget = self.tasks[task].method_budgets.get(method)
        every = self.checkpoint_every
        if (budget is not None and budget.checkpoint_every is not None
                and task_steps > self.env_steps_of(task)):
            every = budget.checkpoint_every
        return iteration % every == 0

    def methods_of(self, task: str) -> list[str]:
        """The methods ``task``'s sweep trains, in ``methods``' order: those also in
        ``tasks[task].methods`` (all where that is null)."""
        chosen = self.tasks[task].methods
        return [m for m in self.methods if chosen is None or m in chosen]

    def seeds_of(self, method: str) -> list[int]:
        """The seeds ``method`` runs with: ``method_seeds[method]``, else ``seeds``."""
        return list(self.method_seeds.get(method, self.seeds))

    def cross_checks(self, root: Section) -> list[Problem]:
        from pipeline.rl.methods.base import (
            METHODS,  # its package imports the methods: they import this
        )

        datasets = set(root.collect.datasets)
        allowed = f"allowed: {', '.join(METHODS)}"
        problems: list[Problem] = []
        for task, spec in self.tasks.items():
            for variant, changes in spec.evaluate_on.items():
                try:
                    pipeline.envs.with_task_params(root.envs, spec.env, changes)
                except ValidationError as err:  # named as the key inside evaluate_on
                    for error in err.errors():
                        inside = ".".join(str(part) for part in error["loc"][1:])
                        problems.append((f"rl.tasks.{task}.evaluate_on.{variant}.{inside}",
                                         error.get("input"), f"{error['msg']} (as an env "
                                         f"param of {spec.env})"))
                except ValueError as err:
                    problems.append((f"rl.tasks.{task}.evaluate_on.{variant}", changes, str(err)))
            if spec.skills not in datasets:
                problems.append((f"rl.tasks.{task}.skills", spec.skills,
                                 f"unknown data set; allowed: {', '.join(sorted(datasets))}"))
        for method in self.methods:
            if method not in METHODS:
                problems.append(("rl.methods", method, f"unknown method; {allowed}"))
        for task, spec in self.tasks.items():
            for method in spec.methods or []:
                if method not in METHODS:
                    problems.append((f"rl.tasks.{task}.methods", method, f"unknown method; {allowed}"))
        for task, spec in self.tasks.items():
            # a budget of a method the grid leaves out is kept for when it is back in
            for method, budget in spec.method_budgets.items():
                if method not in METHODS:
                    problems.append((f"rl.tasks.{task}.method_budgets.{method}",
                                     budget.model_dump(), f"unknown method; {allowed}"))
        for method, seeds in self.method_seeds.items():
            if method not in self.methods:
                problems.append((f"rl.method_seeds.{method}", seeds,
                                 f"not in rl.methods ({', '.join(self.methods)})"))
            elif not seeds:
                problems.append((f"rl.method_seeds.{method}", seeds, "needs at least one seed"))
        if self.time_limit == "terminal" and not self.time_aware:
            problems.append(("rl.time_limit", self.time_limit,
                             "terminal needs rl.time_aware: true (with the time left in the "
                             "inputs the time limit is part of the task; without it no state "
                             "tells that the episode ends: use bootstrap)"))
        # each method in use checks what it reads of the other sections
        in_use = [*self.methods, *(m for spec in self.tasks.values() for m in spec.methods or [])]
        for name in dict.fromkeys(in_use):
            if name in METHODS:
                problems.extend(METHODS[name].check_params(root))
        return problems
