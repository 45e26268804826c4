"""End to end: `dvc repro` of the whole pipeline at the smoke scale, in a copy of the repository.

This is what `make run SCALE=smoke` does, run where it cannot touch the checkout's own outputs
or MLflow store (tests/repo_copy.py).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import yaml
from repo_copy import copy_checkout, run  # tests/repo_copy.py

from pipeline.config import load_params

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def smoke_repo(tmp_path_factory) -> Path:
    repo = tmp_path_factory.mktemp("smoke-repo")
    copy_checkout(repo)
    run(["dvc", "init", "--no-scm", "-q"], repo, timeout=120)
    run([sys.executable, "-m", "pipeline.config", "set-scale", "smoke",
         "--params", str(repo / "params.yaml")], repo, timeout=120)
    run(["dvc", "repro"], repo, timeout=1500)
    return repo


def test_smoke_pipeline_writes_every_stage_output(smoke_repo):
    for dataset in ("block", "hook"):
        manifest = json.loads(
            (smoke_repo / "data" / "trajectories" / dataset / "manifest.json").read_text()
        )
        assert manifest["totals"]["trajectories"] > 0
        model_dir = smoke_repo / "models" / "skills" / dataset
        metrics = json.loads((model_dir / "metrics.json").read_text())
        assert {"val_recon_mse", "val_prior_nll", "interaction_prior",
                "interaction_skill_space"} <= set(metrics)
        assert (model_dir / "skill_model.pt").stat().st_size > 0
        assert (model_dir / "skill_space.png").stat().st_size > 0


def test_rl_sweeps_and_report_cover_every_task_and_method(smoke_repo):
    params = load_params(smoke_repo / "params.yaml")  # the copy's: scale smoke + its overlay
    methods = set(params.rl.methods)
    trials = {(m, s) for m in methods for s in params.rl.seeds_of(m)}
    for task in params.rl.tasks:
        records = json.loads((smoke_repo / "results" / f"{task}.json").read_text())
        assert {(r["method"], r["seed"]) for r in records} == trials
        assert all(0.0 <= r["success_rate"] <= 1.0 and r["env_steps"] > 0 for r in records)
        episodes = params.rl.evaluation.episodes
        assert all(len(r["successes"]) == len(r["stochastic_successes"]) == episodes and
                   r["stochastic_success_rate"] == sum(r["stochastic_successes"]) / episodes
                   for r in records)
        metrics = json.loads((smoke_repo / "metrics" / f"rl-{task}.json").read_text())
        for method in methods:
            for mode in ("deterministic", "stochastic"):
                low, high = metrics[method][mode]["ci95"]
                assert low <= metrics[method][mode]["mean"] <= high
                assert metrics[method][mode]["episodes"] == episodes * len(params.rl.seeds_of(method))
        assert {v.stem for v in (smoke_repo / "results" / "videos" / task).glob("*.gif")} == methods
        assert (smoke_repo / "reports" / f"{task}.png").stat().st_size > 0
    summary = (smoke_repo / "reports" / "summary.md").read_text()
    assert all(task in summary for task in params.rl.tasks)
    assert "stochastic" in summary and "steps to 0.5" in summary


def test_dvc_metrics_show_reads_every_stage(smoke_repo):
    shown = json.loads(run(["dvc", "metrics", "show", "--json"], smoke_repo, timeout=300).stdout)
    files = next(iter(shown.values()))["data"]
    names = {Path(name).as_posix() for name in files}
    assert "metrics/collect-block.json" in names
    assert "models/skills/hook/metrics.json" in names
    assert "metrics/rl-slippery_push.json" in names and "metrics/report.json" in names


def test_runs_are_in_the_copys_mlflow_store(smoke_repo):
    import mlflow

    client = mlflow.MlflowClient(tracking_uri=f"sqlite:///{smoke_repo / 'mlflow.db'}")
    for dataset in ("block", "hook"):
        experiment = client.get_experiment_by_name(f"skills-{dataset}")
        assert experiment is not None
        runs = client.search_runs([experiment.experiment_id])
        assert runs and "val_recon_mse" in runs[0].data.metrics
    experiment = client.get_experiment_by_name("rl-slippery_push")
    runs = client.search_runs([experiment.experiment_id])
    methods = set(load_params(smoke_repo / "params.yaml").rl.methods)
    assert {run.data.tags["method"] for run in runs} == methods
    assert all("eval_success_rate" in run.data.metrics and "skill_model_sha256" in run.data.tags
               for run in runs)
    ppo_module = {"reskill": "high", "reskill_no_prior": "high", "reskill_no_residual": "high",
                  "ppo": "default_policy", "bc_finetune": "default_policy"}
    for run in runs:  # each PPO module's critic statistics: the high level, a flat policy
        assert "eval_stochastic_success_rate" in run.data.metrics
        module = ppo_module.get(run.data.tags["method"])
        if module is not None:
            assert {f"{module}.vf_explained_var_before_update",
                    f"{module}.advantage_std"} <= set(run.data.metrics)


def test_dvc_lock_records_the_smoke_parameters(smoke_repo):
    lock = yaml.safe_load((smoke_repo / "dvc.lock").read_text())
    collect_block = lock["stages"]["collect@block"]
    assert collect_block["params"]["params.yaml"]["scale"] == "smoke"
    assert "params/smoke.yaml" in collect_block["params"]


def test_second_repro_has_nothing_to_do(smoke_repo):
    status = run(["dvc", "status", "--json"], smoke_repo, timeout=300)
    assert json.loads(status.stdout or "{}") == {}
