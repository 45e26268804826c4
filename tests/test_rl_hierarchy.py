"""The hierarchy env: who acts when, what the residual sees, and what the gate lets through."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.config import load_params
from pipeline.rl.envs.gate import residual_weight
from pipeline.rl.envs.hierarchy import HIGH, RESIDUAL, ReSkillEnv
from pipeline.rl.methods import METHODS, get_method
from pipeline.rl.envs.skill_policy import FrozenSkills
from pipeline.rl.trial import Trial
from pipeline.skills.model import SkillModel, model_config

TASK = "ReSkill/SlipperyPush-v0"


@pytest.fixture(scope="module")
def skills_blob():
    # A real (untrained, seeded) skill model: the env's mechanics do not depend on training.
    torch.manual_seed(0)
    params = load_params()
    return FrozenSkills(SkillModel(model_config(params.skills, 28, 4))).to_config()


def wiring(method: str) -> dict:
    m = get_method(method)
    return {"uses_prior": m.uses_prior, "uses_residual": m.uses_residual}


def make_env(skills_blob, method="reskill", seed=0):
    return ReSkillEnv({"task": TASK, "envs_params": None, **wiring(method),
                       "skills": skills_blob, "high_action_limit": 3.0, "seed": seed})


def run_episode(env, residual_action, high_action=None):
    obs, _ = env.reset()
    trace, task_steps, decisions = [], 0, 0
    done = False
    while not done:
        actions = {}
        if HIGH in obs:
            decisions += 1
            actions[HIGH] = np.full(env.skills.latent_dim, 0.5 if high_action is None else high_action,
                                    dtype=np.float32)
        else:
            actions[RESIDUAL] = residual_action
        obs, _, _, truncated, _ = env.step(actions)
        task_steps += env.task.take_task_steps()
        trace.append(env.state.copy())
        done = truncated["__all__"]
    return np.array(trace), task_steps, decisions, obs


def test_reskill_alternates_one_decision_per_horizon(skills_blob):
    env = make_env(skills_blob)
    horizon, length = env.skills.horizon, env.task.spec.max_episode_steps
    _, task_steps, decisions, last_obs = run_episode(env, np.zeros(4, np.float32))
    assert task_steps == length
    assert decisions == -(-length // horizon)
    assert set(last_obs) == {HIGH, RESIDUAL}  # every agent that acted gets a last observation
    obs_dim = env.task.observation_space.shape[0]
    assert env.observation_spaces[RESIDUAL].shape == (obs_dim + env.skills.latent_dim + 4,)
    assert last_obs[RESIDUAL].shape == env.observation_spaces[RESIDUAL].shape


def test_closed_gate_ignores_the_residual_and_open_gate_does_not(skills_blob):
    env = make_env(skills_blob)
    env.set_residual_weight(0.0)
    calm, *_ = run_episode(env, np.zeros(4, np.float32))
    pushed, *_ = run_episode(make_env(skills_blob), np.ones(4, np.float32))  # w = 0 by default
    np.testing.assert_array_equal(calm, pushed)
    opened = make_env(skills_blob)
    opened.set_residual_weight(1.0)
    moved, *_ = run_episode(opened, np.ones(4, np.float32))
    assert np.abs(moved - calm).max() > 1e-3


def test_no_residual_runs_a_whole_skill_per_decision(skills_blob):
    env = make_env(skills_blob, method="reskill_no_residual")
    assert env.agents == [HIGH]
    _, task_steps, decisions, _ = run_episode(env, None)
    assert task_steps == env.task.spec.max_episode_steps
    assert decisions == -(-task_steps // env.skills.horizon)


def test_no_prior_uses_the_action_as_the_skill(skills_blob):
    env = make_env(skills_blob, method="reskill_no_prior")
    env.reset()
    env.step({HIGH: np.array([0.1, -0.2, 5.0, 0.0], np.float32)})
    np.testing.assert_allclose(env.z, [0.1, -0.2, 3.0, 0.0])  # clipped to high_action_limit
    prior_env = make_env(skills_blob)
    prior_env.reset()
    g = np.array([0.1, -0.2, 0.3, 0.0], np.float32)
    prior_env.step({HIGH: g})
    expected = prior_env.skills.prior_inverse(g, prior_env.task.reset(seed=0)[0].astype(np.float32))
    np.testing.assert_allclose(prior_env.z, expected, atol=1e-6)


def test_same_seed_same_episode(skills_blob):
    a, *_ = run_episode(make_env(skills_blob, seed=3), np.zeros(4, np.float32))
    b, *_ = run_episode(make_env(skills_blob, seed=3), np.zeros(4, np.float32))
    np.testing.assert_array_equal(a, b)


def test_a_passed_first_seed_replaces_the_configured_one(skills_blob):
    # RLlib passes its own seed to the first reset; the configured seed must not come back on
    # the second reset and replay the first episode's start.
    env = make_env(skills_blob, seed=0)
    first, _ = env.reset(seed=7)
    second, _ = env.reset()
    configured, _ = make_env(skills_blob, seed=0).reset()
    assert not np.array_equal(second[HIGH], configured[HIGH])
    assert not np.array_equal(second[HIGH], first[HIGH])


def residual_noise(env, seed: int):
    """The noise in the residual's observations of one episode, by skill."""
    obs, _ = env.reset(seed=seed)
    skills, done = [], False
    while not done:
        if HIGH in obs:
            obs, _, _, truncated, _ = env.step({HIGH: np.zeros(env.skills.latent_dim, np.float32)})
            skills.append([])
        else:
            skills[-1].append(obs[RESIDUAL][-4:].copy())
            obs, _, _, truncated, _ = env.step({RESIDUAL: np.zeros(4, np.float32)})
        done = truncated["__all__"]
    return [np.array(noise) for noise in skills]


