"""The ``rl@<task>`` stage: check the inputs, run (or resume) the task's sweep, write its files.

Outputs (paths relative to the repo root):

- ``runs/rl/<task>/``: the Tune sweep (trial dirs, checkpoints) and ``fingerprint.json``;
  persisted by DVC so that an interrupted sweep resumes from its checkpoints. When the
  parameters or the skill model change, the old sweep no longer matches its fingerprint and is
  removed before a new one starts.
- ``results/<task>.json``: every evaluation (method, seed, env_steps, wall_s, the deterministic
  and stochastic success rates and per-episode outcomes; ``pipeline.rl.results``).
- ``results/videos/<task>/<method>.gif``: one evaluated episode per method.
- ``metrics/rl-<task>.json``: final success per method: mean and spread over seeds, the pooled
  deterministic and stochastic rates with 95% intervals, task steps to 0.5 success.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

from pipeline.config import REPO_ROOT, Params
from pipeline.data.shards import write_json_atomic


class RLStageError(ValueError):
    """Bad input to the RL stage, found before Ray starts."""


def skill_model_path(params: Params, task: str) -> Path:
    return REPO_ROOT / "models" / "skills" / params.rl.tasks[task].skills / "skill_model.pt"


def check_inputs(params: Params, task: str) -> Path:
    """The skill model file of ``task``; raises ``RLStageError`` naming the parameter."""
    import pipeline.envs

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
    return model


def _fingerprint(params: Params, task: str, model: Path) -> str:
    content = {
        "seed": params.run.seed,
        "rl": params.rl.model_dump(mode="json"),
        "env": params.envs.model_dump(mode="json"),
        "task": task,
        "skill_model_sha256": hashlib.sha256(model.read_bytes()).hexdigest(),
    }
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()


def summarize(records: list[dict], methods: list[str]) -> dict:
    """Final success per method (``pipeline.rl.results.final_summary``)."""
    from pipeline.rl.results import final_summary

    return final_summary(records, methods)


def run_rl_stage(params: Params, task: str) -> dict:
    from pipeline.rl.sweep import run_sweep

    model = check_inputs(params, task)
    run_dir = REPO_ROOT / "runs" / "rl" / task
    fingerprint = _fingerprint(params, task, model)
    stamp = run_dir / "fingerprint.json"
    if run_dir.exists() and (not stamp.exists() or json.loads(stamp.read_text()) != fingerprint):
        print(f"rl@{task}: parameters or skill model changed; starting the sweep over")
        shutil.rmtree(run_dir)
    write_json_atomic(stamp, fingerprint)

    records = run_sweep(params, task, model, run_dir, REPO_ROOT / "results" / f"{task}.json",
                        REPO_ROOT / "results" / "videos" / task)
    metrics = summarize(records, list(params.rl.methods))
    write_json_atomic(REPO_ROOT / "metrics" / f"rl-{task}.json", metrics)
    return metrics
