"""MLflow logging of a sweep, from the driver: an experiment per task, a run per trial.

A Tune callback rather than logging inside the trials: the driver is the only writer to the
store (sqlite does not like concurrent writers), it sees every trial wherever it runs, and
metrics are logged with ``step`` = task env steps, so runs of different batch sizes or methods
line up in the MLflow UI. Each run is keyed by its trial's ``trial_key`` tag (method, seed
and fingerprint, ``pipeline.rl.sweep.run``): a trial resumed from its checkpoint by a later run
of the stage continues its run, and a trial re-run with other parameters gets a new one. A
resumed trial repeats the iterations after its last checkpoint; their results are not logged
again (steps up to the run's last logged step are skipped), so a metric's history has neither
gaps nor repeats. A trial trained again from scratch with the same fingerprint (its folder
cleared by hand after a code change, or killed before its first checkpoint) gets a new run, and
the run it replaces is deleted (MLflow keeps it among the deleted runs): each trial has one run
in the UI, holding what its last training logged.

A finished trial's run gets its artifacts (``log_trial_artifacts``): the final evaluation's
video, the evaluation curve (``curve.json``, ``curve.png``) and the exported policy
(``policy/``, ``pipeline.rl.evaluation.export``).
"""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

from ray import tune

from pipeline.rl.sweep.storage import mirror_trial
from pipeline.rl.sweep.trial_files import POLICY_DIR, RESULT_FILE, VIDEO_NAME
from pipeline.runtime import init_mlflow


def _flatten(prefix: str, value, out: dict) -> None:
    if isinstance(value, dict):
        for key, item in value.items():
            _flatten(f"{prefix}.{key}" if prefix else str(key), item, out)
    else:
        out[prefix] = value


class MLflowTrialLogger(tune.Callback):
    """``trials``: the sweep's trial specs by Tune's ``config["trial"]`` key; ``params``: the
    stage's params (logged flattened on every new run)."""

    def __init__(self, experiment: str, trials: dict[str, dict], params, tags: dict[str, str]):
        self.experiment = experiment
        self.trials = trials
        self.params = params.model_dump(mode="json")
        self.tags = tags
        self.run_ids: dict[str, str] = {}
        self.last_step: dict[str, int] = {}

    def setup(self, **info):
        import mlflow

        self.experiment_id = init_mlflow(self.experiment)
        self.client = mlflow.MlflowClient()

    def _run_for(self, trial) -> str:
        if trial.trial_id in self.run_ids:
            return self.run_ids[trial.trial_id]
        spec = self.trials[trial.config["trial"]]
        key = f"{spec['method']}/seed-{spec['seed']}/{spec['fingerprint'][:16]}"
        found = self.client.search_runs(
            [self.experiment_id], filter_string=f"tags.trial_key = '{key}'",
            order_by=["attributes.start_time DESC"],
        )
        if found and not spec.get("resumes"):
            for replaced in found:  # trained again from scratch: its metrics start over
                self.client.delete_run(replaced.info.run_id)
            found = []
        if found:
            run_id = found[0].info.run_id
            logged = self.client.get_metric_history(run_id, "env_steps")
            self.last_step[trial.trial_id] = max((m.step for m in logged), default=-1)
        else:
            tags = dict(self.tags, trial_key=key, fingerprint=spec["fingerprint"],
                        method=spec["method"], seed=str(spec["seed"]), task=spec["task"])
            name = f"{spec['task']}-{spec['method']}-seed{spec['seed']}"
            run_id = self.client.create_run(self.experiment_id, run_name=name, tags=tags).info.run_id
            flat: dict = {}
            _flatten("", self.params, flat)
            keep = {k: v for k, v in flat.items() if k.split(".")[0] in ("run", "rl", "skills", "envs")}
            params = [mlflow_param(k, v) for k, v in sorted(keep.items())]
            for start in range(0, len(params), 100):  # MLflow's batch limit
                self.client.log_batch(run_id, params=params[start:start + 100])
        self.run_ids[trial.trial_id] = run_id
        return run_id

    def on_trial_start(self, iteration, trials, trial, **info):
        self._run_for(trial)

    def on_trial_result(self, iteration, trials, trial, result, **info):
        from mlflow.entities import Metric

        step = int(result.get("env_steps", 0))
        run_id = self._run_for(trial)
        if step <= self.last_step.get(trial.trial_id, -1):
            return  # a resumed trial redoing iterations after its checkpoint: logged already
        self.last_step[trial.trial_id] = step
        timestamp = int(result.get("timestamp", 0) * 1000)
        metrics = [
            Metric(key.replace("/", "."), float(value), timestamp, step)
            for key, value in result.items()
            if _is_metric(key, value)
        ]
        self.client.log_batch(run_id, metrics=metrics)

    def on_trial_complete(self, iteration, trials, trial, **info):
        run_id = self._run_for(trial)
        planned = self.trials[trial.config["trial"]]
        mirror_trial(planned)  # from the storage, where the trial ran on another machine
        log_trial_artifacts(self.client, run_id, Path(planned["dir"]))
        self.client.set_terminated(run_id, status="FINISHED")

    def on_trial_error(self, iteration, trials, trial, **info):
        self.client.set_terminated(self._run_for(trial), status="FAILED")


_REPORTED = ("env_steps", "rllib_env_steps", "train_success_rate", "eval_success_rate",
             "eval_stochastic_success_rate",
             "residual_weight", "env_steps_per_s", "time_this_iter_s")


def _is_metric(key: str, value) -> bool:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or math.isnan(value):
        return False
    return key in _REPORTED or "/" in key


def mlflow_param(key: str, value):
    from mlflow.entities import Param

    return Param(key, str(value)[:6000])


def log_trial_artifacts(client, run_id: str, folder: Path) -> None:
    """The finished trial in ``folder``: video, evaluation curve and exported policy -> the run."""

    if (folder / VIDEO_NAME).is_file():
        client.log_artifact(run_id, str(folder / VIDEO_NAME))
    if (folder / POLICY_DIR).is_dir():
        client.log_artifacts(run_id, str(folder / POLICY_DIR), artifact_path=POLICY_DIR)
    if (folder / RESULT_FILE).is_file():
        evaluations = json.loads((folder / RESULT_FILE).read_text())["evaluations"]
        with tempfile.TemporaryDirectory() as scratch:
            curve = Path(scratch) / "curve.json"
            curve.write_text(json.dumps(evaluations, indent=1))
            plot_curve(evaluations, Path(scratch) / "curve.png", title=client.get_run(run_id)
                       .info.run_name)
            client.log_artifact(run_id, str(curve))
            client.log_artifact(run_id, str(Path(scratch) / "curve.png"))


def plot_curve(evaluations: list[dict], path: Path, title: str) -> Path:
    """One trial's deterministic and stochastic success against task env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [e["env_steps"] for e in evaluations]
    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=100)
    ax.plot(steps, [e["success_rate"] for e in evaluations], marker="o", label="deterministic")
    sampled = [e for e in evaluations if "stochastic_success_rate" in e]  # rl.evaluation.stochastic
    ax.plot([e["env_steps"] for e in sampled], [e["stochastic_success_rate"] for e in sampled],
            marker="s", linestyle=":", label="stochastic")
    ax.set(xlabel="task env steps", ylabel="success rate", ylim=(-0.02, 1.02), title=title)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