@pytest.mark.parametrize("rho", [1.0, 0.0])
def test_residual_noise_is_drawn_per_skill_and_repeats_with_the_seed(skills_blob, rho):
    env = ReSkillEnv({"task": TASK, "envs_params": None, **wiring("reskill"), "skills": skills_blob,
                      "high_action_limit": 3.0, "residual_noise_correlation": rho})
    plain = make_env(skills_blob)
    widths = [e.observation_spaces[RESIDUAL].shape[0] for e in (env, plain)]
    assert widths[0] == widths[1] + 4  # the noise, one entry per action dimension
    skills = residual_noise(env, seed=3)
    assert len(skills) == env.task.spec.max_episode_steps // env.skills.horizon
    steps = np.concatenate(skills)
    assert 0.7 < steps.std() < 1.3  # N(0, I) at every step, whatever rho
    for noise in skills:
        if rho == 1.0:  # held: one draw per skill
            np.testing.assert_array_equal(noise, np.broadcast_to(noise[0], noise.shape))
        else:  # a fresh draw at every step
            assert np.all(np.abs(np.diff(noise, axis=0)).max(axis=1) > 0)
    assert not np.allclose(skills[0][0], skills[1][0])  # each skill draws its own
    again = residual_noise(env, seed=3)
    np.testing.assert_array_equal(np.concatenate(again), steps)
    assert not np.allclose(np.concatenate(residual_noise(env, seed=4)), steps)


def test_gate_is_logistic_around_its_centre():
    assert residual_weight(10_000, 10_000, 3e-4, from_zero=False) == pytest.approx(0.5)
    values = [residual_weight(x, 10_000, 3e-4, from_zero=False) for x in range(0, 40_001, 5_000)]
    assert values == sorted(values) and values[0] < 0.05 and values[-1] > 0.99
    assert residual_weight(0, 1e9, 1.0, from_zero=False) == 0.0  # no overflow before the centre


def test_gate_from_zero_starts_shut_and_still_opens():
    # the raw logistic lets 4.7% of the untrained residual through at step 0 (paper's C and k)
    assert residual_weight(0, 10_000, 3e-4, from_zero=False) == pytest.approx(0.0474, abs=1e-4)
    assert residual_weight(0, 10_000, 3e-4, from_zero=True) == 0.0
    values = [residual_weight(x, 10_000, 3e-4, from_zero=True) for x in range(0, 40_001, 5_000)]
    assert values == sorted(values) and values[-1] > 0.99
    assert residual_weight(10_000, 10_000, 3e-4, from_zero=True) == pytest.approx(
        (0.5 - 0.0474) / (1 - 0.0474), abs=1e-3)


def test_a_per_worker_gate_opens_at_its_centre_times_the_workers():
    from pipeline.rl.envs.gate import GateParams

    reference = GateParams(centre=18_000, growth=1e-3, from_zero=False, workers=15)
    assert reference.weight(18_000 * 15) == pytest.approx(0.5)
    assert reference.weight(18_000) < 1e-5  # global steps: the reference's gate is still shut
    assert GateParams(centre=18_000, growth=1e-3, from_zero=False).weight(18_000) == \
        pytest.approx(0.5)
    with pytest.raises(ValueError, match="workers"):
        GateParams(workers=0)


def test_method_registry_rejects_unknown_names():
    assert {"reskill", "reskill_no_prior", "reskill_no_residual", "ppo"} <= set(METHODS)
    with pytest.raises(ValueError, match="reskill_no_prior"):
        get_method("reskil")


def test_batch_holds_the_same_task_steps_for_every_method():
    from pipeline.rl.envs.hierarchy import rllib_batch_size

    assert rllib_batch_size(2000, 10, uses_residual=True) == 2200  # + one decision per skill
    assert rllib_batch_size(2000, 10, uses_residual=False) == 200  # one step = one whole skill
    assert rllib_batch_size(55, 10, uses_residual=True) == 61


