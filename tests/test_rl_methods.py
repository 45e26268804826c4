"""Methods as plugins: the flat PPO baseline, a toy method registered from this file alone, and
per-trial invalidation of a sweep (adding a seed or a method runs only the new trials; changing
one method's params re-runs only that method), and the drills of "Faults and bad input" that
need a sweep: the sweep's process group killed, a trial's worker killed, a nan injected.

The sweeps are real: Tune trials of real RLlib algorithms on the real MuJoCo task, an untrained
(seeded) skill model file, a real MLflow store in the test's temp dir; only the scale is small.
"""

from __future__ import annotations

import contextlib
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

from pipeline.config import Params, ParamsError, load_params
from pipeline.rl.methods import METHODS, get_method, register, unregister
from pipeline.rl.methods.flat import FlatTaskMethod
from pipeline.rl.algorithms.ppo_params import PPOLevelParams
from pipeline.rl.envs.task_env import FlatTaskEnv, flat_env_config, task_step_counters
from pipeline.rl.trial import Trial
from pipeline.sections import PositiveInt, Section

TASK = "slippery_push"


@pytest.fixture(scope="module")
def skills_file(tmp_path_factory) -> Path:
    from pipeline.skills.model import SkillModel, model_config

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("skills") / "skill_model.pt"
    SkillModel(model_config(load_params().skills, 28, 4)).save(path)
    return path


@pytest.fixture(scope="module")
def skills_blob(skills_file):
    from pipeline.rl.envs.skill_policy import FrozenSkills

    return FrozenSkills.from_file(skills_file).to_config()


def tiny(params: Params, methods: list[str], seeds: list[int], **rl_changes) -> Params:
    """Two iterations of 200 task steps per trial, one evaluation of one episode at the end."""
    raw = params.model_dump(mode="json")
    rl = raw["rl"]
    rl.update(methods=methods, seeds=seeds, env_steps=400, task_steps_per_iteration=200,
              checkpoint_every=10, num_envs_per_env_runner=1,
              method_seeds={})  # every method on `seeds`; a test that wants its own passes them
    rl["evaluation"].update(episodes=1, video="none")
    for spec in rl["tasks"].values():  # every method on the task's budget
        spec["method_budgets"] = {}
    for level in ("high", "residual", "ppo"):
        rl[level].update(minibatch_size=50, num_epochs=1)
    rl["high"]["minibatch_size"] = 10
    for key, value in rl_changes.items():
        section, _, field = key.partition(".")
        if field:
            rl[section][field] = value
        else:
            rl[section] = value
    return type(params).model_validate(raw)


def run_tiny_sweep(params: Params, skills_file: Path, out: Path) -> list[dict]:
    from pipeline.rl.sweep.run import run_sweep

    return run_sweep(params, TASK, skills_file, out / "run", out / "results.json", out / "videos",
                     verbose=0)


@pytest.fixture
def mlflow_store(tmp_path, monkeypatch):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    return uri


def mlflow_runs(uri: str) -> list:
    import mlflow

    client = mlflow.MlflowClient(tracking_uri=uri)
    experiment = client.get_experiment_by_name(f"rl-{TASK}")
    return client.search_runs([experiment.experiment_id]) if experiment else []


# -- the flat PPO baseline ----------------------------------------------------------------------


def test_flat_env_counts_task_steps_and_normalises_as_the_hierarchy(skills_blob):
    params = load_params()
    config = dict(flat_env_config(Trial(params, TASK, 0, skills_blob)), time_aware=False)
    env = FlatTaskEnv(config)
    raw = FlatTaskEnv(dict(config, normalize_observations=False))
    obs, _ = env.reset(seed=5)
    raw_obs, _ = raw.reset(seed=5)
    mean, std = np.array(config["obs_mean"]), np.array(config["obs_std"])
    np.testing.assert_allclose(obs, (raw_obs - mean) / std, rtol=1e-5, atol=1e-5)
    (counter,) = task_step_counters(env)
    for _ in range(7):
        env.step(env.action_space.sample())
    assert counter.take_task_steps() == 7 and counter.take_task_steps() == 0
    timed = FlatTaskEnv(dict(config, time_aware=True))
    first, _ = timed.reset(seed=0)
    assert first.shape == (obs.shape[0] + 1,) and first[-1] == 1.0


def test_flat_ppo_trains_on_the_bare_task_and_counts_its_steps(skills_blob):
    from pipeline.rl.envs.callbacks import TASK_STEPS
    from pipeline.rl.evaluation.evaluate import SINGLE_AGENT, evaluate
    from pipeline.runtime import init_ray

    init_ray(1)
    params = tiny(load_params(), ["ppo"], [0])
    method = get_method("ppo")
    algo = method.build_config(Trial(params, TASK, 0, skills_blob)).build_algo()
    try:
        result = algo.train()
        runners = result["env_runners"]
        # flat: one RLlib env step per task step, counted by the same wrapper as the hierarchy's
        assert runners[TASK_STEPS] == runners["num_env_steps_sampled_lifetime"] >= 200
        assert "residual_weight" not in result  # no gate
        # ReSkillPPO._setup_logdir: outside Tune, RLlib's log dir is in the temp dir, not ~/
        assert Path(algo.logdir).resolve().is_relative_to(Path(tempfile.gettempdir()).resolve())
        modules = method.modules(algo)
        assert set(modules) == {SINGLE_AGENT}
        outcome = evaluate(method, method.env_config(Trial(params, TASK, 10**6, skills_blob)), modules,
                           episodes=2, seed=10**6, gate=0.0)
        assert len(outcome["successes"]) == len(outcome["stochastic_successes"]) == 2
        # deterministic = the distribution's mode: the same action twice
        obs = np.zeros(modules[SINGLE_AGENT].observation_space.shape, np.float32)
        a = method.act(modules[SINGLE_AGENT], obs, stochastic=False)
        np.testing.assert_array_equal(a, method.act(modules[SINGLE_AGENT], obs, stochastic=False))
        assert not np.array_equal(method.act(modules[SINGLE_AGENT], obs, stochastic=True),
                                  method.act(modules[SINGLE_AGENT], obs, stochastic=True))
    finally:
        algo.stop()
    assert not Path(algo.logdir).exists()  # and removed when the algorithm stops


