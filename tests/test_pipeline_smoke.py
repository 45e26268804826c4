"""End to end: `dvc repro` of the whole pipeline at the smoke scale, in a copy of the repository.

This is what `make run SCALE=smoke` does, run where it cannot touch the checkout's own outputs
or MLflow store (tests/repo_copy.py), with one fault on the way: the first `dvc repro` is killed
(SIGKILL of its process group) once an RL trial has checkpointed, and a second one finishes.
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
    run(["git", "init", "-q"], repo, timeout=60)  # as a clone: `dvc exp run` needs git
    run([sys.executable, "-m", "pipeline.config", "set-scale", "smoke",
         "--params", str(repo / "params.yaml")], repo, timeout=120)
    commit(repo, "the smoke-scale checkout")
    kill_repro_after_the_first_rl_checkpoint(repo)
    run(["dvc", "repro"], repo, timeout=1500)  # goes on where the killed one stopped
    return repo


def kill_repro_after_the_first_rl_checkpoint(repo: Path) -> None:
    """The reliability drill "rl@ killed": `dvc repro` and everything it started (the stage,
    its Ray cluster, the trials) get SIGKILL once the first RL trial has checkpointed; every
    test below then checks the outputs of the resumed run."""
    import os
    import signal
    import subprocess
    import time

    from repo_copy import stage_env

    repro = subprocess.Popen(["dvc", "repro"], cwd=repo, env=stage_env(), start_new_session=True,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    pattern = "runs/rl/*/trials/*/seed-*/checkpoint/trial_state.json"
    deadline = time.monotonic() + 1500
    try:
        while not list(repo.glob(pattern)) and repro.poll() is None:
            assert time.monotonic() < deadline, "no RL checkpoint within the deadline"
            time.sleep(0.1)
    finally:
        if repro.poll() is None:
            os.killpg(repro.pid, signal.SIGKILL)
        repro.wait(timeout=120)
    assert repro.returncode == -signal.SIGKILL, "dvc repro ended before the drill could kill it"


def test_the_killed_rl_stage_resumed_its_trials_from_their_checkpoints(smoke_repo):
    resumed = [json.loads(path.read_text())["resumed_at_iterations"]
               for path in smoke_repo.glob("runs/rl/*/trials/*/seed-*/result.json")]
    assert any(resumed), "no trial was resumed after the kill"
    import mlflow

    client = mlflow.MlflowClient(tracking_uri=f"sqlite:///{smoke_repo / 'mlflow.db'}")
    for task in load_params(smoke_repo / "params.yaml").rl.tasks:
        experiment = client.get_experiment_by_name(f"rl-{task}")
        runs = client.search_runs([experiment.experiment_id])
        keys = [run.data.tags["trial_key"] for run in runs]
        assert len(keys) == len(set(keys)), f"rl-{task}: a trial has two MLflow runs"
        for found in runs:
            history = [m.step for m in client.get_metric_history(found.info.run_id, "env_steps")]
            assert history == sorted(set(history)), f"rl-{task}: repeated steps after the kill"
            trial = (smoke_repo / "runs" / "rl" / task / "trials" / found.data.tags["method"]
                     / f"seed-{found.data.tags['seed']}")
            iterations = json.loads((trial / "result.json").read_text())["iteration"]
            assert len(history) == iterations, f"rl-{task}: gaps in the history after the kill"


def commit(repo: Path, message: str) -> None:
    run(["git", "add", "-A"], repo, timeout=60)
    run(["git", "-c", "user.name=smoke", "-c", "user.email=smoke@127.0.0.1", "commit", "-q",
         "--allow-empty", "-m", message], repo, timeout=60)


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
    for task in params.rl.tasks:
        methods = set(params.rl.methods_of(task))  # block_collect: the ReSkill methods only
        trials = {(m, s) for m in methods for s in params.rl.seeds_of(m)}
        records = json.loads((smoke_repo / "results" / f"{task}.json").read_text())
        assert {(r["method"], r["seed"]) for r in records} == trials
        assert all(0.0 <= r["success_rate"] <= 1.0 and r["env_steps"] > 0 for r in records)
        for method in methods:  # each on its own budget (rl.tasks.<task>.method_budgets)
            assert max(r["env_steps"] for r in records if r["method"] == method) >= \
                params.rl.env_steps_of(task, method)
        episodes = params.rl.evaluation.episodes
        assert all(len(r["successes"]) == episodes for r in records)
        # rl.evaluation.stochastic "final": each trial samples at its last evaluation only
        finals = {(r["method"], r["seed"]): r for r in sorted(records, key=lambda r: r["env_steps"])}
        sampled = [r for r in records if "stochastic_successes" in r]
        assert sorted(map(id, sampled)) == sorted(map(id, finals.values()))
        assert all(len(r["stochastic_successes"]) == episodes and
                   r["stochastic_success_rate"] == sum(r["stochastic_successes"]) / episodes
                   for r in sampled)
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
    # ComplexHook trains on the train objects and is evaluated on the held-out ones too
    hook = json.loads((smoke_repo / "results" / "complex_hook.json").read_text())
    finals = {(r["method"], r["seed"]): r for r in sorted(hook, key=lambda r: r["env_steps"])}
    assert all(len(r["variants"]["held_out"]["successes"]) == params.rl.evaluation.episodes
               for r in finals.values())
    # deterministic only, by default (rl.evaluation.variants_stochastic)
    assert not any("stochastic_successes" in r["variants"]["held_out"] for r in finals.values())
    assert "## Generalisation: complex_hook" in summary and "held_out" in summary
    # the claims table: a row for every claim, each with a verdict
    assert "## The paper's claims" in summary
    decided = json.loads((smoke_repo / "metrics" / "report.json").read_text())["claims"]
    assert set("abcdefghi") <= {c["claim"] for c in decided}
    assert "block_collect" not in {c["scope"] for c in decided}  # the skills' own task
    assert {c["verdict"] for c in decided} <= {"reproduced", "not reproduced", "not decided",
                                               "not run"}


def test_the_exploration_stage_gives_table_1_and_figure_6(smoke_repo):
    params = load_params(smoke_repo / "params.yaml")
    results = json.loads((smoke_repo / "results" / "exploration.json").read_text())
    strategies = results["strategies"]
    assert list(strategies) == list(params.exploration.strategies)
    seeds = len(params.exploration.seeds)
    assert all(entry["steps"] == params.exploration.steps * seeds and 0 <= entry["share"] <= 1
               and len(entry["share_per_seed"]) == seeds for entry in strategies.values())
    summary = (smoke_repo / "reports" / "summary.md").read_text()
    assert "the paper's Table 1" in summary and "45.40%" in summary
    assert (smoke_repo / "reports" / "exploration.png").stat().st_size > 10_000
    metrics = json.loads((smoke_repo / "metrics" / "exploration.json").read_text())
    assert set(metrics) == set(params.exploration.strategies)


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


def assert_replay_matches_final_evaluation(repo: Path) -> None:
    """`stages.rollout` on the evaluation's own episodes gives the sweep's final outcomes."""
    shown = run([sys.executable, "-m", "stages.rollout", "--task", "slippery_push", "--method",
                 "reskill", "--seed", "0", "--no-video"], repo, timeout=600)
    records = json.loads((repo / "results" / "slippery_push.json").read_text())
    final = max((r for r in records if r["method"] == "reskill" and r["seed"] == 0),
                key=lambda r: r["env_steps"])
    assert json.loads(shown.stdout)["successes"] == final["successes"]


def test_every_trial_exports_a_policy_that_replays_its_final_evaluation(smoke_repo):
    import torch

    params = load_params(smoke_repo / "params.yaml")
    for method in params.rl.methods:
        for seed in params.rl.seeds_of(method):
            folder = smoke_repo / "models" / "rl" / "slippery_push" / method / f"seed-{seed}"
            description = json.loads((folder / "policy.json").read_text())
            for name in description["modules"].values():
                assert torch.load(folder / name, weights_only=True)
    # the README's replay command: a success rate and a video
    shown = run([sys.executable, "-m", "stages.rollout", "--task", "slippery_push", "--method",
                 "reskill", "--seed", "0", "--episodes", "5"], smoke_repo, timeout=600)
    result = json.loads(shown.stdout)
    assert result["episodes"] == 5 and 0.0 <= result["success_rate"] <= 1.0
    assert Path(result["video"]).stat().st_size > 0
    assert Path(result["video"]).is_relative_to(smoke_repo / "rollouts")
    # with the evaluation's own episodes, the outcomes of the sweep's final evaluation
    assert_replay_matches_final_evaluation(smoke_repo)


def test_rl_runs_hold_their_video_curve_and_policy(smoke_repo):
    import mlflow

    client = mlflow.MlflowClient(tracking_uri=f"sqlite:///{smoke_repo / 'mlflow.db'}")
    experiment = client.get_experiment_by_name("rl-slippery_push")
    assert experiment.tags.get("mlflow.experimentKind") == "custom_model_development"
    for found in client.search_runs([experiment.experiment_id]):
        names = {a.path for a in client.list_artifacts(found.info.run_id)}
        assert {"episode.gif", "curve.json", "curve.png", "policy"} <= names, names


def test_dvc_plots_show_draws_every_task_and_method(smoke_repo):
    shown = json.loads(run(["dvc", "plots", "show", "--json"], smoke_repo, timeout=300).stdout)
    params = load_params(smoke_repo / "params.yaml")
    for plot in ("rl_success_deterministic", "rl_success_stochastic"):
        (rendered,) = shown["data"][plot]
        values = rendered["content"]["data"]["values"]
        assert {(v["task"], v["method"]) for v in values} == {
            (t, m) for t in params.rl.tasks for m in params.rl.methods_of(t)}
    html = smoke_repo / "plots-html"
    run(["dvc", "plots", "show", "-o", str(html)], smoke_repo, timeout=300)
    assert (html / "index.html").stat().st_size > 0


def test_dvc_lock_records_the_smoke_parameters(smoke_repo):
    lock = yaml.safe_load((smoke_repo / "dvc.lock").read_text())
    collect_block = lock["stages"]["collect@block"]
    assert collect_block["params"]["params.yaml"]["scale"] == "smoke"
    assert "params/smoke.yaml" in collect_block["params"]


def test_second_repro_has_nothing_to_do(smoke_repo):
    status = run(["dvc", "status", "--json"], smoke_repo, timeout=300)
    assert json.loads(status.stdout or "{}") == {}


def test_a_fresh_clone_pulls_the_run_from_a_remote_and_replays_a_policy_untrained(
        smoke_repo, tmp_path):
    """docs/sharing.md: `dvc push` to a remote (a local path here), `git clone` + `dvc pull`
    elsewhere; the clone's `dvc status` is clean and its policies replay, nothing trained."""
    remote = tmp_path / "remote"
    run(["dvc", "remote", "add", "--default", "team", str(remote)], smoke_repo, timeout=60)
    commit(smoke_repo, "the smoke run and its remote")
    run(["dvc", "push"], smoke_repo, timeout=600)
    clone = tmp_path / "clone"
    run(["git", "clone", "-q", str(smoke_repo), str(clone)], tmp_path, timeout=120)
    assert not (clone / "models").exists()  # git holds none of the outputs
    run(["dvc", "pull"], clone, timeout=600)
    status = run(["dvc", "status", "--json"], clone, timeout=300)
    assert json.loads(status.stdout or "{}") == {}
    for output in ("data/trajectories/block/manifest.json", "models/skills/block/skill_model.pt",
                   "models/rl/slippery_push/reskill/seed-0/policy.json",
                   "runs/rl/slippery_push/trials/reskill/seed-0/result.json"):
        assert (clone / output).read_bytes() == (smoke_repo / output).read_bytes(), output
    assert_replay_matches_final_evaluation(clone)
    assert not (clone / "mlflow.db").exists()  # no stage ran in the clone
    # and a rerun in the clone has nothing to do
    assert "Stage 'rl@slippery_push' didn't change" in run(["dvc", "repro"], clone,
                                                           timeout=300).stdout


def test_dvc_exp_run_tries_a_parameter_and_runs_only_what_it_changes(smoke_repo):
    """Last in this file: an experiment run changes the workspace (as `dvc exp run` does)."""
    commit(smoke_repo, "the smoke run")  # dvc.lock: the baseline the experiment is compared to
    trial = smoke_repo / "runs" / "rl" / "slippery_push" / "trials" / "reskill" / "seed-0"
    before = (trial / "result.json").stat().st_mtime_ns
    # a key of params.yaml that the smoke overlay does not set: only the report depends on it
    out = run(["dvc", "exp", "run", "-S", "report.baseline_seed=1", "-n", "other-baseline-seed"],
              smoke_repo, timeout=900).stdout
    assert "Running stage 'report'" in out
    assert not any(f"Running stage '{s}@" in out for s in ("collect", "skills", "bc", "rl")), out
    assert (trial / "result.json").stat().st_mtime_ns == before
    shown = run(["dvc", "exp", "show", "--json"], smoke_repo, timeout=300).stdout
    assert "other-baseline-seed" in shown
    lock = yaml.safe_load((smoke_repo / "dvc.lock").read_text())
    assert lock["stages"]["report"]["params"]["params.yaml"]["report"]["baseline_seed"] == 1
