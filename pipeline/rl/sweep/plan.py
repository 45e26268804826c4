"""What a sweep will cost before it runs: trials, task steps, core-hours and wall time.

``python -m stages.rl --plan [--nodes N] [--cores K]`` reads the effective params and prints, per
task and method, the trials (seeds), the task steps, the CPUs each trial asks Tune for and the
core-hours, then the wall time of the RL stages on N nodes of K cores.

The cost model, per trial of method m on a task:

- training: the trial's task steps (``rl.env_steps_of``) x ``RESKILL_SECONDS_PER_TASK_STEP``
  x the task's physics cost (``physics_factor``: its MuJoCo substeps against SlipperyPush's)
  x m's ``relative_cost``. With
  ``rl.num_env_runners`` = r > 0 the sampling share (``SAMPLING_SHARE``) is spread over the r
  env runners and the learner's share stays on the trial's own CPU;
- start-up: ``TRIAL_START_SECONDS`` for the trial's process, its env and its modules;
- evaluation: every checkpoint is evaluated (``rl.evaluates_at``: every ``rl.checkpoint_every``
  iterations, sparser past the task's budget where a method's own budget says so), each
  ``rl.evaluation.episodes`` episodes of the task's ``max_episode_steps`` at
  ``EVAL_SECONDS_PER_TASK_STEP``, twice where they are also sampled (``rl.evaluation.stochastic``:
  the final one, or every one), plus the task's ``evaluate_on`` variants at the final one.

The constants are measured on one core of the 2-core development machine (``docs/results.md``,
"Throughput and cost"); another machine's cores scale every figure alike. The figures are a
lower bound: Tune's and MLflow's bookkeeping, checkpoint writes, the final evaluation's video and
skill-drift rollouts are not in them.

Wall time: Tune gives every trial 1 + r CPUs, so a node of K cores holds K // (1 + r) trials at a
time; the sweep starts the costliest first (``pipeline.rl.sweep.run.schedule``) and each next trial
takes the first slot that frees. ``dvc repro`` runs the ``rl@<task>`` stages one after another, so
the tasks' wall times add up.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import pipeline.envs
from pipeline.config import Params
from pipeline.rl.methods import get_method

RESKILL_SECONDS_PER_TASK_STEP = 1 / 1350
"""``reskill`` at the default settings, sample + learn, one core: ``benchmarks/rl_throughput.py``'s
``ReSkill hierarchy`` run (1278-1428 task steps/s)."""
SAMPLING_SHARE = 0.75
"""The share of a ``reskill`` task step spent sampling (the rest: the learner), from
``benchmarks/profile_trial.py`` (learner 24 %, the rest of training 1.5 %)."""
TRIAL_START_SECONDS = 6.0
"""A trial's process start-up, what ``rl.reuse_trial_processes`` saves
(docs/decisions.md#trial-processes)."""
EVAL_SECONDS_PER_TASK_STEP = 5.2 / (100 * 100)
"""An evaluation step of ``reskill``, batched (``rl.evaluation.batch_envs``): 100 SlipperyPush
episodes of 100 steps in 5.2 s (``benchmarks/profile_trial.py``)."""


MEASURED_SUBSTEPS = 20
"""SlipperyPush's MuJoCo substeps per task step, where the constants above were measured."""
TRAINING_PHYSICS_SHARE = 0.40
"""The share of a ``reskill`` training step in ``mj_step`` (``benchmarks/profile_trial.py``:
39.8 %). PyramidStack's 50 substeps then cost 1.6x a task step of the 20-substep tasks; measured
in the default run: 1.55x (``rl@pyramid_stack`` against ``rl@table_cleanup``, the same trials)."""
EVALUATION_PHYSICS_SHARE = 3.5 / 5.2
"""The physics' share of an evaluation (``benchmarks/profile_trial.py``: 3.5 of 5.2 s)."""


@dataclass(frozen=True)
class PlannedMethod:
    """The trials of one method on one task."""

    task: str
    method: str
    seeds: int
    task_steps: int  # per trial
    cpus: int  # per trial, as Tune reserves them
    trial_seconds: float

    @property
    def core_hours(self) -> float:
        return self.seeds * self.trial_seconds * self.cpus / 3600


def plan(params: Params, tasks: list[str] | None = None) -> list[PlannedMethod]:
    """Every task's (``tasks``, default all of ``rl.tasks``) methods, with their trials' cost."""
    rl = params.rl
    runners = rl.num_env_runners
    planned = []
    for task in tasks or list(rl.tasks):
        env = pipeline.envs.task_params(rl.tasks[task].env, params.envs)
        physics = physics_factor(env.n_substeps, TRAINING_PHYSICS_SHARE)
        for method in rl.methods_of(task):
            steps = rl.env_steps_of(task, method)
            per_step = RESKILL_SECONDS_PER_TASK_STEP * get_method(method).relative_cost * physics
            if runners:
                per_step *= (1 - SAMPLING_SHARE) + SAMPLING_SHARE / runners
            planned.append(PlannedMethod(
                task=task, method=method, seeds=len(rl.seeds_of(method)), task_steps=steps,
                cpus=1 + runners,
                trial_seconds=TRIAL_START_SECONDS + steps * per_step
                + evaluation_seconds(params, task, method, steps, env.max_episode_steps)
                * physics_factor(env.n_substeps, EVALUATION_PHYSICS_SHARE)))
    return planned


def physics_factor(substeps: int, share: float) -> float:
    """A task step's cost at ``substeps`` MuJoCo substeps against the constants' task's, of
    which ``share`` is the physics (it scales with the substeps, the rest does not)."""
    return (1 - share) + share * substeps / MEASURED_SUBSTEPS


def evaluation_seconds(params: Params, task: str, method: str, task_steps: int,
                       episode_steps: int) -> float:
    """The evaluations of one trial of ``method`` on ``task`` (module docstring)."""
    rl, evaluation = params.rl, params.rl.evaluation
    iterations = math.ceil(task_steps / rl.task_steps_per_iteration)
    count = 1 + sum(rl.evaluates_at(task, method, i, i * rl.task_steps_per_iteration)
                    for i in range(1, iterations))
    passes = count + (count if evaluation.stochastic == "every" else 1)
    variants = len(rl.tasks[task].evaluate_on)
    passes += variants * (2 if evaluation.variants_stochastic else 1)
    return passes * evaluation.episodes * episode_steps * EVAL_SECONDS_PER_TASK_STEP


def wall_seconds(planned: list[PlannedMethod], nodes: int, cores: int) -> dict[str, float]:
    """Each task's wall time on ``nodes`` nodes of ``cores`` cores (module docstring)."""
    walls: dict[str, float] = {}
    for task in dict.fromkeys(p.task for p in planned):
        rows = [p for p in planned if p.task == task]
        per_node = cores // max(p.cpus for p in rows)
        if per_node < 1:
            raise ValueError(f"--cores {cores}: a trial asks for {max(p.cpus for p in rows)} CPUs "
                             f"(1 + rl.num_env_runners); give each node at least that many")
        slots = [0.0] * (nodes * per_node)
        trials = sorted((p.trial_seconds for p in rows for _ in range(p.seeds)), reverse=True)
        for seconds in trials:
            heapq.heapreplace(slots, slots[0] + seconds)
        walls[task] = max(slots)
    return walls


def format_plan(planned: list[PlannedMethod], nodes: int, cores: int) -> str:
    """The plan as a table, with each task's and the whole sweep's wall time."""
    walls = wall_seconds(planned, nodes, cores)
    lines = [f"{'task':<15} {'method':<20} {'seeds':>5} {'task steps':>12} {'CPUs':>4} "
             f"{'h/trial':>8} {'core-h':>9}"]
    for p in planned:
        lines.append(f"{p.task:<15} {p.method:<20} {p.seeds:>5} {p.task_steps * p.seeds:>12,} "
                     f"{p.cpus:>4} {p.trial_seconds / 3600:>8.2f} {p.core_hours:>9.1f}")
    steps = sum(p.task_steps * p.seeds for p in planned)
    lines.append(f"{'all':<15} {'':<20} {sum(p.seeds for p in planned):>5} {steps:>12,} "
                 f"{'':>4} {'':>8} {sum(p.core_hours for p in planned):>9.1f}")
    lines.append(f"wall time on {nodes} node(s) x {cores} cores: "
                 + ", ".join(f"{task} {seconds / 3600:.1f} h" for task, seconds in walls.items())
                 + f"; in all {sum(walls.values()) / 3600:.1f} h")
    return "\n".join(lines)