def test_a_batch_of_episodes_acts_as_each_episode_alone(skills_blob, tmp_path):
    """``rl.evaluation.batch_envs``: one forward pass for a batch gives each row's own action
    (to float rounding), and a sampled row draws from its own episode's stream."""
    import torch

    from pipeline.rl.evaluation.evaluate import SINGLE_AGENT, episode_stream, evaluate
    from pipeline.runtime import init_ray

    init_ray(1)
    params = tiny(load_params(), ["ppo"], [0])
    method = get_method("ppo")
    algo = method.build_config(Trial(params, TASK, 0, skills_blob)).build_algo()
    try:
        module = method.modules(algo)[SINGLE_AGENT]
        obs = np.random.default_rng(0).normal(size=(3, *module.observation_space.shape))
        obs = obs.astype(np.float32)
        together = method.act_batch(module, obs, stochastic=False)
        alone = np.stack([method.act(module, o, stochastic=False) for o in obs])
        np.testing.assert_allclose(together, alone, atol=1e-6)
        seeds = [5, 6, 7]
        streams = [episode_stream(s) for s in seeds]
        with torch.random.fork_rng():
            sampled = method.act_batch(module, obs, stochastic=True, streams=streams)
            again = method.act_batch(module, obs, stochastic=True, streams=streams)
            for row, seed in enumerate(seeds):  # what the episode of `seed` alone draws first
                torch.manual_seed(seed)
                np.testing.assert_allclose(sampled[row], method.act(module, obs[row], True),
                                           atol=1e-6)
        assert not np.allclose(sampled, again)  # each stream moved on
        assert not np.allclose(sampled[0], sampled[1])  # and the streams differ
        config = method.env_config(Trial(params, TASK, 10**6, skills_blob))
        batched = evaluate(method, config, method.modules(algo), episodes=4, seed=10**6,
                           gate=0.0, batch_envs=3, video_path=tmp_path / "first.gif")
        assert len(batched["successes"]) == len(batched["stochastic_successes"]) == 4
        assert (tmp_path / "first.gif").stat().st_size > 10_000
    finally:
        algo.stop()


def test_flat_sac_trains_on_the_bare_task_and_acts_with_the_squashed_mean(skills_blob):
    from pipeline.rl.envs.callbacks import TASK_STEPS
    from pipeline.rl.evaluation.evaluate import SINGLE_AGENT
    from pipeline.runtime import init_ray

    init_ray(1)
    sac = {"batch_size": 32, "hidden": [16], "learning_starts": 100, "updates_per_step": 0.25}
    params = tiny(load_params(), ["sac"], [0], sac=dict(load_params().rl.sac.model_dump(), **sac))
    method = get_method("sac")
    algo = method.build_config(Trial(params, TASK, 0, skills_blob)).build_algo()
    try:
        result = algo.train()
        runners = result["env_runners"]
        # an iteration is task_steps_per_iteration task steps, as for PPO
        assert 200 <= runners[TASK_STEPS] == runners["num_env_steps_sampled_lifetime"] < 300
        assert result["learners"]["default_policy"]["num_module_steps_trained"] > 0
        assert Path(algo.logdir).resolve().is_relative_to(Path(tempfile.gettempdir()).resolve())
        module = method.modules(algo)[SINGLE_AGENT]
        obs = np.zeros(module.observation_space.shape, np.float32)
        with torch.no_grad():
            out = module.forward_inference({"obs": torch.as_tensor(obs[None])})
        mean = out["action_dist_inputs"][0, :4]
        np.testing.assert_allclose(method.act(module, obs, stochastic=False),
                                   torch.tanh(mean).numpy(), rtol=1e-6)
        sampled = method.act(module, obs, stochastic=True)
        assert sampled.shape == (4,) and np.all(np.abs(sampled) <= 1.0)
    finally:
        algo.stop()
    assert not Path(algo.logdir).exists()


def assert_q_is_one_relu_mlp_on_state_and_action(module, hidden: list[int]) -> None:
    """Both of a SAC module's Q-functions: one ReLU MLP (``hidden``, then 1) on [s, a]."""
    from pipeline.rl.modules.sac import ConcatQEncoder

    obs_dim, act_dim = module.observation_space.shape[0], module.action_space.shape[0]
    for encoder, head in ((module.qf_encoder, module.qf), (module.qf_twin_encoder, module.qf_twin)):
        assert isinstance(encoder, ConcatQEncoder)
        layers = [m for m in (*encoder.modules(), *head.modules()) if isinstance(m, torch.nn.Linear)]
        sizes = [obs_dim + act_dim, *hidden, 1]
        assert [(m.in_features, m.out_features) for m in layers] == list(zip(sizes, sizes[1:]))
        # the value is the MLP of the concatenated [s, a]: a ReLU net, layer by layer
        s, a = torch.randn(5, obs_dim), torch.randn(5, act_dim)
        x = torch.cat([s, a], dim=-1)
        for i, layer in enumerate(layers):
            x = layer(x) if i == len(layers) - 1 else torch.relu(layer(x))
        with torch.no_grad():
            q = module._qf_forward_train_helper({"obs": s, "actions": a}, encoder, head)
            torch.testing.assert_close(q, x.squeeze(-1).detach())