def tiny_ppo_params(task_steps: int, **residual):
    """The default params with tiny PPO batches (one epoch per level); ``residual`` overrides
    more of ``rl.residual``."""
    params = load_params()
    rl = params.rl.model_copy(update={
        "task_steps_per_iteration": task_steps,
        "high": params.rl.high.model_copy(update={"minibatch_size": 8, "num_epochs": 1}),
        "residual": params.rl.residual.model_copy(
            update={"minibatch_size": 100, "num_epochs": 1, **residual}),
    })
    return params.model_copy(update={"rl": rl})


@pytest.mark.parametrize("method", ["reskill", "reskill_no_residual"])
def test_one_ppo_iteration_counts_task_steps_and_sets_the_gate(skills_blob, method):
    """Real RLlib PPO on the real task: both levels learn, the gate reaches the env."""
    from pipeline.rl.methods.reskill import build_ppo_config
    from pipeline.rl.envs.callbacks import TASK_STEPS
    from pipeline.runtime import init_ray, shutdown_ray

    init_ray(1)
    params = tiny_ppo_params(300)
    rl = params.rl
    algo = build_ppo_config(Trial(params, "slippery_push", 0, skills_blob), get_method(method)).build_algo()
    try:
        result = algo.train()
        task_steps = result["env_runners"][TASK_STEPS]
        # the batch is 300 task steps; RLlib rounds it up to whole steps of every sub-env
        horizon = algo.config.env_config["skills"]["config"]["horizon"]
        assert 300 <= task_steps <= 300 + params.rl.num_envs_per_env_runner * horizon
        if method == "reskill_no_residual":  # one RLlib step = one whole skill
            assert task_steps == horizon * result["env_runners"]["num_env_steps_sampled"]
        expected_w = residual_weight(task_steps, rl.gate.centre, rl.gate.growth, rl.gate.from_zero)
        assert result["residual_weight"] == pytest.approx(expected_w)
        trained = set(result["learners"]) - {"__all_modules__"}
        assert trained == ({HIGH, RESIDUAL} if method == "reskill" else {HIGH})
        env = algo.env_runner.env.unwrapped.envs[0].unwrapped
        assert env.w == pytest.approx(expected_w)
        # each level: its own Adam for the policy (lr) and for the value function (vf_lr)
        learner = algo.learner_group._learner
        for agent, level in ((HIGH, rl.high), (RESIDUAL, rl.residual)):
            if agent not in trained:
                continue
            rates = {name: opt.param_groups[0]["lr"]
                     for name, opt in learner.get_optimizers_for_module(agent)}
            assert rates == {"policy": pytest.approx(level.lr),
                             "value": pytest.approx(level.vf_lr)}
            module_config = learner.config.get_config_for_module(agent)
            assert module_config.learner_config_dict["minibatch_size"] == level.minibatch_size
    finally:
        algo.stop()
        shutdown_ray()


def test_a_held_noise_residual_acts_with_the_envs_noise_and_trains(skills_blob):
    """With rl.residual.noise_correlation the sampled residual actions are mean + std * the
    noise in the observation (one draw per skill at rho = 1), RLlib stores their Gaussian logp,
    and a PPO iteration trains both levels on them."""
    from ray.rllib.core.columns import Columns

    from pipeline.rl.methods.reskill import build_ppo_config
    from pipeline.runtime import init_ray, shutdown_ray

    init_ray(1)
    params = tiny_ppo_params(300, noise_correlation=1.0)
    algo = build_ppo_config(Trial(params, "slippery_push", 0, skills_blob), get_method("reskill")).build_algo()
    try:
        module = algo.env_runner.module[RESIDUAL]
        std = module.log_std.exp().detach().numpy()
        episodes = algo.env_runner.sample(num_timesteps=120, explore=True)
        checked = 0
        for episode in episodes:
            residual = episode.agent_episodes[RESIDUAL]
            obs = np.asarray(residual.get_observations())[:-1]
            actions = np.asarray(residual.get_actions())
            with torch.no_grad():
                mean = module.pi(torch.as_tensor(obs[:, :-4])).numpy()
            np.testing.assert_allclose((actions - mean) / std, obs[:, -4:], rtol=1e-4, atol=1e-4)
            logp = np.asarray(residual.get_extra_model_outputs(Columns.ACTION_LOGP))
            gaussian = torch.distributions.Normal(torch.as_tensor(mean), torch.as_tensor(std))
            np.testing.assert_allclose(
                logp, gaussian.log_prob(torch.as_tensor(actions)).sum(-1).numpy(), rtol=1e-4)
            checked += len(actions)
        assert checked >= 100
        result = algo.train()
        assert {HIGH, RESIDUAL} <= set(result["learners"])
        assert np.isfinite(result["learners"][RESIDUAL]["policy_loss"])
    finally:
        algo.stop()
        shutdown_ray()


