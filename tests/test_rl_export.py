"""Exported policies: weights-only files per trial, replayed by ``stages.rollout`` with the same
outcomes as the trial's final evaluation, and logged to the trial's MLflow run with its video
and curve.

A real (tiny) sweep: Tune trials of real RLlib algorithms on the real MuJoCo task, an untrained
seeded skill model, a real MLflow store in the test's temp dir.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from test_rl_methods import TASK, mlflow_runs, skills_file, tiny  # noqa: F401 (a fixture)

from pipeline.config import load_params

METHODS = ["reskill", "sac"]  # the PPO hierarchy (two modules) and a flat SAC (target networks)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory, skills_file):
    """A finished two-method sweep with 4 evaluation episodes, its videos and MLflow runs."""
    import os

    from pipeline.rl.sweep.run import run_sweep

    out = tmp_path_factory.mktemp("export-sweep")
    uri = f"sqlite:///{out / 'mlflow.db'}"
    previous = os.environ.get("MLFLOW_TRACKING_URI")
    os.environ["MLFLOW_TRACKING_URI"] = uri
    try:
        sac = dict(load_params().rl.sac.model_dump(), batch_size=32, hidden=[16],
                   learning_starts=100, updates_per_step=0.25)
        params = tiny(load_params(), METHODS, [0], sac=sac)
        raw = params.model_dump(mode="json")
        raw["rl"]["evaluation"].update(episodes=4, video="lowest_seed")
        params = type(params).model_validate(raw)
        records = run_sweep(params, TASK, skills_file, out / "run", out / "results.json",
                            out / "videos", policies_dir=out / "policies", verbose=0)
    finally:
        if previous is None:
            os.environ.pop("MLFLOW_TRACKING_URI")
        else:
            os.environ["MLFLOW_TRACKING_URI"] = previous
    return {"out": out, "records": records, "params": params, "uri": uri}


def final_record(records: list[dict], method: str) -> dict:
    return max((r for r in records if r["method"] == method), key=lambda r: r["env_steps"])


def test_every_trial_exports_weights_that_load_without_pickle(sweep):
    for method in METHODS:
        folder = sweep["out"] / "policies" / method / "seed-0"
        description = json.loads((folder / "policy.json").read_text())
        assert (description["task"], description["method"], description["seed"]) == (TASK, method, 0)
        assert description["env_steps"] == final_record(sweep["records"], method)["env_steps"]
        for module_id, name in description["modules"].items():
            state = torch.load(folder / name, weights_only=True)
            assert state and all(isinstance(v, torch.Tensor) for v in state.values()), module_id
    assert set(json.loads((sweep["out"] / "policies" / "reskill" / "seed-0" / "policy.json")
                          .read_text())["modules"]) == {"high", "residual"}


@pytest.mark.parametrize("method", METHODS)
def test_a_replayed_policy_repeats_its_final_evaluation(sweep, skills_file, method):
    from pipeline.rl.evaluation.rollout import rollout

    folder = sweep["out"] / "policies" / method / "seed-0"
    final = final_record(sweep["records"], method)
    kwargs = dict(folder=folder, skills_file=skills_file)
    deterministic = rollout(TASK, method, 0, **kwargs)
    assert deterministic["successes"] == final["successes"]
    assert deterministic["success_rate"] == final["success_rate"]
    stochastic = rollout(TASK, method, 0, stochastic=True, **kwargs)
    assert stochastic["successes"] == final["stochastic_successes"]


def test_a_replay_runs_with_the_trials_torch_threads(sweep, skills_file):
    """The sweep's trials run with rl.torch_threads; so does their replay, whatever this
    process uses (another count changes the sums of a layer, and a borderline episode)."""
    from pipeline.rl.evaluation.rollout import rollout

    folder = sweep["out"] / "policies" / "reskill" / "seed-0"
    trial_threads = sweep["params"].rl.torch_threads
    assert trial_threads == 1
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        seen = []
        original = torch.nn.Linear.forward
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(torch.nn.Linear, "forward", lambda self, x: (
                seen.append(torch.get_num_threads()), original(self, x))[1])
            replay = rollout(TASK, "reskill", 0, episodes=1, folder=folder,
                             skills_file=skills_file)
        assert replay["torch_threads"] == trial_threads
        assert seen and set(seen) == {trial_threads}
        assert torch.get_num_threads() == 2  # as it was, after the replay
    finally:
        torch.set_num_threads(before)


def test_the_rollout_command_prints_json_and_writes_a_video(sweep, skills_file, tmp_path, capsys):
    from stages.rollout import main

    video = tmp_path / "replay.gif"
    folder = sweep["out"] / "policies" / "reskill" / "seed-0"
    assert main(["--task", TASK, "--method", "reskill", "--seed", "0", "--episodes", "2",
                 "--episode-seed", "7", "--video", str(video), "--policy", str(folder),
                 "--skill-model", str(skills_file)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["episodes"] == 2 and result["episode_seeds"] == [7, 8]
    assert 0.0 <= result["success_rate"] <= 1.0 and len(result["successes"]) == 2
    import imageio.v2 as imageio

    frames = imageio.mimread(video)
    horizon = load_params().envs.slippery_push.max_episode_steps
    assert len(frames) >= 2 * horizon  # both episodes, a frame per task step at least


def test_the_rollout_command_names_what_is_wrong(sweep, skills_file, tmp_path, capsys):
    from stages.rollout import main

    folder = sweep["out"] / "policies" / "reskill" / "seed-0"
    assert main(["--task", TASK, "--method", "reskill", "--seed", "3",
                 "--policy", str(tmp_path / "nothing")]) == 2
    assert "no exported policy for --task slippery_push --method reskill --seed 3" in \
        capsys.readouterr().err
    other = tmp_path / "other_model.pt"
    other.write_bytes(skills_file.read_bytes() + b"\0")
    assert main(["--task", TASK, "--method", "reskill", "--seed", "0", "--policy", str(folder),
                 "--skill-model", str(other), "--no-video"]) == 2
    assert "not the skill model this policy was trained with" in capsys.readouterr().err
    moved = tmp_path / "old-format"
    moved.mkdir()
    description = json.loads((folder / "policy.json").read_text())
    (moved / "policy.json").write_text(json.dumps(dict(description, format_version=0)))
    assert main(["--task", TASK, "--method", "reskill", "--seed", "0", "--policy", str(moved),
                 "--no-video"]) == 2
    assert "format_version 0" in capsys.readouterr().err


def test_with_the_gate_shut_a_replay_runs_the_skills_as_decoded(sweep, skills_file, tmp_path,
                                                                 capsys):
    from pipeline.rl.evaluation.rollout import rollout
    from stages.rollout import main

    folder = sweep["out"] / "policies" / "reskill" / "seed-0"
    # the residual's weights scrambled: with the gate shut they play no part, at full weight
    # they move the episodes
    scrambled = tmp_path / "scrambled"
    scrambled.mkdir()
    for f in folder.iterdir():
        (scrambled / f.name).write_bytes(f.read_bytes())
    state = torch.load(folder / "residual.pt", weights_only=True)
    generator = torch.Generator().manual_seed(0)
    torch.save({k: torch.randn(v.shape, generator=generator) * 10 for k, v in state.items()},
               scrambled / "residual.pt")
    kwargs = dict(skills_file=skills_file, episodes=6, stochastic=False)
    shut = rollout(TASK, "reskill", 0, folder=folder, residual_weight=0.0, **kwargs)
    assert shut["residual_weight"] == 0.0 and "trained_residual_weight" in shut
    assert rollout(TASK, "reskill", 0, folder=scrambled, residual_weight=0.0,
                   **kwargs)["successes"] == shut["successes"]
    kwargs["episodes"] = 1  # rendered: one episode shows it
    full = rollout(TASK, "reskill", 0, folder=folder, residual_weight=1.0, video_path=tmp_path
                   / "full.gif", **kwargs)
    scrambled_full = rollout(TASK, "reskill", 0, folder=scrambled, residual_weight=1.0,
                             video_path=tmp_path / "scrambled.gif", **kwargs)
    assert (tmp_path / "full.gif").read_bytes() != (tmp_path / "scrambled.gif").read_bytes()
    assert full["residual_weight"] == scrambled_full["residual_weight"] == 1.0
    # bad values and methods without a residual are refused by name
    assert main(["--task", TASK, "--method", "reskill", "--seed", "0", "--policy", str(folder),
                 "--skill-model", str(skills_file), "--residual-weight", "1.5", "--no-video"]) == 2
    assert "--residual-weight 1.5: must be in [0, 1]" in capsys.readouterr().err
    assert main(["--task", TASK, "--method", "sac", "--seed", "0", "--policy",
                 str(sweep["out"] / "policies" / "sac" / "seed-0"), "--skill-model",
                 str(skills_file), "--residual-weight", "0", "--no-video"]) == 2
    assert "method sac has no residual (methods with one: reskill" in capsys.readouterr().err


def test_a_policy_loads_whatever_became_of_the_sections_it_does_not_depend_on(sweep, skills_file,
                                                                             tmp_path):
    from pipeline.rl.evaluation.export import PolicyFileError, load_policy
    from pipeline.rl.evaluation.rollout import rollout

    folder = sweep["out"] / "policies" / "reskill" / "seed-0"
    description = json.loads((folder / "policy.json").read_text())

    def variant(name: str, params: dict) -> Path:
        copy = tmp_path / name
        copy.mkdir()
        for f in folder.iterdir():
            (copy / f.name).write_bytes(f.read_bytes())
        (copy / "policy.json").write_text(json.dumps(dict(description, params=params)))
        return copy

    # an exploration section of an older schema (a key since renamed): the policy replays as
    # it did, the section at its default
    older = dict(description["params"], exploration=dict(description["params"]["exploration"],
                                                         seed=0))
    older["exploration"].pop("seeds")
    folder_older = variant("older", older)
    replayed = rollout(TASK, "reskill", 0, folder=folder_older, skills_file=skills_file)
    assert replayed["successes"] == final_record(sweep["records"], "reskill")["successes"]
    assert load_policy(folder_older, skills_file).params.exploration.seeds == \
        load_params().exploration.seeds
    # a section the policy depends on is not guessed at
    broken = dict(description["params"], rl=dict(description["params"]["rl"], bogus=1))
    with pytest.raises(PolicyFileError, match=r"its params do not hold with this version of "
                                              r"the code .*rl.bogus"):
        load_policy(variant("broken", broken), skills_file)


def test_each_finished_run_holds_its_video_curve_and_policy(sweep):
    import mlflow

    client = mlflow.MlflowClient(tracking_uri=sweep["uri"])
    runs = mlflow_runs(sweep["uri"])
    assert sorted(r.data.tags["method"] for r in runs) == sorted(METHODS)
    for run in runs:
        names = {a.path for a in client.list_artifacts(run.info.run_id)}
        assert {"episode.gif", "curve.json", "curve.png", "policy"} <= names
        policy = {Path(a.path).name for a in client.list_artifacts(run.info.run_id, "policy")}
        assert "policy.json" in policy
    experiment = client.get_experiment_by_name(f"rl-{TASK}")
    assert experiment.tags["mlflow.experimentKind"] == "custom_model_development"
    # a sqlite store keeps its artifacts beside its database, not in the working directory
    assert experiment.artifact_location == (sweep["out"] / "mlartifacts").as_uri()


def test_by_default_only_each_methods_lowest_seed_renders_its_final_episode():
    from pipeline.rl.sweep.run import renders_video

    raw = load_params().model_dump(mode="json")
    raw["rl"].update(seeds=[3, 1, 2], method_seeds={"ppo": [4]})
    rl = type(load_params()).model_validate(raw).rl
    assert rl.evaluation.video == "lowest_seed"
    assert [renders_video(rl, "reskill", seed) for seed in (3, 1, 2)] == [False, True, False]
    assert renders_video(rl, "ppo", 4)  # its own seeds: 4 is its lowest
    for choice, expected in (("every_seed", True), ("none", False)):
        raw["rl"]["evaluation"]["video"] = choice
        rl = type(load_params()).model_validate(raw).rl
        assert all(renders_video(rl, "reskill", seed) is expected for seed in (3, 1, 2))


def test_each_trial_runs_with_the_configured_torch_threads(sweep):
    # torch's default is one thread per core: two trials side by side would fight for the cores
    for method in METHODS:
        result = json.loads((sweep["out"] / "run" / "trials" / method / "seed-0" / "result.json")
                            .read_text())
        assert result["torch_threads"] == sweep["params"].rl.torch_threads == 1