def test_flat_sacs_q_functions_are_one_mlp_on_state_and_action_as_in_the_sac_paper(skills_blob):
    from pipeline.rl.evaluation.evaluate import SINGLE_AGENT
    from pipeline.runtime import init_ray

    init_ray(1)
    base = load_params()
    algos = {}
    try:
        for q_network in ("concat", "multi_stream"):
            own = dict(base.rl.sac.model_dump(), hidden=[8, 6], q_network=q_network)
            params = tiny(base, ["sac"], [0], sac=own)
            algo = get_method("sac").build_config(Trial(params, TASK, 0, skills_blob)).build_algo()
            algos[q_network] = algo
        learner = lambda algo: algo.learner_group._learner.module[SINGLE_AGENT]  # noqa: E731
        module = learner(algos["concat"])  # the training module: the runners' have no Q
        assert_q_is_one_relu_mlp_on_state_and_action(module, hidden=[8, 6])
        # RLlib's default, still selectable: s and a through their own MLPs, then a fusion net
        rllib = learner(algos["multi_stream"])
        assert set(rllib.qf_encoder.base_encoders) == {"obs", "actions"}
        count = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
        assert count(rllib.qf_encoder) > 2 * count(module.qf_encoder)
    finally:
        for algo in algos.values():
            algo.stop()


def test_parrot_acts_through_the_action_prior_and_trains_through_the_sweep(
        skills_blob, skills_file, tmp_path, mlflow_store):
    from pipeline.rl.envs.task_env import BehaviourPriorActions
    from pipeline.skills.model import SkillModel

    base = load_params()
    own = dict(base.rl.parrot.model_dump(), batch_size=32, hidden=[16], learning_starts=100)
    params = tiny(base, ["parrot"], [0], parrot=own)
    parrot, sac = get_method("parrot"), get_method("sac")
    model = SkillModel.from_file_dict(skills_blob)
    torch.manual_seed(2)
    with torch.no_grad():  # an untrained action prior is the identity: perturb it
        for weight in model.action_prior.parameters():
            weight.add_(0.05 * torch.randn_like(weight))
    blob = model.to_file_dict()
    env = parrot.make_env(parrot.env_config(Trial(params, TASK, 0, blob)))
    bare = sac.make_env(sac.env_config(Trial(params, TASK, 0, blob)))
    assert np.allclose(env.action_space.high, params.rl.parrot.base_action_limit)
    env.reset(seed=5)
    bare.reset(seed=5)
    u = np.array([0.5, -0.3, 0.2, 0.1], np.float32)
    inner = env
    while not isinstance(inner, BehaviourPriorActions):  # under the normalisation: raw states
        inner = inner.env
    for _ in range(3):  # the same states, the prior's action for each
        state = inner._state
        with torch.no_grad():
            a = model.raw_action_prior.inverse(torch.as_tensor(u)[None],
                                               torch.as_tensor(state, dtype=torch.float32)[None])[0].numpy()
        assert not np.allclose(a, u, atol=1e-2)
        obs, *_ = env.step(u)
        expected, *_ = bare.step(np.clip(a, -1.0, 1.0))
        np.testing.assert_allclose(obs, expected, rtol=1e-4, atol=1e-5)
    records = run_tiny_sweep(params, skills_file, tmp_path)
    assert [(r["method"], r["seed"]) for r in records] == [("parrot", 0)]
    assert records[0]["env_steps"] >= 400 and len(records[0]["successes"]) == 1


def test_bc_fits_the_data_and_bc_finetune_starts_from_it(tmp_path, monkeypatch):
    import pipeline.rl.methods.bc_finetune as bc_finetune
    from pipeline.bc.train import load_policy, run_bc_stage
    from pipeline.rl.evaluation.evaluate import SINGLE_AGENT
    from pipeline.rl.envs.skill_policy import FrozenSkills
    from pipeline.runtime import init_ray
    from pipeline.skills import synthetic
    from pipeline.skills.model import SkillModel, model_config

    from pipeline.skills import windows as W

    data = synthetic.write_dataset(tmp_path / "data", episodes=120, seed=1)
    torch.manual_seed(0)
    model = SkillModel(model_config(load_params().skills, synthetic.OBS_DIM, 4))
    mean, std = W.normalization_stats(W.load_trajectories(data))  # as a trained model has them
    model.normalizer.mean.copy_(torch.from_numpy(mean))
    model.normalizer.std.copy_(torch.from_numpy(std))
    skills_file = model.save(tmp_path / "skill_model.pt")
    raw = load_params().model_dump(mode="json")
    raw["bc"].update(epochs=30, lr=3e-3)
    raw["rl"]["time_aware"] = False  # first the policy on BC's own inputs, then with the time left
    params = tiny(Params.model_validate(raw), ["bc_finetune"], [0])
    metrics = run_bc_stage(params, "block", data, skills_file, tmp_path / "bc" / "block",
                           progress=False)
    # the synthetic actions depend on the state: cloning beats predicting the mean action
    assert metrics["val_mse"] < 0.7 * metrics["val_mean_action_mse"]
    policy = load_policy(tmp_path / "bc" / "block" / "policy.pt")
    assert policy["fit"]["val_mse"] == metrics["val_mse"]

    monkeypatch.setattr(bc_finetune, "BC_ROOT", tmp_path / "bc")
    init_ray(1)
    method = get_method("bc_finetune")
    blob = FrozenSkills.from_file(skills_file).to_config()
    algo = method.build_config(Trial(params, TASK, 0, blob)).build_algo()
    try:
        start = method.modules(algo)[SINGLE_AGENT].pi.state_dict()
        for name, value in policy["state_dict"].items():
            torch.testing.assert_close(start[name], value)
        assert algo.train()["env_runners"]["task_env_steps_lifetime"] >= 200
    finally:
        algo.stop()
    # time-aware inputs (rl.time_aware): the time left, which BC never saw, starts at zero weight
    raw = params.model_dump(mode="json")
    raw["rl"]["time_aware"] = True
    timed = method.build_config(Trial(Params.model_validate(raw), TASK, 0, blob)).build_algo()
    try:
        start = method.modules(timed)[SINGLE_AGENT].pi.state_dict()
        fitted = policy["state_dict"]["0.weight"]
        assert start["0.weight"].shape[1] == fitted.shape[1] + 1
        torch.testing.assert_close(start["0.weight"][:, :-1], fitted)
        assert not start["0.weight"][:, -1].any()
    finally:
        timed.stop()

    (tmp_path / "bc" / "block" / "policy.pt").write_bytes(b"not a policy")
    with pytest.raises(ValueError, match="policy.pt: not a readable BC policy file"):
        method.build_config(Trial(params, TASK, 0, blob))