def test_residual_noise_needs_a_ppo_residual():
    params = load_params()
    d = params.model_dump(mode="json")
    d["rl"]["residual"]["noise_correlation"] = 1.0
    d["rl"]["reskill_sac"]["residual_learner"] = "sac"
    d["rl"]["methods"] += ["reskill_sac"]
    with pytest.raises(ValueError, match=r"rl\.residual\.noise_correlation.*PPO residual only"):
        type(params).model_validate(d)
    d["rl"]["reskill_sac"]["residual_learner"] = "ppo"
    assert type(params).model_validate(d).rl.residual.noise_correlation == 1.0


def test_numpy_inference_matches_the_torch_skill_model():
    # Perturb every weight, batch-norm statistic and the normaliser: a fresh flow is the identity
    # and fresh batch norms are no-ops, which would hide a wrong fold or a wrong coupling order.
    torch.manual_seed(1)
    model = SkillModel(model_config(load_params().skills, 28, 4))
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.add_(0.1 * torch.randn_like(parameter))
        for module in model.modules():
            if isinstance(module, torch.nn.BatchNorm1d):
                module.running_mean.normal_()
                module.running_var.uniform_(0.5, 2.0)
        model.normalizer.set(torch.randn(28), torch.rand(28) + 0.5)
    skills = FrozenSkills(model)
    rng = np.random.default_rng(0)
    for _ in range(20):
        obs = rng.normal(size=28).astype(np.float32)
        g = rng.normal(size=4).astype(np.float32)
        z = skills.prior_inverse(g, obs)
        with torch.no_grad():
            z_torch = model.prior.inverse(torch.as_tensor(g)[None], torch.as_tensor(obs)[None])[0]
            a_torch = model.decode(torch.as_tensor(obs)[None], torch.as_tensor(z)[None])[0]
        np.testing.assert_allclose(z, z_torch.numpy(), rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(skills.decode(obs, z), a_torch.numpy(), rtol=1e-4, atol=1e-5)
        assert z.dtype == np.float32 and skills.decode(obs, z).dtype == np.float32
        z = skills.gaussian_prior_inverse(g, obs)  # SPiRL's prior, as its env calls it
        with torch.no_grad():
            z_torch = model.raw_gaussian_prior.inverse(torch.as_tensor(g)[None],
                                                       torch.as_tensor(obs)[None])[0]
        np.testing.assert_allclose(z, z_torch.numpy(), rtol=1e-4, atol=1e-5)
        assert z.dtype == np.float32
        a = skills.action_prior_inverse(g, obs)  # PaRRot's prior over actions (act_dim = 4)
        with torch.no_grad():
            a_torch = model.raw_action_prior.inverse(torch.as_tensor(g)[None],
                                                     torch.as_tensor(obs)[None])[0]
        np.testing.assert_allclose(a, a_torch.numpy(), rtol=1e-4, atol=1e-5)
        assert a.dtype == np.float32


@pytest.mark.parametrize("high_minibatch", [8, 4, 64])
def test_each_module_makes_num_epochs_passes_in_its_own_minibatches(high_minibatch):
    from ray.rllib.policy.sample_batch import MultiAgentBatch, SampleBatch

    from pipeline.rl.learners.ppo import PerModuleMiniBatchIterator

    sizes = {RESIDUAL: 300, HIGH: 31}
    batch = MultiAgentBatch(
        {mid: SampleBatch({"id": np.arange(n)}) for mid, n in sizes.items()}, env_steps=331
    )
    minibatches = {RESIDUAL: 100, HIGH: high_minibatch}
    epochs = {RESIDUAL: 3, HIGH: 3}
    iterator = PerModuleMiniBatchIterator(batch, num_epochs=epochs, minibatch_sizes=minibatches,
                                          shuffle_batch_per_epoch=True)
    seen = {mid: [] for mid in sizes}
    steps = 0
    for minibatch in iterator:
        steps += 1
        for mid, part in minibatch.policy_batches.items():
            assert len(part) <= 2 * minibatches[mid]
            seen[mid].extend(part["id"].tolist())
    for mid, n in sizes.items():  # every sample exactly num_epochs times: no cycling
        assert np.bincount(seen[mid], minlength=n).tolist() == [3] * n
    per_epoch = max(max(1, n // minibatches[mid]) for mid, n in sizes.items())
    assert steps == 3 * per_epoch


def test_minibatches_do_not_depend_on_the_order_of_the_modules_in_the_batch():
    # RLlib orders the modules of a batch by a set of agent ids, which follows PYTHONHASHSEED;
    # both levels' shuffles draw from numpy's global stream, so the order they shuffle in must
    # not follow the batch's (it did: trials with a residual did not repeat from process to
    # process).
    from ray.rllib.policy.sample_batch import MultiAgentBatch, SampleBatch

    from pipeline.rl.learners.ppo import PerModuleMiniBatchIterator

    sizes = {HIGH: 40, RESIDUAL: 400}

    def minibatches(order):
        batch = MultiAgentBatch({mid: SampleBatch({"id": np.arange(sizes[mid])}) for mid in order},
                                env_steps=440)
        np.random.seed(0)
        iterator = PerModuleMiniBatchIterator(
            batch, num_epochs={HIGH: 3, RESIDUAL: 2}, minibatch_sizes={HIGH: 8, RESIDUAL: 100},
            shuffle_batch_per_epoch=True)
        return [{mid: part["id"].tolist() for mid, part in sorted(mb.policy_batches.items())}
                for mb in iterator]

    assert minibatches([HIGH, RESIDUAL]) == minibatches([RESIDUAL, HIGH])


def test_env_runner_samples_and_counts_as_rllibs_own(skills_blob):
    """ReSkillEnvRunner only moves RLlib's per-step bookkeeping to the end of a sample: the same
    seed gives the same episodes and the same step counters as MultiAgentEnvRunner."""
    from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner

    from pipeline.rl.methods.reskill import build_ppo_config
    from pipeline.rl.envs.runners import ReSkillEnvRunner, sub_env_seeds

    class RLlibBookkeeping(MultiAgentEnvRunner):  # our seeds, RLlib's own bookkeeping
        def _try_env_reset(self, *, seed=None, options=None):
            seed = None if seed is None else sub_env_seeds(self)
            return super()._try_env_reset(seed=seed, options=options)

    params = load_params()
    config = build_ppo_config(Trial(params, "slippery_push", 0, skills_blob), get_method("reskill"))
    # one RLlib step per task step plus one per skill decision: episodes end mid-sample
    episode = params.envs.slippery_push.max_episode_steps * 11 // 10
    steps = (episode + 14) * params.rl.num_envs_per_env_runner  # whole vector steps
    samples = {}
    for runner_cls in (RLlibBookkeeping, ReSkillEnvRunner):
        runner = runner_cls(config=config.copy(copy_frozen=False).env_runners(
            env_runner_cls=runner_cls))
        try:
            episodes = runner.sample(num_timesteps=steps, explore=True)
            metrics = runner.get_metrics()
            samples[runner_cls] = (episodes, metrics)
        finally:
            runner.stop()
    (ours, ours_metrics), (theirs, theirs_metrics) = samples[ReSkillEnvRunner], samples[RLlibBookkeeping]
    assert [e.env_steps() for e in ours] == [e.env_steps() for e in theirs]
    assert all(e.is_numpy for e in ours)
    for mine, reference in zip(ours, theirs):
        for agent in (HIGH, RESIDUAL):
            np.testing.assert_array_equal(mine.agent_episodes[agent].get_observations(),
                                          reference.agent_episodes[agent].get_observations())
            np.testing.assert_array_equal(mine.agent_episodes[agent].get_actions(),
                                          reference.agent_episodes[agent].get_actions())
    for key in ("num_env_steps_sampled", "num_env_steps_sampled_lifetime", "num_episodes",
                "num_agent_steps_sampled", "num_module_steps_sampled"):
        assert ours_metrics[key] == theirs_metrics[key], key
    assert ours_metrics["num_env_steps_sampled"] == steps


def _episode_starts(config, seed: int, num_timesteps: int) -> list[bytes]:
    """The first high-level observation of every episode a runner starts in one sample."""
    from pipeline.rl.envs.runners import ReSkillEnvRunner

    runner = ReSkillEnvRunner(config=config.copy(copy_frozen=False).debugging(seed=seed))
    try:
        episodes = runner.sample(num_timesteps=num_timesteps, explore=True)
    finally:
        runner.stop()
    return [e.agent_episodes[HIGH].get_observations(0).tobytes()
            for e in episodes if e.env_t_started == 0]


def test_sub_envs_episodes_and_trial_seeds_start_from_distinct_states(skills_blob):
    """Vectorised envs: RLlib's seed + index scheme made neighbouring trial seeds share sub-env
    streams, and every sub-env's second episode replayed the configured seed's start."""
    from pipeline.rl.methods.reskill import build_ppo_config

    params = load_params()
    assert params.rl.num_envs_per_env_runner > 1
    config = build_ppo_config(Trial(params, "slippery_push", 0, skills_blob), get_method("reskill"))
    steps = 3 * params.rl.num_envs_per_env_runner * 55  # ~3 episodes of 50 task steps per sub-env
    starts = {seed: _episode_starts(config, seed, steps) for seed in (0, 1)}
    assert len(starts[0]) >= 2 * params.rl.num_envs_per_env_runner
    everything = starts[0] + starts[1]
    assert len(set(everything)) == len(everything)
    assert starts[0] == _episode_starts(config, 0, steps)  # and the same seed repeats them


def test_policy_module_skips_the_mode_switch_only_when_the_mode_cannot_matter():
    import gymnasium as gym
    from ray.rllib.core.columns import Columns

    from pipeline.rl.modules.ppo import GaussianPolicyModule

    def build():
        torch.manual_seed(0)
        return GaussianPolicyModule(
            observation_space=gym.spaces.Box(-1, 1, (6,), np.float32),
            action_space=gym.spaces.Box(-1, 1, (2,), np.float32),
            model_config={"hidden": [8], "log_std_init": 0.0, "mean_init_scale": 1.0},
        )

    batch = {Columns.OBS: torch.randn(5, 6)}
    module = build().train()
    module.eval = lambda: pytest.fail("the mode-free module switched to eval mode")
    out = module.forward_exploration(batch)[Columns.ACTION_DIST_INPUTS]
    with torch.no_grad():  # the same numbers as RLlib's eval-mode path
        expected = build().eval()._forward(batch)[Columns.ACTION_DIST_INPUTS]
    torch.testing.assert_close(out, expected)
    assert module.training and module._mode_free
    # With a dropout layer the switch stays: sampling is deterministic, training mode comes back.
    with_dropout = build().train()
    with_dropout.pi.insert(1, torch.nn.Dropout(0.9))
    assert not with_dropout._is_mode_free()
    with_dropout._mode_free = with_dropout._is_mode_free()
    first, second = (with_dropout.forward_exploration(batch)[Columns.ACTION_DIST_INPUTS]
                     for _ in range(2))
    torch.testing.assert_close(first, second)
    assert with_dropout.training


def test_a_latent_mean_high_level_acts_with_its_mean_networks_skill(skills_blob):
    # rl.high_mean_space = latent: the mean of g is f(z_mu, s), so the env's f^-1 must give back
    # z_mu itself; the frozen flow is not trained and not part of the module's weights.
    from ray.rllib.core.columns import Columns

    from pipeline.rl.algorithms.ppo import module_spec

    model = SkillModel.from_file_dict(skills_blob)
    torch.manual_seed(1)
    with torch.no_grad():  # an untrained flow is the identity, which would prove nothing
        for weight in model.flow.parameters():
            weight.add_(0.01 * torch.randn_like(weight))
    blob = FrozenSkills(model).to_config()
    env = ReSkillEnv({"task": TASK, "envs_params": None, **wiring("reskill_no_residual"),
                      "skills": blob, "high_action_limit": 3.0, "seed": 0,
                      "normalize_observations": True})
    level = load_params().rl.high.model_copy(update={"mean_init_scale": 0.3})
    spec = module_spec(level, prior={"skills": blob, "obs_normalised": True})
    spec.observation_space, spec.action_space = env.observation_spaces[HIGH], env.action_spaces[HIGH]
    module = spec.build()
    obs, _ = env.reset()
    observation = torch.as_tensor(obs[HIGH])[None]
    inputs = module.forward_inference({Columns.OBS: observation})[Columns.ACTION_DIST_INPUTS][0]
    mean = inputs[: env.skills.latent_dim].detach().numpy()
    z_mu = module.pi(observation)[0].detach().numpy()
    assert np.abs(mean).max() < 3.0 and not np.allclose(mean, z_mu, atol=1e-2)
    env._choose_skill(mean)
    np.testing.assert_allclose(env.z, z_mu, atol=1e-4)
    assert all(not name.startswith("_flow") for name in module.state_dict())
    module._dist_inputs(observation).sum().backward()  # training: the gradient reaches pi through f
    assert module.pi[0].weight.grad.abs().sum() > 0


@pytest.fixture
def small_algo(skills_blob):
    """A real PPO hierarchy with tiny batches; residual gamma 0 (targets = rewards) while the
    high level keeps 0.99, and RLlib's value clamp left at the params' default."""
    from pipeline.rl.methods.reskill import build_ppo_config
    from pipeline.runtime import init_ray, shutdown_ray

    init_ray(1)
    algo = build_ppo_config(Trial(tiny_ppo_params(200, gamma=0.0), "slippery_push", 0, skills_blob), get_method("reskill")).build_algo()
    yield algo
    algo.stop()
    shutdown_ray()


def test_each_level_gets_its_own_gamma_in_gae(small_algo):
    from ray.rllib.core.columns import Columns
    from ray.rllib.evaluation.postprocessing import Postprocessing

    learner = small_algo.learner_group._learner
    episodes = small_algo.env_runner.sample(num_timesteps=200, random_actions=False)
    batch = learner._learner_connector(rl_module=learner.module, batch={}, episodes=episodes,
                                       shared_data={}, metrics=learner.metrics)
    for module_id, gamma in ((RESIDUAL, 0.0), (HIGH, 0.99)):
        mask = batch[module_id][Columns.LOSS_MASK].numpy()
        targets = batch[module_id][Postprocessing.VALUE_TARGETS].numpy()[mask]
        rewards = np.asarray(batch[module_id][Columns.REWARDS])[mask]
        if gamma == 0.0:  # one-step targets: exactly the rewards
            np.testing.assert_allclose(targets, rewards, atol=1e-6)
        else:  # bootstrapped from a random critic: not the rewards
            assert not np.allclose(targets, rewards, atol=1e-3)


def test_a_value_target_far_from_the_prediction_still_trains_the_critic(small_algo):
    # RLlib clamps the squared value error at vf_clip_param; with its 10 an error of 20 gives
    # the critic no gradient at all. The params' default (null) must not clamp.
    from ray.rllib.core.columns import Columns
    from ray.rllib.evaluation.postprocessing import Postprocessing

    learner = small_algo.learner_group._learner
    module = learner.module[HIGH]
    obs = torch.zeros(4, module.observation_space.shape[0])
    with torch.no_grad():
        inputs = module.forward_train({Columns.OBS: obs})[Columns.ACTION_DIST_INPUTS]
        values = module.compute_values({Columns.OBS: obs})
    actions = torch.zeros(4, module.action_space.shape[0])
    dist = module.get_train_action_dist_cls().from_logits(inputs)
    batch = {Columns.OBS: obs, Columns.ACTIONS: actions, Columns.ACTION_LOGP: dist.logp(actions),
             Columns.ACTION_DIST_INPUTS: inputs, Postprocessing.ADVANTAGES: torch.zeros(4),
             Postprocessing.VALUE_TARGETS: values + 20.0}
    module.zero_grad()
    loss = learner.compute_loss_for_module(
        module_id=HIGH, config=learner.config.get_config_for_module(HIGH), batch=batch,
        fwd_out=module.forward_train(batch))
    loss.backward()
    grad = sum(float(p.grad.abs().sum()) for p in module.vf.parameters() if p.grad is not None)
    assert grad > 0.0


def test_time_aware_levels_see_the_share_of_the_episode_left(skills_blob):
    env = ReSkillEnv({"task": TASK, "envs_params": None, **wiring("reskill"), "skills": skills_blob,
                      "high_action_limit": 3.0, "seed": 0, "time_aware": True})
    plain = make_env(skills_blob)
    assert env.observation_spaces[HIGH].shape[0] == plain.observation_spaces[HIGH].shape[0] + 1
    assert env.observation_spaces[RESIDUAL].shape[0] == plain.observation_spaces[RESIDUAL].shape[0] + 1
    n = plain.observation_spaces[HIGH].shape[0]  # the time follows the state in both inputs
    obs, _ = env.reset()
    left, done = [obs[HIGH][n]], False
    while not done:
        actions = ({HIGH: np.zeros(4, np.float32)} if HIGH in obs
                   else {RESIDUAL: np.zeros(4, np.float32)})
        obs, _, _, truncated, _ = env.step(actions)
        left += [o[n] for o in obs.values()]
        done = truncated["__all__"]
    assert left[0] == 1.0 and left[-1] == 0.0
    assert all(a >= b for a, b in zip(left, left[1:]))
    assert env.observation_spaces[HIGH].contains(obs[HIGH])


@pytest.mark.parametrize("kl_early_stop", [None, 1e-9])
def test_kl_early_stop_ends_a_levels_policy_updates_and_keeps_its_critic_learning(
        skills_blob, kl_early_stop):
    """SpinningUp's rule: past the KL limit no more policy steps this iteration; the value
    network still makes every epoch's steps."""
    from pipeline.rl.methods.reskill import build_ppo_config
    from pipeline.runtime import init_ray, shutdown_ray

    init_ray(1)
    params = load_params()
    rl = params.rl.model_copy(update={
        "task_steps_per_iteration": 300,
        "high": params.rl.high.model_copy(update={
            "minibatch_size": 8, "num_epochs": 4, "kl_coeff": 0.0, "kl_early_stop": kl_early_stop}),
        "residual": params.rl.residual.model_copy(update={"minibatch_size": 100, "num_epochs": 1}),
    })
    algo = build_ppo_config(Trial(params.model_copy(update={"rl": rl}), "slippery_push", 0, skills_blob), get_method("reskill_no_residual")).build_algo()
    try:
        module = algo.learner_group._learner.module[HIGH]
        value_before = [p.detach().clone() for p in module.vf.parameters()]
        result = algo.train()
        steps = result["learners"][HIGH]["policy_sgd_steps"]
        # The learner's batch holds each env's decisions plus one bootstrap row per episode
        # chunk (RLlib's AddOneTsToEpisodesAndTruncate); the value network makes all 4 passes.
        per_epoch = max(1, int(result["learners"][HIGH]["num_module_steps_trained"]) // 4 // 8)
        if kl_early_stop is None:
            assert steps == 4 * per_epoch
        else:  # a limit of ~0 stops the policy at the end of the first epoch whose KL is > 0
            assert steps % per_epoch == 0 and steps < 4 * per_epoch
        assert np.isfinite(result["learners"][HIGH]["approx_kl"])
        moved = sum(float((p.detach() - q).abs().sum())
                    for p, q in zip(module.vf.parameters(), value_before))
        assert moved > 0.0
    finally:
        algo.stop()
        shutdown_ray()


_INITIAL_WEIGHTS = """
import json, torch
from pipeline.config import load_params
from pipeline.rl.methods import get_method
from pipeline.rl.trial import Trial
from pipeline.rl.envs.skill_policy import FrozenSkills
from pipeline.runtime import init_ray
from pipeline.skills.model import SkillModel, model_config
torch.manual_seed(0)
params = load_params()
blob = FrozenSkills(SkillModel(model_config(params.skills, 28, 4))).to_config()
init_ray(1)
algo = get_method("reskill").build_config(Trial(params, "slippery_push", 0, blob)).build_algo()
modules = algo.learner_group._learner.module
print(json.dumps({k: float(sum(p.double().sum() for p in modules[k].parameters()))
                  for k in sorted(modules.keys())}))
algo.stop()
"""


def test_a_trial_starts_from_the_same_weights_whatever_the_string_hash_seed():
    # RLlib built the two modules in the iteration order of a set of their names, which follows
    # PYTHONHASHSEED: the same trial seed gave one of two initial networks per process.
    import os
    import subprocess
    import sys

    weights = []
    for hash_seed in ("1", "2"):  # orders that differed before the fix
        out = subprocess.run([sys.executable, "-c", _INITIAL_WEIGHTS], capture_output=True,
                             text=True, check=True, timeout=300,
                             env={**os.environ, "PYTHONHASHSEED": hash_seed})
        weights.append(out.stdout.strip().splitlines()[-1])
    assert weights[0] == weights[1]


_TRAINED_WEIGHTS = """
import json, sys, torch
from pipeline.config import Params, load_params
from pipeline.rl.methods import get_method
from pipeline.rl.trial import Trial
from pipeline.rl.envs.skill_policy import FrozenSkills
from pipeline.runtime import init_ray
from pipeline.skills.model import SkillModel, model_config
torch.manual_seed(0)
raw = load_params().model_dump(mode="json")
rl = raw["rl"]
rl.update(task_steps_per_iteration=200, num_envs_per_env_runner=2)
rl["high"].update(minibatch_size=10, num_epochs=2)
rl["residual"].update(minibatch_size=50, num_epochs=2)
for section in ("sac", "reskill_sac"):
    rl[section].update(batch_size=16, hidden=[16], learning_starts=0)
params = Params.model_validate(raw)
blob = FrozenSkills(SkillModel(model_config(params.skills, 28, 4))).to_config()
init_ray(1)
weights = {}
for method in sys.argv[1:]:
    algo = get_method(method).build_config(Trial(params, "slippery_push", 0, blob)).build_algo()
    for _ in range(2):
        algo.train()
    learners = [algo.learner_group] + [g for g in [getattr(algo, "residual_learner_group", None)] if g]
    weights[method] = {k: float(sum(p.double().sum() for p in group._learner.module[k].parameters()))
                       for group in learners for k in sorted(group._learner.module.keys())}
    algo.stop()
print(json.dumps(weights))
"""


def test_a_trial_trains_the_same_weights_in_every_process():
    # Two things made a seed train differently from process to process: both levels' random
    # draws followed the order of a set of module ids (string hashes, salted per process: the
    # PPO minibatch shuffles, SAC's replay sampling and its action samples), and RLlib's replay
    # buffers draw from an unseeded generator. Two processes, two hash seeds, same weights
    # (reskill_sac: its SAC high level and its PPO residual's own learner group).
    import os
    import subprocess
    import sys

    weights = []
    for hash_seed in ("1", "2"):
        out = subprocess.run([sys.executable, "-c", _TRAINED_WEIGHTS, "reskill", "reskill_sac",
                              "sac"], capture_output=True, text=True, check=True, timeout=900,
                             env={**os.environ, "PYTHONHASHSEED": hash_seed})
        weights.append(out.stdout.strip().splitlines()[-1])
    assert weights[0] == weights[1]
