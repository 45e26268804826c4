"""pipeline.skills: windows, the flow's invertibility and log-determinant, joint training beats
the baselines, the model file round-trips, the exploration measure, the stage end to end."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from pipeline.config import Params, SkillsParams
from pipeline.skills import synthetic
from pipeline.skills.model import SkillModel
from pipeline.skills import windows as W
from pipeline.skills.exploration import InteractionCounter, object_moved
from pipeline.skills.flow import ConditionalRealNVP
from pipeline.skills.gaussian_prior import GaussianSkillPrior
from pipeline.skills.train import stage_seeds, train_skill_model

torch.set_num_threads(1)

TINY = dict(epochs=6, windows_per_trajectory=8, lr=1e-3, prior_lr=1e-3, flow_hidden=64,
            batch_size=64, val_windows=1000)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return synthetic.write_dataset(tmp_path_factory.mktemp("data") / "syn", episodes=240, seed=3)


@pytest.fixture(scope="module")
def trained(dataset):
    trajs = W.load_trajectories(dataset)
    return train_skill_model(trajs, SkillsParams(**TINY), stage_seeds(0, "syn"))


# --- windows ---------------------------------------------------------------------------------


def test_windows_split_by_trajectory_and_stay_inside_one(dataset):
    trajs = W.load_trajectories(dataset)
    assert len(trajs) == 240 and trajs.obs_dim == synthetic.OBS_DIM
    train, val = W.split_by_trajectory(trajs, 10, 0.2, np.random.default_rng(0))
    assert set(train.episodes).isdisjoint(val.episodes)
    assert len(train) + len(val) == 240 and len(val) == 48
    starts = W.sample_starts(train, 10, 3, np.random.default_rng(1))
    assert len(starts) == 3 * len(train)
    # every window lies inside one training trajectory
    owner = np.searchsorted(trajs.starts, starts, side="right") - 1
    assert np.all(starts + 10 <= trajs.starts[owner] + trajs.lengths[owner])
    assert set(trajs.episodes[owner]) <= set(train.episodes)
    obs, act = W.gather(train, starts, 10)
    assert obs.shape == (len(starts), 10, synthetic.OBS_DIM) and act.shape[-1] == 4
    assert np.array_equal(obs[:, 1], trajs.obs[starts + 1])
    # seeded
    again = W.sample_starts(train, 10, 3, np.random.default_rng(1))
    assert np.array_equal(starts, again)
    all_val = W.all_starts(val, 10)
    assert len(all_val) == int((val.lengths - 9).sum())
    expected = np.concatenate([np.arange(s, s + n) for s, n in zip(val.starts, val.lengths)])
    assert np.array_equal(W.rows(val), expected)


# --- flow ------------------------------------------------------------------------------------


def _random_flow(cond_dim=6, dim=4):
    torch.manual_seed(0)
    flow = ConditionalRealNVP(dim, cond_dim, n_layers=4, hidden=32, hidden_layers=2).double()
    with torch.no_grad():  # the last layers start at zero (identity): make it a real map
        for p in flow.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return flow


def test_flow_is_invertible():
    flow = _random_flow()
    z, s = torch.randn(256, 4, dtype=torch.float64), torch.randn(256, 6, dtype=torch.float64)
    g, _ = flow(z, s)
    assert not torch.allclose(g, z)
    assert torch.allclose(flow.inverse(g, s), z, atol=1e-5, rtol=0)
    g2 = torch.randn(256, 4, dtype=torch.float64)
    assert torch.allclose(flow(flow.inverse(g2, s), s)[0], g2, atol=1e-5, rtol=0)


def test_flow_log_det_matches_autograd_jacobian():
    flow = _random_flow()
    for _ in range(5):
        z, s = torch.randn(4, dtype=torch.float64), torch.randn(6, dtype=torch.float64)
        jac = torch.autograd.functional.jacobian(lambda x: flow(x[None], s[None])[0][0], z)
        _, log_det = flow(z[None], s[None])
        assert torch.allclose(log_det[0], torch.linalg.slogdet(jac).logabsdet, atol=1e-8)


def test_flow_sample_shapes():
    flow = _random_flow().float()
    s = torch.randn(7, 6)
    assert flow.sample(s).shape == (7, 4)
    assert flow.log_prob(torch.randn(7, 4), s).shape == (7,)


def _random_gaussian_prior(cond_dim=6, dim=4):
    torch.manual_seed(0)
    return GaussianSkillPrior(dim, cond_dim, [16, 16], log_std_clamp=3.0).double()


def test_gaussian_prior_kl_and_density_are_the_textbook_ones():
    prior = _random_gaussian_prior()
    s = torch.randn(64, 6, dtype=torch.float64)
    mu, logvar = torch.randn(64, 4, dtype=torch.float64), torch.randn(64, 4, dtype=torch.float64)
    mean, log_std = prior.distribution(s)
    p = torch.distributions.Normal(mean, log_std.exp())
    q = torch.distributions.Normal(mu, (0.5 * logvar).exp())
    expected = torch.distributions.kl_divergence(q, p).sum(-1)
    assert torch.allclose(prior.kl_from_posterior(mu, logvar, s), expected, atol=1e-10)
    z = torch.randn(64, 4, dtype=torch.float64)
    assert torch.allclose(prior.log_prob(z, s), p.log_prob(z).sum(-1), atol=1e-10)


def test_gaussian_prior_is_a_bijection_onto_the_standard_normal():
    prior = _random_gaussian_prior()
    z, s = torch.randn(128, 4, dtype=torch.float64), torch.randn(128, 6, dtype=torch.float64)
    g, _ = prior(z, s)
    assert torch.allclose(prior.inverse(g, s), z, atol=1e-10)
    for k in range(3):
        jac = torch.autograd.functional.jacobian(lambda x: prior(x[None], s[k:k + 1])[0][0], z[k])
        assert torch.allclose(prior(z[k:k + 1], s[k:k + 1])[1][0],
                              torch.linalg.slogdet(jac).logabsdet, atol=1e-10)


# --- training --------------------------------------------------------------------------------


def test_gaussian_prior_nll_beats_standard_normal_on_embedded_skills(trained):
    s = trained.summary
    assert s["val_gaussian_prior_nll"] < s["val_normal_nll"], s


def test_action_prior_nll_beats_standard_normal_on_held_out_actions(trained):
    s = trained.summary
    assert s["val_action_prior_nll"] < s["val_action_normal_nll"], s


def test_the_baselines_priors_leave_the_vae_and_the_flow_as_they_train_without_them(dataset):
    # SPiRL's and PaRRot's priors see only detached inputs, are built on a forked RNG and have
    # their own Adam groups: so their sizes must not change a single weight of the others
    trajs = W.load_trajectories(dataset)
    base = {**TINY, "epochs": 1, "windows_per_trajectory": 2}
    small, large = (train_skill_model(trajs, SkillsParams(**base, gaussian_prior_hidden=gaussian,
                                                          gaussian_prior_loss=loss,
                                                          action_prior_hidden=action,
                                                          action_prior_steps_per_window=steps),
                                      stage_seeds(0, "syn")).model.state_dict()
                    for gaussian, loss, action, steps in (([8], "nll", 8, 1),
                                                          ([128] * 7, "kl", 64, 10)))
    own = ("gaussian_prior.", "action_prior.")
    shared = [k for k in small if not k.startswith(own)]
    assert shared and all(torch.equal(small[k], large[k]) for k in shared)
    assert small["gaussian_prior.net.0.weight"].shape != large["gaussian_prior.net.0.weight"].shape
    assert any(small[k].shape != large[k].shape for k in small if k.startswith("action_prior."))


def test_the_action_prior_fits_n_steps_per_window_spread_over_every_offset():
    from pipeline.skills.model import _steps_per_window

    B, H = 20, 10
    act = torch.arange(B * H, dtype=torch.float32).reshape(B, H, 1)  # value = 10 * window + step
    s = act.repeat(1, 1, 3)
    a1, s1 = _steps_per_window(act, s, 1)
    assert a1.shape == (B, 1, 1) and torch.equal(s1[..., :1], a1)  # each a with its own s
    assert sorted(int(v) % H for v in a1.flatten()) == sorted(list(range(H)) * 2)
    assert {int(v) // H for v in a1.flatten()} == set(range(B))  # one step from every window
    a3, _ = _steps_per_window(act, s, 3)
    assert a3.shape == (B, 3, 1) and len(set(a3.flatten().tolist())) == 3 * B
    every, _ = _steps_per_window(act, s, H)
    assert every is act and _steps_per_window(act, s, None)[0] is act


def test_the_action_prior_may_not_fit_more_steps_than_a_window_holds():
    from pipeline.config import load_params

    raw = load_params().model_dump(mode="json")
    raw["skills"]["action_prior_steps_per_window"] = raw["skills"]["horizon"] + 1
    with pytest.raises(ValueError, match="skills.action_prior_steps_per_window"):
        Params.model_validate(raw)


def test_prior_nll_beats_standard_normal_on_embedded_skills(trained):
    s = trained.summary
    assert s["val_prior_nll"] < s["val_normal_nll"], s


def test_reconstruction_beats_mean_action(trained):
    s = trained.summary
    assert s["val_recon_mse"] < 0.5 * s["val_mean_action_mse"], s


def test_training_is_seeded(dataset):
    trajs = W.load_trajectories(dataset)
    p = SkillsParams(**{**TINY, "epochs": 1, "windows_per_trajectory": 1})
    a = train_skill_model(trajs, p, stage_seeds(0, "syn")).history
    b = train_skill_model(trajs, p, stage_seeds(0, "syn")).history
    assert a[0]["val_recon_mse"] == b[0]["val_recon_mse"]
    assert a[0]["train_loss"] == b[0]["train_loss"]


def test_model_file_round_trips(trained, tmp_path):
    model = trained.model
    model.dataset = {"name": "syn", "manifest_sha256": "ab" * 32}
    path = model.save(tmp_path / "skill_model.pt")
    blob = torch.load(path, weights_only=True)  # plain data only
    assert blob["format"] == "reskill.skill_model" and blob["config"]["horizon"] == 10
    assert blob["dataset"]["manifest_sha256"] == "ab" * 32
    assert len(blob["normalization"]["mean"]) == synthetic.OBS_DIM
    loaded = SkillModel.load(tmp_path)  # a folder finds skill_model.pt
    assert not loaded.training and not any(p.requires_grad for p in loaded.parameters())
    obs, act = W.gather(trained.val, trained.val_starts[:32], 10)
    obs, act = torch.from_numpy(obs), torch.from_numpy(act)
    g = torch.randn(32, 4)
    with torch.no_grad():
        for fn in (lambda m: m.encode(obs, act)[0], lambda m: m.decode(obs[:, 0], g),
                   lambda m: m.prior.inverse(g, obs[:, 0]),
                   lambda m: m.prior.forward(g, obs[:, 0])[1],
                   lambda m: m.raw_gaussian_prior.inverse(g, obs[:, 0]),
                   lambda m: m.raw_action_prior.inverse(g, obs[:, 0])):
            assert torch.equal(fn(model), fn(loaded))
    # the prior's inverse is what an RL high level calls: raw observations, a bijection
    z = loaded.prior.inverse(g, obs[:, 0])
    assert torch.allclose(loaded.prior.forward(z, obs[:, 0])[0], g, atol=1e-4)
    assert loaded.decode(obs[0, 0], z[0]).shape == (4,)  # unbatched single step
    # PaRRot's action prior is what its agent calls at every step: a bijection as well
    a = loaded.raw_action_prior.inverse(g, obs[:, 0])
    assert torch.allclose(loaded.raw_action_prior.forward(a, obs[:, 0])[0], g, atol=1e-4)


# --- exploration -----------------------------------------------------------------------------


def test_object_moved_threshold():
    sl = [slice(3, 6)]
    a = np.zeros((3, 28))
    b = a.copy()
    b[1, 3] = 0.0005  # 0.5 mm: below the 1 mm threshold
    b[2, 4] = 0.002
    assert object_moved(a, b, sl, 1e-3).tolist() == [False, False, True]
    counter = InteractionCounter(sl, 1e-3)
    for i in range(3):
        counter.update(a[i], b[i])
    assert counter.share == pytest.approx(1 / 3)


@pytest.fixture(scope="module")
def block_envs():
    envs = pytest.importorskip("pipeline.envs")
    try:
        envs.make_env("ReSkill/SlipperyPush-v0").close()
    except Exception as err:  # the env part is not there yet
        pytest.skip(f"block envs unavailable: {err}")
    return envs


def test_exploration_measure_runs_on_block_envs(trained, block_envs):
    from pipeline.skills.exploration import measure_interaction

    ids = ["ReSkill/SlipperyPush-v0", "ReSkill/TableCleanup-v0"]
    for strategy in ("prior", "skill_space", "gaussian"):
        r = measure_interaction(trained.model, ids, strategy, 60, seed=1)
        assert r["steps"] == 60 and 0 <= r["share"] <= 1 and set(r["per_env"]) == set(ids)


# --- the stage -------------------------------------------------------------------------------


def test_stage_help():
    out = subprocess.run([sys.executable, "-m", "stages.skills", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert "--dataset" in out


def test_stage_end_to_end_with_mlflow(dataset, tmp_path, monkeypatch, block_envs):
    import mlflow

    from pipeline.skills.stage import run_skills_stage

    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path}/mlflow.db")
    monkeypatch.chdir(tmp_path)  # a tracking URI of our own keeps artifacts in ./mlruns
    skills = {**TINY, "epochs": 2,
              "exploration": {"steps": 40, "envs": {"block": ["ReSkill/SlipperyPush-v0"]}},
              "figure": {"method": "pca", "points": 100, "states": 2}}
    params = Params.model_validate({"skills": skills})
    out = tmp_path / "models"
    metrics = run_skills_stage(params, "block", dataset, out, tmp_path / "m.json",
                               tmp_path / "h.csv", track=True, progress=False)
    for key in ("val_recon_mse", "val_prior_nll", "interaction_prior", "interaction_skill_space"):
        assert key in json.loads((tmp_path / "m.json").read_text())
    assert (out / "skill_model.pt").exists() and (out / "skill_space.png").stat().st_size > 1000
    assert len((tmp_path / "h.csv").read_text().splitlines()) == 3  # header + 2 epochs
    assert mlflow.get_tracking_uri() == f"sqlite:///{tmp_path}/mlflow.db"  # not the checkout's
    run = mlflow.get_run(metrics["mlflow_run_id"])
    assert run.data.params["skills.beta"] == str(params.skills.beta)
    manifest_sha = hashlib.sha256((dataset / "manifest.json").read_bytes()).hexdigest()
    assert run.data.tags["dataset_checksum"] == manifest_sha
    assert SkillModel.load(out).dataset["manifest_sha256"] == manifest_sha
    assert "git_commit" in run.data.tags
    history = mlflow.tracking.MlflowClient().get_metric_history(run.info.run_id, "val_recon_mse")
    assert [m.step for m in history] == [1, 2]
    artifacts = {a.path for a in mlflow.tracking.MlflowClient().list_artifacts(run.info.run_id)}
    assert {"skill_model.pt", "skill_space.png"} <= artifacts


def test_constant_features_are_centred_not_scaled(dataset):
    trajs = W.load_trajectories(dataset)
    obs = trajs.obs.copy()
    obs[:, 27] = 0.42  # e.g. the goal height: constant at collection time
    trajs = W.Trajectories(obs, trajs.act, trajs.starts, trajs.lengths, trajs.episodes)
    mean, std = W.normalization_stats(trajs)
    assert mean[27] == pytest.approx(0.42) and std[27] == 1.0
    assert np.all(std[:3] > W.STD_FLOOR) and np.all(std[:3] < 1.0)


def test_stage_refuses_a_missing_data_set(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "stages.skills", "--dataset", "block", "--data",
         str(tmp_path / "nothing"), "--out", str(tmp_path / "out"), "--no-mlflow"],
        capture_output=True, text=True)
    assert result.returncode == 2 and "manifest.json" in result.stderr
    assert not (tmp_path / "out").exists()


# --- checkpoints, resumption and numerical faults ---


class _Stop(Exception):
    pass


def _stop_after(epoch: int):
    def on_epoch(row):
        if row["epoch"] == epoch:
            raise _Stop

    return on_epoch


def test_training_resumed_from_a_checkpoint_equals_an_uninterrupted_run(dataset, tmp_path):
    from pipeline.skills.model import state_digest
    from pipeline.skills.train import read_checkpoint

    trajs, p, seeds = W.load_trajectories(dataset), SkillsParams(**{**TINY, "epochs": 4}), \
        stage_seeds(0, "syn")
    whole = train_skill_model(trajs, p, seeds)
    checkpoint = tmp_path / "checkpoint.pt"
    with pytest.raises(_Stop):
        train_skill_model(trajs, p, seeds, on_epoch=_stop_after(2), checkpoint=checkpoint,
                          fingerprint="f")
    assert read_checkpoint(checkpoint, "f")["epoch"] == 2
    assert read_checkpoint(checkpoint, "other params") is None  # never resumed across settings
    resumed = train_skill_model(trajs, p, seeds, checkpoint=checkpoint, fingerprint="f",
                                resume=read_checkpoint(checkpoint, "f"))
    assert resumed.resumed_after_epoch == 2
    assert [row["epoch"] for row in resumed.history] == [1, 2, 3, 4]
    assert state_digest(resumed.model.state_dict()) == state_digest(whole.model.state_dict())


def test_a_nan_loss_stops_training_naming_epoch_batch_and_loss(dataset, tmp_path, monkeypatch):
    from pipeline.skills.train import read_checkpoint

    trajs, p = W.load_trajectories(dataset), SkillsParams(**{**TINY, "epochs": 3})
    batches_per_epoch = -(-len(W.split_by_trajectory(trajs, p.horizon, p.val_fraction,
                                                     np.random.default_rng(0))[0])
                          * p.windows_per_trajectory // p.batch_size)
    calls = {"n": 0}
    losses = SkillModel.losses

    def poisoned(self, obs, act, beta, *args, **kwargs):  # one batch of epoch 2 gives a nan
        out = losses(self, obs, act, beta, *args, **kwargs)
        calls["n"] += 1
        if self.training and calls["n"] == batches_per_epoch + 3:
            nan = float("nan")  # as a real nan in the reconstruction: the total follows it
            out = dict(out, recon_mse=out["recon_mse"] * nan, loss=out["loss"] * nan)
        return out

    monkeypatch.setattr(SkillModel, "losses", poisoned)
    checkpoint = tmp_path / "checkpoint.pt"
    with pytest.raises(FloatingPointError) as err:
        train_skill_model(trajs, p, stage_seeds(0, "syn"), checkpoint=checkpoint,
                          fingerprint="f")
    message = str(err.value)
    assert "epoch 2, batch" in message and "recon_mse = nan" in message
    assert "the checkpoint of epoch 1 is kept" in message
    kept = read_checkpoint(checkpoint, "f")
    assert kept["epoch"] == 1 and all(torch.isfinite(v).all() for v in kept["model"].values()
                                      if v.is_floating_point())


def test_the_skills_stage_killed_mid_training_resumes_in_the_same_mlflow_run(dataset, tmp_path):
    """SIGKILL of the stage's process group after its first checkpoint: no model file is left
    where the RL stage would read it; the rerun resumes, and MLflow holds one run whose metric
    history has every epoch exactly once."""
    import os
    import signal
    import time

    import mlflow

    from param_files import write_params
    from pipeline.config import load_params

    d = load_params().model_dump(mode="json")
    d["skills"].update({**TINY, "epochs": 12, "windows_per_trajectory": 24})
    d["skills"]["exploration"].update(steps=20, envs={"block": ["ReSkill/SlipperyPush-v0"]})
    d["skills"]["figure"].update(method="pca", points=50, states=1)
    params = write_params(tmp_path, d)
    out, checkpoint = tmp_path / "model", tmp_path / "runs" / "checkpoint.pt"
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    command = [sys.executable, "-m", "stages.skills", "--dataset", "block", "--params",
               str(params), "--data", str(dataset), "--out", str(out), "--checkpoint",
               str(checkpoint), "--no-progress"]
    env = dict(os.environ, MLFLOW_TRACKING_URI=uri)
    first = subprocess.Popen(command, env=env, cwd=tmp_path, start_new_session=True,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while not checkpoint.exists() and first.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    os.killpg(first.pid, signal.SIGKILL)
    first.wait(timeout=60)
    assert first.returncode == -signal.SIGKILL, "the stage ended before it could be killed"
    assert not (out / "skill_model.pt").exists()

    second = subprocess.run(command, env=env, cwd=tmp_path, capture_output=True, text=True,
                            timeout=600)
    assert second.returncode == 0, second.stderr[-3000:]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["resumed_after_epoch"] >= 1 and not checkpoint.exists()
    assert SkillModel.load(out / "skill_model.pt")

    mlflow.set_tracking_uri(uri)
    runs = mlflow.search_runs(experiment_names=["skills-block"], output_format="list")
    assert len(runs) == 1 and runs[0].info.status == "FINISHED"
    history = mlflow.MlflowClient().get_metric_history(runs[0].info.run_id, "val_recon_mse")
    assert sorted(m.step for m in history) == list(range(1, 13))