# -- a method from this file alone --------------------------------------------------------------


class TinyPPOParams(Section):
    """The toy method's own section, ``rl.toy_tiny_ppo``."""

    hidden: list[PositiveInt] = [8]
    """Hidden sizes of its policy and value networks."""
    minibatch_size: PositiveInt = 50


class TinyFlatPPO(FlatTaskMethod):
    """A toy method: flat PPO with a small policy, its settings in its own params section. This is
    all a new method is (README, "Extending"): its module, a ``register`` line, its YAML keys."""

    name = "toy_tiny_ppo"
    summary = "flat PPO with a tiny network (a test's toy)"
    owned_sections = ("toy_tiny_ppo",)
    sections = {"toy_tiny_ppo": TinyPPOParams()}

    def build_config(self, trial: Trial):
        from pipeline.rl.methods.ppo import build_flat_ppo_config

        own = trial.rl.toy_tiny_ppo
        level = PPOLevelParams(hidden=own.hidden, minibatch_size=own.minibatch_size, num_epochs=1)
        return build_flat_ppo_config(trial, level, self.env_config(trial))

    def trial_params(self, params, task: str) -> dict[str, Any]:
        return {"toy_tiny_ppo": params.rl.toy_tiny_ppo.model_dump(mode="json")}


@contextlib.contextmanager
def registered(method):
    """``method`` registered for the sweep while the block runs."""
    import ray.cloudpickle

    # Tune ships the method to its trial's worker; that process cannot import this test file.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        yield register(method)
    finally:
        unregister(method.name)
        ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


@pytest.fixture
def toy_method():
    with registered(TinyFlatPPO()) as method:
        yield method


def params_with_toy_section(tmp_path: Path, section: dict) -> Path:
    """params.yaml and its overlays copied to ``tmp_path``, ``rl.toy_tiny_ppo`` added to
    params.yaml (the overlays may only change keys params.yaml has)."""
    import shutil

    import yaml

    from pipeline.paths import REPO_ROOT

    raw = yaml.safe_load((REPO_ROOT / "params.yaml").read_text())
    raw["rl"]["toy_tiny_ppo"] = section
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(raw))
    shutil.copytree(REPO_ROOT / "params", tmp_path / "params", dirs_exist_ok=True)
    return tmp_path / "params.yaml"


def test_a_method_registered_from_a_test_file_runs_through_the_sweep(
        toy_method, skills_file, tmp_path, mlflow_store):
    assert toy_method.name in METHODS
    loaded = load_params(params_with_toy_section(tmp_path, {"hidden": [6], "minibatch_size": 40}),
                         scale="default")
    assert loaded.rl.toy_tiny_ppo == TinyPPOParams(hidden=[6], minibatch_size=40)
    params = tiny(loaded, [toy_method.name], [0])
    records = run_tiny_sweep(params, skills_file, tmp_path)
    assert [(r["method"], r["seed"]) for r in records] == [(toy_method.name, 0)]
    assert records[0]["env_steps"] >= 400 and len(records[0]["successes"]) == 1
    (run,) = mlflow_runs(mlflow_store)
    assert run.data.tags["method"] == toy_method.name and run.info.status == "FINISHED"
    assert "eval_success_rate" in run.data.metrics
    state = torch.load(next((tmp_path / "run").rglob("policy/*.pt")), weights_only=True)
    hidden = {w.shape[0] for w in state.values() if w.ndim == 2}
    assert 6 in hidden and 8 not in hidden, "trained with its own section's hidden sizes"


def test_a_methods_own_section_is_validated_with_the_rest_of_the_file(toy_method, tmp_path):
    path = params_with_toy_section(tmp_path, {"hiden": [6]})
    with pytest.raises(ParamsError, match=r"rl.toy_tiny_ppo.hiden = \[6\]: unknown key "
                                          r"\(allowed: hidden, minibatch_size\)"):
        load_params(path, scale="default")
    assert load_params(params_with_toy_section(tmp_path, {}), scale="default").rl.toy_tiny_ppo \
        == TinyPPOParams()
    unregister(toy_method.name)  # without the method, its section is an unknown key of rl
    with pytest.raises(ParamsError, match="rl.toy_tiny_ppo = .*: unknown key"):
        load_params(path, scale="default")


def test_an_unregistered_method_is_refused_by_name():
    raw = load_params().model_dump(mode="json")
    raw["rl"]["methods"] = ["toy_tiny_ppo"]
    with pytest.raises(ValueError, match="rl.methods = 'toy_tiny_ppo': unknown method"):
        Params.model_validate(raw)


