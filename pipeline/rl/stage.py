"""The ``rl@<task>`` stage: check the inputs, run (or resume) the task's sweep, write its files.

Outputs (paths relative to the repo root):

- ``runs/rl/<task>/trials/<method>/seed-<n>/``: one folder per trial (its fingerprint, last
  checkpoint, result and GIF; ``pipeline.rl.sweep.run``), persisted by DVC: an interrupted sweep
  resumes each trial from its checkpoint, finished trials whose parameters did not change are
  not run again (adding a method or a seed runs only the new trials), a trial whose parameters
  or skill model changed is trained again.
- ``results/<task>.json``: every evaluation (method, seed, env_steps, wall_s, the deterministic
  and stochastic success rates and per-episode outcomes; ``pipeline.rl.evaluation.results``).
- ``results/videos/<task>/<method>.gif``: one evaluated episode per method.
- ``models/rl/<task>/<method>/seed-<n>/``: every trial's final policy, weights only
  (``pipeline.rl.evaluation.export``; replayed by ``python -m stages.rollout``).
- ``metrics/rl-<task>.json``: final success per method: mean and spread over seeds, the pooled
  deterministic and stochastic rates with 95% intervals, task steps to 0.5 success.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pipeline.envs
from pipeline.config import Params
from pipeline.data.shards import write_json_atomic
from pipeline.paths import REPO_ROOT
from pipeline.rl.evaluation.results import final_summary
from pipeline.rl.methods import get_method
from pipeline.rl.sweep.storage import StorageError, storage_uri


class RLStageError(ValueError):
    """Bad input to the RL stage, found before Ray starts."""


def skill_model_path(params: Params, task: str) -> Path:
    return REPO_ROOT / "models" / "skills" / params.rl.tasks[task].skills / "skill_model.pt"


def policies_dir(task: str) -> Path:
    """Where ``rl@<task>`` publishes the exported policies, ``<method>/seed-<n>/`` each."""
    return REPO_ROOT / "models" / "rl" / task


def check_inputs(params: Params, task: str) -> Path:
    """The skill model file of ``task``; raises ``RLStageError`` naming the parameter (or the
    environment variable)."""

    try:
        storage_uri()  # RESKILL_RL_STORAGE, where the trials keep their folders
    except StorageError as err:
        raise RLStageError(str(err)) from None
    if task not in params.rl.tasks:
        raise RLStageError(f"rl.tasks has no task {task!r}; known: {', '.join(params.rl.tasks)}")
    env = params.rl.tasks[task].env
    if env not in pipeline.envs.ENV_IDS:
        raise RLStageError(f"rl.tasks.{task}.env = {env!r}: unknown env; known: "
                           f"{', '.join(pipeline.envs.ENV_IDS)}")
    model = skill_model_path(params, task)
    if not model.exists():
        raise RLStageError(f"rl.tasks.{task}.skills = {params.rl.tasks[task].skills!r}: no skill "
                           f"model at {model}; run `dvc repro skills@{params.rl.tasks[task].skills}`")
    check_skill_model(model, params.rl.tasks[task].skills)

    for method in params.rl.methods_of(task):
        for path, command in get_method(method).required_files(params, task):
            if not path.exists():
                raise RLStageError(f"rl.methods has {method!r}, which needs {path}; run "
                                   f"`{command}`")
    return model


def check_skill_model(path: Path, dataset: str) -> None:
    """Read the whole skill model file now: a truncated, corrupt or other-format file stops the
    stage here, naming the file, instead of as a traceback in every Ray worker."""
    from pipeline.skills.model import SkillModel  # torch: not for the report's summarize

    try:
        SkillModel.load(path)
    except Exception as err:  # torch.load and from_file_dict raise many kinds; all mean "unusable"
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise RLStageError(f"{path}: not a usable skill model ({reason}); rebuild it with "
                           f"`dvc repro skills@{dataset}`") from None


def summarize(records: list[dict], methods: list[str], auc_until: float | None = None) -> dict:
    """Final success per method (``pipeline.rl.evaluation.results.final_summary``; the AUC
    over the evaluations up to ``auc_until`` task steps, the task's own budget)."""

    return final_summary(records, methods, auc_until)


def run_rl_stage(params: Params, task: str) -> dict:
    from pipeline.rl.sweep.run import run_sweep  # Ray Tune, once the inputs are checked

    model = check_inputs(params, task)
    run_dir = REPO_ROOT / "runs" / "rl" / task
    # The layout before per-trial folders: one Tune experiment and one fingerprint per task.
    for old_layout in (run_dir / "sweep", run_dir / "fingerprint.json"):
        if old_layout.is_dir():
            shutil.rmtree(old_layout)
        elif old_layout.exists():
            old_layout.unlink()

    records = run_sweep(params, task, model, run_dir, REPO_ROOT / "results" / f"{task}.json",
                        REPO_ROOT / "results" / "videos" / task,
                        policies_dir=policies_dir(task))
    metrics = summarize(records, params.rl.methods_of(task), params.rl.env_steps_of(task))
    write_json_atomic(REPO_ROOT / "metrics" / f"rl-{task}.json", metrics)
    return metrics
