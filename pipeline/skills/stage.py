"""The skills stage of one data set: train, save, draw, measure exploration, track in MLflow.

``run_skills_stage`` is what ``python -m stages.skills --dataset NAME`` calls. It writes

- ``<out>/skill_model.pt``   the self-describing model file (``pipeline.skills.model``)
- ``<out>/skill_space.png``  the skill-space figure (``pipeline.skills.figures``)
- ``<metrics>``              final metrics JSON (default ``<out>/metrics.json``)
- ``<history>``              per-epoch metrics CSV (default ``<out>/history.csv``)

and one MLflow run in the experiment ``skills-<dataset>``: every parameter (``skills.*``,
``run.seed``, ``scale``), per-epoch train/validation metrics (step = epoch), the final metrics,
the files above as artifacts, and tags ``dataset``, ``dataset_checksum`` (sha256 of the data
set's ``manifest.json``), ``dataset_fingerprint``, ``git_commit`` (also as MLflow's own
``mlflow.source.git.commit``) and ``git_dirty``. Metric and parameter names are the same in
every run, so runs of different settings line up as columns in the MLflow UI.

Training checkpoints after every epoch to ``<checkpoint>`` (default
``runs/skills/<dataset>/checkpoint.pt``, outside the DVC outputs, which DVC clears before it
reruns the stage): a stage killed mid-training resumes after its last finished epoch, in the same
MLflow run, when it is run again with the same parameters and data. The checkpoint is removed
once the model file is written.
"""

from __future__ import annotations

import csv
import hashlib
import json
import subprocess
import time
from pathlib import Path
from typing import Any

import torch

from pipeline.config import Params
from pipeline.data.shards import MANIFEST, read_manifest, sha256_file, write_json_atomic
from pipeline.paths import REPO_ROOT
from pipeline.runtime import init_mlflow
from pipeline.skills import windows as W
from pipeline.skills.exploration import measure_all
from pipeline.skills.figures import plot_skill_space, skill_space_points
from pipeline.skills.model import MODEL_FILE
from pipeline.skills.train import read_checkpoint, stage_seeds, train_skill_model

FIGURE_FILE = "skill_space.png"


def flatten(prefix: str, obj: Any) -> dict[str, str]:
    """Nested params as flat ``a.b.c`` -> string (MLflow parameters)."""
    if isinstance(obj, dict):
        out: dict[str, str] = {}
        for k, v in obj.items():
            out.update(flatten(f"{prefix}.{k}" if prefix else str(k), v))
        return out
    return {prefix: json.dumps(obj) if isinstance(obj, (list, tuple)) else str(obj)}


def describe_dataset(directory: Path, name: str) -> dict[str, Any]:
    """The ``dataset`` block of the model file: name, manifest checksum and totals."""
    manifest = read_manifest(directory)
    info = {
        "name": name,
        "path": str(directory),
        "manifest_sha256": sha256_file(Path(directory) / MANIFEST),
        "fingerprint": str(manifest.get("fingerprint", "")),
    }
    for k, v in (manifest.get("totals") or {}).items():
        if isinstance(v, (int, float, str, bool)):
            info[f"totals_{k}"] = v
    return info


def git_state() -> dict[str, str]:
    def git(*args: str) -> str:
        try:
            return subprocess.run(["git", *args], cwd=REPO_ROOT, capture_output=True, text=True,
                                  timeout=10, check=True).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    commit = git("rev-parse", "HEAD") or "unknown"
    dirty = git("status", "--porcelain", "--untracked-files=no")
    return {"git_commit": commit, "git_dirty": str(bool(dirty)).lower()}