# -- per-trial invalidation ---------------------------------------------------------------------


def test_plan_has_each_methods_own_seeds_and_rejects_seeds_of_absent_methods(tmp_path):
    from pipeline.rl.sweep.run import plan_trials

    params = tiny(load_params(), ["reskill", "ppo"], [0, 1, 2], method_seeds={"ppo": [4]})
    trials = plan_trials(params, TASK, tmp_path, skills_sha256="0" * 64)
    assert [(t["method"], t["seed"]) for t in trials] == [
        ("reskill", 0), ("reskill", 1), ("reskill", 2), ("ppo", 4)]
    assert len({t["fingerprint"] for t in trials}) == 4 and not any(t["finished"] for t in trials)
    with pytest.raises(ValueError, match=r"rl.method_seeds.sac = \[0\]: not in rl.methods"):
        tiny(load_params(), ["reskill"], [0], method_seeds={"sac": [0]})


def test_a_task_trains_only_the_methods_it_lists(tmp_path):
    from pipeline.rl.sweep.run import plan_trials

    params = tiny(load_params(), ["reskill", "ppo", "sac"], [0])
    raw = params.model_dump(mode="json")
    raw["rl"]["tasks"]["slippery_push"]["methods"] = ["sac", "reskill", "reskill_no_prior"]
    listed = Params.model_validate(raw)
    # rl.methods' order; reskill_no_prior is not in rl.methods, so it does not run
    assert listed.rl.methods_of("slippery_push") == ["reskill", "sac"]
    assert [t["method"] for t in plan_trials(listed, "slippery_push", tmp_path / "a", "0" * 64)] \
        == ["reskill", "sac"]
    everything = [t["method"] for t in plan_trials(params, "slippery_push", tmp_path / "b", "0" * 64)]
    assert everything == ["reskill", "ppo", "sac"]
    # which methods a task lists does not change its trials' fingerprints
    assert {t["fingerprint"] for t in plan_trials(listed, "slippery_push", tmp_path / "a", "0" * 64)} \
        < {t["fingerprint"] for t in plan_trials(params, "slippery_push", tmp_path / "b", "0" * 64)}
    raw["rl"]["tasks"]["slippery_push"]["methods"] = ["bogus"]
    with pytest.raises(ValueError, match=r"rl.tasks.slippery_push.methods = 'bogus': unknown method"):
        Params.model_validate(raw)


def test_a_tasks_budget_factor_and_evaluation_variants_reach_its_trials(skills_file, tmp_path,
                                                                        mlflow_store):
    from pipeline.rl.evaluation.results import final_summary
    from pipeline.rl.sweep.run import plan_trials

    base = tiny(load_params(), ["reskill_no_residual"], [0])
    raw = base.model_dump(mode="json")
    raw["rl"]["tasks"][TASK]["env_steps_factor"] = 1.5
    raw["rl"]["tasks"][TASK]["evaluate_on"] = {"grippy": {"sliding_friction": 1.0}}
    raw["rl"]["evaluation"]["episodes"] = 2
    raw["rl"]["evaluation"]["variants_stochastic"] = True
    longer = Params.model_validate(raw)
    assert (base.rl.env_steps_of(TASK), longer.rl.env_steps_of(TASK)) == (400, 600)
    assert {t["fingerprint"] for t in plan_trials(longer, TASK, tmp_path / "a", "0" * 64)}.isdisjoint(
        t["fingerprint"] for t in plan_trials(base, TASK, tmp_path / "b", "0" * 64))
    records = run_tiny_sweep(longer, skills_file, tmp_path)
    final = max(records, key=lambda r: r["env_steps"])
    assert final["env_steps"] >= 600  # three 200-step iterations, not two
    # the final policy, evaluated again with the variant's env params, on the same seeds
    grippy = final["variants"]["grippy"]
    assert len(grippy["successes"]) == len(grippy["stochastic_successes"]) == 2
    assert all("variants" not in r for r in records if r is not final)
    assert all("skill_drift" not in r for r in records)  # no residual: no drift to measure
    summary = final_summary(records, ["reskill_no_residual"])["reskill_no_residual"]
    assert summary["variants"]["grippy"]["deterministic"]["episodes"] == 2
    runs = mlflow_runs(mlflow_store)
    assert "eval_success_rate.grippy" in runs[0].data.metrics  # MLflow: "/" becomes "."
    raw["rl"]["tasks"][TASK]["evaluate_on"] = {"grippy": {"sliding_frictions": 1.0}}
    with pytest.raises(ValueError, match=r"rl.tasks.slippery_push.evaluate_on.grippy."
                                         r"sliding_frictions = 1.0: Extra inputs"):
        Params.model_validate(raw)


