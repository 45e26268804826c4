"""benchmarks/training_success.py: each trial's training-success history from its own MLflow run
(the one tagged with the trial folder's fingerprint), averaged over windows of task steps."""

from __future__ import annotations

import json

import mlflow
import pytest
from mlflow.entities import Metric

from benchmarks.training_success import current_trials, histories, last_mean, window_means


def _trial_folder(run_dir, method, seed, fingerprint):
    folder = run_dir / "trials" / method / f"seed-{seed}"
    folder.mkdir(parents=True)
    (folder / "trial.json").write_text(json.dumps(
        {"task": "slippery_push", "method": method, "seed": seed, "fingerprint": fingerprint}))


def _logged_run(client, experiment_id, method, seed, fingerprint, rates, start, every=2000):
    run_id = client.create_run(experiment_id, start_time=start, tags={
        "method": method, "seed": str(seed), "fingerprint": fingerprint}).info.run_id
    client.log_batch(run_id, metrics=[
        Metric("train_success_rate", rate, 0, every * (i + 1)) for i, rate in enumerate(rates)])


@pytest.fixture
def store(tmp_path, monkeypatch):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    client = mlflow.MlflowClient(tracking_uri=uri)
    return client, client.create_experiment("rl-slippery_push")


def test_the_trial_folders_run_is_read_not_an_older_run_of_the_same_seed(tmp_path, store):
    client, experiment_id = store
    run_dir = tmp_path / "runs" / "rl" / "slippery_push"
    _trial_folder(run_dir, "reskill", 0, "new")
    # runs of the same method and seed from other sweeps (other parameters or scales), one
    # older and one newer than the trial's own
    _logged_run(client, experiment_id, "reskill", 0, "older", [0.9, 0.9], start=1000)
    _logged_run(client, experiment_id, "reskill", 0, "new", [0.1, 0.3, 0.5, 0.7], start=2000)
    _logged_run(client, experiment_id, "reskill", 0, "newer", [0.8], start=3000)
    found = histories("slippery_push", current_trials(run_dir, ["reskill"]))
    assert [v for _, v in found["reskill"][0]] == pytest.approx([0.1, 0.3, 0.5, 0.7])


def test_windows_and_the_last_steps_average_the_logged_rates():
    points = [(2000 * (i + 1), rate) for i, rate in enumerate([0.1, 0.3, 0.5, 0.7])]
    assert window_means(points, 4000) == pytest.approx([0.2, 0.6])
    assert window_means(points, 6000) == pytest.approx([0.3, 0.7])  # the last window partly full
    assert last_mean(points, 4000) == pytest.approx(0.6)


def test_a_method_without_trials_is_refused_by_name(tmp_path):
    with pytest.raises(SystemExit, match="spirl"):
        current_trials(tmp_path, ["spirl"])


def test_a_missing_store_is_refused_without_creating_one(tmp_path, monkeypatch):
    database = tmp_path / "none.db"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{database}")
    with pytest.raises(SystemExit, match="no MLflow store"):
        histories("slippery_push", {"reskill": {0: "x"}})
    assert not database.exists()