def run_skills_stage(
    params: Params,
    dataset: str,
    data_dir: str | Path | None = None,
    out_dir: str | Path | None = None,
    metrics_path: str | Path | None = None,
    history_path: str | Path | None = None,
    track: bool = True,
    progress: bool = True,
    checkpoint_path: str | Path | None = None,
) -> dict[str, Any]:
    p = params.skills
    data_dir = Path(data_dir or REPO_ROOT / "data" / "trajectories" / dataset)
    out_dir = Path(out_dir or REPO_ROOT / "models" / "skills" / dataset)
    metrics_path = Path(metrics_path or out_dir / "metrics.json")
    history_path = Path(history_path or out_dir / "history.csv")
    checkpoint_path = Path(checkpoint_path or REPO_ROOT / "runs" / "skills" / dataset
                           / "checkpoint.pt")
    if p.torch_threads is not None:
        torch.set_num_threads(p.torch_threads)
    seeds = stage_seeds(params.run.seed, dataset)

    data_info = describe_dataset(data_dir, dataset)  # fails early if the data set is unfinished
    trajs = W.load_trajectories(data_dir, action_target=p.action_target[dataset])
    data_info.update(trajectories=len(trajs), rows=int(trajs.obs.shape[0]))
    flat_params = {"scale": params.scale, "run.seed": str(params.run.seed), "dataset": dataset,
                   **flatten("skills", p.model_dump(mode="json"))}
    params_hash = hashlib.sha256(json.dumps(flat_params, sort_keys=True).encode()).hexdigest()
    tags = {"dataset": dataset, "dataset_checksum": data_info["manifest_sha256"],
            "dataset_fingerprint": data_info["fingerprint"], "stage": f"skills@{dataset}",
            "scale": params.scale, "params_hash": params_hash[:12], **git_state()}
    tags["mlflow.source.git.commit"] = tags["git_commit"]
    fingerprint = f"{params_hash}-{data_info['manifest_sha256']}"
    resumable = read_checkpoint(checkpoint_path, fingerprint)

    mlflow = None
    if track:
        import mlflow

        experiment_id = init_mlflow(f"skills-{dataset}")
        run_id = _resumable_run(resumable, experiment_id)
        if run_id is not None:  # an interrupted stage: go on in its run, epochs already logged
            mlflow.start_run(run_id=run_id)
        else:
            mlflow.start_run(run_name=f"{params.scale}-seed{params.run.seed}-{params_hash[:8]}",
                             tags=tags)
            mlflow.log_params({**flat_params, "data.trajectories": len(trajs),
                               "data.rows": int(trajs.obs.shape[0])})
    try:
        # a kill can land between an epoch's checkpoint and its metrics, or after the metrics of
        # an epoch that the checkpoint does not hold yet: log each epoch once, whichever it was
        logged = _last_logged_epoch() if mlflow is not None and resumable is not None else 0

        def on_epoch(row: dict[str, float]) -> None:
            if mlflow is not None and int(row["epoch"]) > logged:
                mlflow.log_metrics({k: float(v) for k, v in row.items() if k != "epoch"},
                                   step=int(row["epoch"]))

        for row in (resumable or {}).get("history", []):
            on_epoch(row)  # epochs the checkpoint holds but the run may not

        t0 = time.perf_counter()
        extra = {"mlflow_run_id": mlflow.active_run().info.run_id} if mlflow is not None else {}
        result = train_skill_model(trajs, p, seeds, on_epoch=on_epoch, progress=progress,
                                   checkpoint=checkpoint_path, fingerprint=fingerprint,
                                   checkpoint_extra=extra, resume=resumable)
        model = result.model
        model.dataset = data_info
        model.training_info = {"params": flat_params, "seeds": seeds, **tags,
                               "summary": result.summary}
        out_dir.mkdir(parents=True, exist_ok=True)
        model_path = model.save(out_dir / MODEL_FILE)

        # the skill-space figure from held-out windows
        obs, act = W.gather(result.val, result.val_starts, p.horizon)
        groups = skill_space_points(model, obs, act, p.figure.points, p.figure.states,
                                    seeds["figure"])
        figure_path = plot_skill_space(groups, out_dir / FIGURE_FILE, p.figure.method,
                                       seeds["figure"],
                                       title=f"Skill space, {dataset} data ({p.figure.method})")

        # the exploration measure (Table 1) from downstream reset states
        explore = measure_all(model, p, dataset, seeds["exploration"], params.envs)
        metrics: dict[str, Any] = {
            "val_recon_mse": result.summary["val_recon_mse"],
            "val_mean_action_mse": result.summary["val_mean_action_mse"],
            "val_prior_nll": result.summary["val_prior_nll"],
            "val_gaussian_prior_nll": result.summary["val_gaussian_prior_nll"],
            "val_action_prior_nll": result.summary["val_action_prior_nll"],
            "val_action_normal_nll": result.summary["val_action_normal_nll"],
            "val_normal_nll": result.summary["val_normal_nll"],
            "val_kl": result.summary["val_kl"],
        }
        for strategy, r in explore.items():
            metrics[f"interaction_{strategy}"] = r["share"]
        for strategy, r in explore.items():
            for env_id, share in r["per_env"].items():
                metrics[f"interaction_{strategy}_{env_id.split('/')[-1]}"] = share
        metrics.update(
            exploration_steps=p.exploration.steps,
            train_windows=result.summary["train_windows"],
            train_windows_per_s=result.summary["train_windows_per_s"],
            train_seconds=result.summary["train_seconds"],
            stage_seconds=time.perf_counter() - t0,
            resumed_after_epoch=result.resumed_after_epoch,
        )
        metrics_path.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(metrics_path, metrics)
        _write_history(history_path, result.history)

        if mlflow is not None:
            # per-epoch keys are already there (step = epoch); the rest at the last epoch
            mlflow.log_metrics({k: float(v) for k, v in metrics.items()
                                if k not in result.history[-1]}, step=p.epochs)
            for path in (model_path, figure_path, metrics_path, history_path):
                mlflow.log_artifact(str(path))
            metrics["mlflow_run_id"] = mlflow.active_run().info.run_id
    except BaseException:
        if mlflow is not None:
            mlflow.end_run(status="FAILED")
        raise
    if mlflow is not None:
        mlflow.end_run()
    checkpoint_path.unlink(missing_ok=True)  # the model file is written: nothing to resume
    return metrics


def _last_logged_epoch() -> int:
    """The last epoch whose metrics the active MLflow run holds."""
    import mlflow

    client = mlflow.MlflowClient()
    history = client.get_metric_history(mlflow.active_run().info.run_id, "val_recon_mse")
    return max((m.step for m in history), default=0)


def _resumable_run(checkpoint: dict[str, Any] | None, experiment_id: str) -> str | None:
    """The MLflow run of an interrupted stage, if the checkpoint names one that still exists."""
    import mlflow

    run_id = ((checkpoint or {}).get("extra") or {}).get("mlflow_run_id")
    if not run_id:
        return None
    try:
        run = mlflow.get_run(run_id)
    except Exception:  # the store was cleared since: start a new run
        return None
    return run_id if run.info.experiment_id == experiment_id else None


def _write_history(path: Path, history: list[dict[str, float]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(history[0]))
        writer.writeheader()
        for row in history:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