def test_a_methods_own_budget_trains_longer_evaluates_where_the_task_stops_and_leaves_the_rest(
        skills_file, tmp_path, mlflow_store):
    from pipeline.rl.sweep.run import plan_trials

    base = tiny(load_params(), ["reskill_no_residual", "ppo"], [0], checkpoint_every=1)
    raw = base.model_dump(mode="json")
    # 3x the task's 400 steps; past them an evaluation every 3 iterations instead of every one
    raw["rl"]["tasks"][TASK]["method_budgets"] = {
        "reskill_no_residual": {"env_steps_factor": 3, "checkpoint_every": 3}}
    longer = Params.model_validate(raw)
    assert [longer.rl.env_steps_of(TASK, m) for m in ("reskill_no_residual", "ppo")] == [1200, 400]
    before, after = ({t["method"]: t["fingerprint"] for t in plan_trials(p, TASK, tmp_path / n, "0" * 64)}
                     for p, n in ((base, "a"), (longer, "b")))
    assert before["ppo"] == after["ppo"]  # another method's budget
    assert before["reskill_no_residual"] != after["reskill_no_residual"]

    records = run_tiny_sweep(longer, skills_file, tmp_path)
    steps = {m: [r["env_steps"] for r in records if r["method"] == m]
             for m in ("reskill_no_residual", "ppo")}
    assert steps == {"reskill_no_residual": [200, 400, 600, 1200], "ppo": [200, 400]}

    raw["rl"]["tasks"][TASK]["method_budgets"] = {"reskil": {"env_steps_factor": 3}}
    with pytest.raises(ValueError, match=r"rl.tasks.slippery_push.method_budgets.reskil = .*"
                                         r"unknown method"):
        Params.model_validate(raw)


def test_the_costliest_trials_start_first_and_the_rest_keep_their_planned_order(tmp_path):
    from pipeline.rl.sweep.run import plan_trials, schedule

    params = tiny(load_params(), ["reskill", "ppo", "sac"], [0, 1], method_seeds={"sac": [0]})
    trials = plan_trials(params, TASK, tmp_path, skills_sha256="0" * 64)
    assert [(t["method"], t["seed"]) for t in schedule(trials)] == [
        ("sac", 0), ("reskill", 0), ("reskill", 1), ("ppo", 0), ("ppo", 1)]
    # a trial's cost is its method's cost per step x its own budget
    raw = params.model_dump(mode="json")
    raw["rl"]["tasks"][TASK]["method_budgets"] = {"ppo": {"env_steps_factor": 10}}
    longer_ppo = plan_trials(Params.model_validate(raw), TASK, tmp_path, skills_sha256="0" * 64)
    assert [(t["method"], t["seed"]) for t in schedule(longer_ppo)] == [
        ("ppo", 0), ("ppo", 1), ("sac", 0), ("reskill", 0), ("reskill", 1)]


def _trial_files(tmp_path: Path, method: str, seed: int) -> dict[str, float]:
    """mtime of every file in a trial's folder: untouched trials keep all of them."""
    folder = tmp_path / "run" / "trials" / method / f"seed-{seed}"
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}


def test_sweep_runs_only_new_or_changed_trials(skills_file, tmp_path, mlflow_store):
    base = load_params()
    first = tiny(base, ["reskill_no_residual"], [0])
    run_tiny_sweep(first, skills_file, tmp_path)
    kept = _trial_files(tmp_path, "reskill_no_residual", 0)
    assert "result.json" in kept and "policy/policy.json" in kept
    assert not any(name.startswith("checkpoint/") for name in kept)  # a finished trial keeps none

    # a seed and a method more: only the three new trials run
    grown = tiny(base, ["reskill_no_residual", "ppo"], [0, 1])
    records = run_tiny_sweep(grown, skills_file, tmp_path)
    assert {(r["method"], r["seed"]) for r in records} == {
        (m, s) for m in ("reskill_no_residual", "ppo") for s in (0, 1)}
    assert _trial_files(tmp_path, "reskill_no_residual", 0) == kept
    runs = mlflow_runs(mlflow_store)
    assert sorted((r.data.tags["method"], r.data.tags["seed"]) for r in runs) == [
        ("ppo", "0"), ("ppo", "1"), ("reskill_no_residual", "0"), ("reskill_no_residual", "1")]
    hierarchy_runs = {r.info.run_id for r in runs if r.data.tags["method"] != "ppo"}
    ppo_before = {s: _trial_files(tmp_path, "ppo", s) for s in (0, 1)}
    hierarchy_before = {s: _trial_files(tmp_path, "reskill_no_residual", s) for s in (0, 1)}

    # the flat baseline's own params changed: only its trials run again, each in a new run
    changed = tiny(base, ["reskill_no_residual", "ppo"], [0, 1], **{"ppo.lr": 1e-3})
    run_tiny_sweep(changed, skills_file, tmp_path)
    for seed in (0, 1):
        assert _trial_files(tmp_path, "reskill_no_residual", seed) == hierarchy_before[seed]
        assert _trial_files(tmp_path, "ppo", seed) != ppo_before[seed]
    runs = mlflow_runs(mlflow_store)
    assert {r.info.run_id for r in runs if r.data.tags["method"] != "ppo"} == hierarchy_runs
    assert sum(r.data.tags["method"] == "ppo" for r in runs) == 4  # old and new, per seed

    # nothing changed: nothing runs
    everything = {(m, s): _trial_files(tmp_path, m, s)
                  for m in ("reskill_no_residual", "ppo") for s in (0, 1)}
    records_again = run_tiny_sweep(changed, skills_file, tmp_path)
    assert {k: _trial_files(tmp_path, *k) for k in everything} == everything
    assert len(records_again) == 4
    assert json.loads((tmp_path / "results.json").read_text()) == records_again


def test_a_trial_cleared_by_hand_trains_again_into_a_fresh_mlflow_run(skills_file, tmp_path,
                                                                     mlflow_store):
    """The same fingerprint, its folder deleted (after a change to training code): it trains
    again from scratch, and its MLflow run holds that training's whole history, not the old
    run's with the new steps skipped."""
    import shutil

    import mlflow

    params = tiny(load_params(), ["reskill_no_residual"], [0])
    run_tiny_sweep(params, skills_file, tmp_path)
    (first,) = mlflow_runs(mlflow_store)
    shutil.rmtree(tmp_path / "run" / "trials" / "reskill_no_residual" / "seed-0")
    run_tiny_sweep(params, skills_file, tmp_path)
    (second,) = mlflow_runs(mlflow_store)  # the replaced run is among the deleted ones
    assert second.info.run_id != first.info.run_id
    assert second.data.tags["trial_key"] == first.data.tags["trial_key"]
    client = mlflow.MlflowClient(tracking_uri=mlflow_store)
    history = [m.step for m in client.get_metric_history(second.info.run_id, "env_steps")]
    result = json.loads((tmp_path / "run" / "trials" / "reskill_no_residual" / "seed-0" /
                         "result.json").read_text())
    assert len(history) == result["iteration"] and history == sorted(set(history))
    assert client.get_run(first.info.run_id).info.lifecycle_stage == "deleted"


# -- a killed sweep resumes ---------------------------------------------------------------------

SWEEP_SCRIPT = """
import sys
from pathlib import Path
from pipeline.config import Params
from pipeline.rl.sweep.run import run_sweep
out, skills = Path(sys.argv[1]), Path(sys.argv[2])
params = Params.model_validate_json((out / "params.json").read_text())
run_sweep(params, "slippery_push", skills, out / "run", out / "results.json", out / "videos", verbose=0)
"""


def test_a_killed_sweep_resumes_each_trial_from_its_checkpoint(skills_file, tmp_path, mlflow_store):
    import os
    import signal
    import subprocess
    import time

    from pipeline.rl.sweep.run import run_sweep

    params = tiny(load_params(), ["reskill_no_residual"], [0], env_steps=2400, checkpoint_every=2)
    (tmp_path / "params.json").write_text(params.model_dump_json())
    script = tmp_path / "sweep.py"
    script.write_text(SWEEP_SCRIPT)
    state = tmp_path / "run" / "trials" / "reskill_no_residual" / "seed-0" / "checkpoint" / \
        "trial_state.json"
    process = subprocess.Popen([sys.executable, str(script), str(tmp_path), str(skills_file)],
                               start_new_session=True, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        while not state.exists() and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert state.exists(), "no checkpoint before the deadline"
    finally:
        os.killpg(process.pid, signal.SIGKILL)  # the stage and everything it started
        process.wait()
    killed_at = json.loads(state.read_text())["iteration"]
    assert not (state.parent.parent / "result.json").exists()

    records = run_tiny_sweep(params, skills_file, tmp_path)
    evaluations = [r["env_steps"] for r in records]
    # one evaluation per checkpoint, none repeated: the resumed trial went on from its checkpoint
    assert evaluations == sorted(set(evaluations)) and evaluations[-1] >= 2400
    assert len(evaluations) == len(range(2, 13, 2)) and killed_at >= 2
    (run,) = mlflow_runs(mlflow_store)  # the resumed trial continued its run
    import mlflow

    history = [m.step for m in mlflow.MlflowClient(tracking_uri=mlflow_store)
               .get_metric_history(run.info.run_id, "env_steps")]
    assert history == sorted(set(history)), "the metric history repeats steps after the resume"
    result = json.loads((state.parent.parent / "result.json").read_text())
    assert len(history) == result["iteration"], "the metric history has gaps after the resume"
    assert result["resumed_at_iterations"] == [killed_at]
    assert run.info.status == "FINISHED"


def _trial_processes(driver_pid: int) -> list:
    """The Ray worker processes running a Tune function trial, among the driver's descendants."""
    import psutil

    found = []
    for process in psutil.Process(driver_pid).children(recursive=True):
        try:
            if "ImplicitFunc" in process.name() or any("ImplicitFunc" in part
                                                        for part in process.cmdline()[:1]):
                found.append(process)
        except psutil.Error:
            pass
    return found


def test_a_trial_whose_worker_is_killed_is_retried_from_its_checkpoint(skills_file, tmp_path,
                                                                      mlflow_store):
    """SIGKILL of the Ray worker running the trial, the driver alive: Tune retries it
    (``max_failures``), the trial resumes from its checkpoint, the sweep completes, and the
    result and the MLflow run hold each evaluation once."""
    import os
    import signal
    import subprocess
    import time

    import mlflow

    params = tiny(load_params(), ["reskill_no_residual"], [0], env_steps=2400, checkpoint_every=2)
    (tmp_path / "params.json").write_text(params.model_dump_json())
    (tmp_path / "sweep.py").write_text(SWEEP_SCRIPT)
    trial = tmp_path / "run" / "trials" / "reskill_no_residual" / "seed-0"
    state = trial / "checkpoint" / "trial_state.json"
    driver = subprocess.Popen([sys.executable, str(tmp_path / "sweep.py"), str(tmp_path),
                               str(skills_file)], start_new_session=True,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240
        while not state.exists() and driver.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        workers = _trial_processes(driver.pid)
        assert state.exists() and len(workers) == 1, "no single running trial to kill"
        workers[0].send_signal(signal.SIGKILL)
        _, err = driver.communicate(timeout=600)
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
    assert driver.returncode == 0, err[-3000:]
    result = json.loads((trial / "result.json").read_text())
    assert len(result["resumed_at_iterations"]) == 1 and result["resumed_at_iterations"][0] >= 2
    steps = [e["env_steps"] for e in result["evaluations"]]
    assert steps == sorted(set(steps)) and steps[-1] >= 2400
    records = json.loads((tmp_path / "results.json").read_text())
    assert [r["env_steps"] for r in records] == steps  # each evaluation recorded once
    (run,) = mlflow_runs(mlflow_store)
    history = [m.step for m in mlflow.MlflowClient(tracking_uri=mlflow_store)
               .get_metric_history(run.info.run_id, "env_steps")]
    assert history == sorted(set(history)) and len(history) == result["iteration"]
    assert run.info.status == "FINISHED"


# -- numerical faults ---------------------------------------------------------------------------


class PoisonedTaskEnv(gym.Wrapper):
    """The flat task env, whose observations turn to nan after ``poison_after`` task steps:
    the injected fault (a simulator blowing up); the policy then acts nan."""

    def __init__(self, env_config):
        from pipeline.rl.envs.task_env import FlatTaskEnv

        super().__init__(FlatTaskEnv(env_config))
        self.poison_after, self.steps = env_config["poison_after"], 0

    def step(self, action):
        obs, *rest = self.env.step(action)
        self.steps += 1
        return (obs * np.nan if self.steps >= self.poison_after else obs), *rest


class PoisonedFlatPPO(TinyFlatPPO):
    name = "toy_poisoned_ppo"
    summary = "flat PPO on a task whose observations turn to nan (a test's toy)"

    def build_config(self, trial: Trial):
        env_config = dict(self.env_config(trial), poison_after=300)
        return super().build_config(trial).environment(PoisonedTaskEnv, env_config=env_config)


@pytest.fixture
def poisoned_method():
    with registered(PoisonedFlatPPO()) as method:
        yield method


def test_a_nan_action_fails_the_trial_naming_iteration_and_kept_checkpoint(
        poisoned_method, skills_file, tmp_path, mlflow_store):
    params = tiny(load_params(), [poisoned_method.name], [0], env_steps=2000, checkpoint_every=1)
    with pytest.raises(RuntimeError) as failed:
        run_tiny_sweep(params, skills_file, tmp_path)
    message = str(failed.value)
    assert f"{TASK} {poisoned_method.name}/seed-0, iteration" in message
    assert "non-finite action [nan" in message and "its last checkpoint (task step" in message
    trial = tmp_path / "run" / "trials" / poisoned_method.name / "seed-0"
    kept = json.loads((trial / "checkpoint" / "trial_state.json").read_text())
    assert kept["iteration"] >= 1 and not (trial / "result.json").exists()
    (run,) = mlflow_runs(mlflow_store)
    assert run.info.status == "FAILED"


def test_a_nan_loss_stops_the_update_before_any_weight_changes(skills_blob):
    """The injected fault: nan weights in the high level's value network (which only the
    learner uses): advantages and the loss turn nan; no optimizer step may take them in."""
    from pipeline.rl.methods.reskill import build_ppo_config
    from pipeline.rl.learners.faults import NonFiniteValue
    from pipeline.runtime import init_ray

    init_ray(1)
    params = tiny(load_params(), ["reskill"], [0])
    algo = build_ppo_config(Trial(params, TASK, 0, skills_blob), get_method("reskill")).build_algo()
    try:
        learner = algo.learner_group._learner
        high = learner.module["high"]
        with torch.no_grad():
            next(high.vf.parameters()).fill_(float("nan"))
        policy_before = {k: v.clone() for k, v in high.pi.state_dict().items()}
        with pytest.raises(NonFiniteValue, match="the loss of module 'high' is nan"):
            algo.train()
        for name, value in high.pi.state_dict().items():
            torch.testing.assert_close(value, policy_before[name])
    finally:
        algo.stop()


def test_a_nan_action_never_reaches_the_physics():
    from pipeline.rl.learners.faults import NonFiniteValue
    from pipeline.rl.envs.task_env import make_task

    env = make_task({"task": "ReSkill/SlipperyPush-v0"})
    env.reset(seed=0)
    env.step(np.zeros(4))
    with pytest.raises(NonFiniteValue, match=r"non-finite action \[0.0, nan, 0.0, 0.0\] at task "
                                             r"step 2"):
        env.step(np.array([0.0, np.nan, 0.0, 0.0]))
    assert np.all(np.isfinite(env.unwrapped.data.qpos))


def test_the_rl_stage_names_a_missing_bc_policy_before_any_work(skills_file, tmp_path, monkeypatch):
    import pipeline.rl.methods.bc_finetune as bc_finetune
    import pipeline.rl.stage as stage

    monkeypatch.setattr(stage, "skill_model_path", lambda params, task: skills_file)
    monkeypatch.setattr(bc_finetune, "BC_ROOT", tmp_path / "bc")
    params = tiny(load_params(), ["reskill", "bc_finetune"], [0])
    with pytest.raises(stage.RLStageError, match=r"needs .*bc/block/policy.pt; run `dvc repro bc@block`"):
        stage.check_inputs(params, TASK)
    assert stage.check_inputs(tiny(load_params(), ["reskill"], [0]), TASK) == skills_file


def test_flat_sub_envs_and_trial_seeds_start_from_distinct_states(skills_blob):
    """As the hierarchy's runner: RLlib's seed + index scheme would make neighbouring trial seeds
    of a flat method share sub-env episode streams."""
    from pipeline.rl.envs.runners import FlatEnvRunner

    params = load_params()
    envs = params.rl.num_envs_per_env_runner
    assert envs > 1
    config = get_method("ppo").build_config(Trial(params, "block_collect", 0, skills_blob))

    def starts(seed: int) -> list[bytes]:
        runner = FlatEnvRunner(config=config.copy(copy_frozen=False).debugging(seed=seed))
        try:
            episodes = runner.sample(num_timesteps=2 * envs * 50 + envs, explore=True)
        finally:
            runner.stop()
        return [e.get_observations(0).tobytes() for e in episodes if e.t_started == 0]

    first = {seed: starts(seed) for seed in (0, 1)}
    assert len(first[0]) >= 2 * envs
    everything = first[0] + first[1]
    assert len(set(everything)) == len(everything)
    assert first[0] == starts(0)  # and the same seed repeats them
