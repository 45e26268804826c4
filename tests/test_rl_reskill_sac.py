"""Off-policy ReSkill (``reskill_sac``): the prior-relative SAC of the high level, the residual
trained by PPO beside it (``residual_learner: ppo``) or by the same SAC (``sac``), and the
method through the sweep."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pipeline.config import load_params
from pipeline.rl.envs.hierarchy import HIGH, RESIDUAL
from pipeline.rl.methods import get_method
from pipeline.rl.modules.sac import SquashedGaussian, prior_relative
from pipeline.rl.trial import Trial
from tests.test_rl_methods import (TASK, assert_q_is_one_relu_mlp_on_state_and_action,  # noqa: F401
                                   mlflow_store, run_tiny_sweep, skills_blob, skills_file, tiny)

# One thread, as every trial runs (rl.torch_threads): on 2 shared cores torch's thread pool made
# a tiny SAC update ~10x slower.
torch.set_num_threads(1)


def test_prior_relative_log_probs_average_to_the_kl_to_n01_over_g():
    """E[log pi(u) - log p(u)] over the policy's samples is KL(pi || N(0, I)), computed here
    independently in g = limit * tanh(x) space; a wrong Jacobian or limit would shift it."""
    torch.manual_seed(0)
    limit, n = 3.0, 200_000
    loc = torch.tensor([[0.4, -1.0, 0.1, 0.8]]).expand(n, 4)
    log_std = torch.tensor([[-1.0, -0.5, 0.0, -2.0]]).expand(n, 4)
    dist = prior_relative(limit).from_logits(torch.cat([loc, log_std], -1))
    _, relative = dist.sample_and_logp()

    x = torch.distributions.Normal(loc, log_std.exp()).sample()
    g = limit * torch.tanh(x)
    log_pi_g = (torch.distributions.Normal(loc, log_std.exp()).log_prob(x)
                - torch.log(limit * (1 - torch.tanh(x) ** 2))).sum(-1)
    log_prior_g = torch.distributions.Normal(0.0, 1.0).log_prob(g).sum(-1)
    kl = float((log_pi_g - log_prior_g).mean())
    assert float(relative.mean()) == pytest.approx(kl, abs=0.02)
    assert kl > 1.0  # far enough from the prior for the check to mean something


def test_squashed_gaussian_is_deterministic_at_its_squashed_mean():
    logits = torch.tensor([[2.0, -0.5, 0.0, 0.0]])
    action = SquashedGaussian.from_logits(logits).to_deterministic().sample()
    torch.testing.assert_close(action, torch.tanh(torch.tensor([[2.0, -0.5]])))


def test_the_residual_starts_near_zero_with_its_configured_noise():
    import gymnasium as gym

    from pipeline.rl.modules.sac import LOG_STD_INIT, HierarchySACModule

    torch.manual_seed(0)
    config = {"fcnet_hiddens": [16], "fcnet_activation": "relu", "head_fcnet_hiddens": [],
              "head_fcnet_activation": None, "twin_q": True, LOG_STD_INIT: -2.5}
    module = HierarchySACModule(observation_space=gym.spaces.Box(-1, 1, (6,)),
                                action_space=gym.spaces.Box(-1, 1, (4,)), model_config=config)
    with torch.no_grad():
        out = module.forward_inference({"obs": torch.randn(32, 6)})["action_dist_inputs"]
    mean, log_std = out.chunk(2, dim=-1)
    assert mean.abs().max() < 0.05
    torch.testing.assert_close(log_std, torch.full_like(log_std, -2.5), atol=0.05, rtol=0)


def sac_params(**changes):
    base = load_params()
    own = dict(base.rl.reskill_sac.model_dump(), batch_size=16, hidden=[16], learning_starts=0,
               **changes)
    return tiny(base, ["reskill_sac"], [0], reskill_sac=own)


def test_reskill_sac_trains_both_levels_at_its_updates_per_decision(skills_blob):  # noqa: F811
    from pipeline.rl.envs.callbacks import TASK_STEPS
    from pipeline.runtime import init_ray

    init_ray(1)
    # the gate stays below 1 in one iteration: the residual's actor must not move (burn-in)
    params = sac_params(updates_per_decision=1.0, residual_actor_from_weight=1.0,
                        residual_learner="sac")
    method = get_method("reskill_sac")
    algo = method.build_config(Trial(params, TASK, 0, skills_blob)).build_algo()
    try:
        learner_modules = algo.learner_group._learner.module
        before = {(level, part): [p.detach().clone() for p in getattr(learner_modules[level], part).parameters()]
                  for level in (HIGH, RESIDUAL) for part in ("pi", "qf")}
        result = algo.train()
        runners, learners = result["env_runners"], result["learners"]
        # whole 100-step episodes, at least task_steps_per_iteration (200) task steps
        assert runners[TASK_STEPS] == 200
        decisions = runners["num_agent_steps_sampled"][HIGH]
        assert decisions == 20
        for level in (HIGH, RESIDUAL):  # one update per decision, each on a batch per level
            assert learners[level]["num_module_steps_trained"] == 16 * decisions
        def moved(level, part):
            now = getattr(learner_modules[level], part).parameters()
            return sum(float((p.detach() - q).abs().sum()) for p, q in zip(now, before[level, part]))

        assert moved(HIGH, "pi") > 0 and moved(HIGH, "qf") > 0 and moved(RESIDUAL, "qf") > 0
        assert moved(RESIDUAL, "pi") == 0.0  # waiting for the gate
        modules = method.modules(algo)
        assert set(modules) == {HIGH, RESIDUAL}
        high = modules[HIGH]
        obs = np.zeros(high.observation_space.shape, np.float32)
        with torch.no_grad():
            out = high.forward_inference({"obs": torch.as_tensor(obs[None])})
        mean = out["action_dist_inputs"][0, :4]
        limit = params.rl.high_action_limit
        np.testing.assert_allclose(method.act(high, obs, stochastic=False),
                                   limit * torch.tanh(mean).numpy(), rtol=1e-5, atol=1e-6)
        sampled = method.act(high, obs, stochastic=True)
        assert sampled.shape == (4,) and np.all(np.abs(sampled) <= limit)
        assert math.isfinite(learners[HIGH]["alpha_value"])
    finally:
        algo.stop()


def test_both_sac_levels_q_functions_are_one_mlp_on_state_and_action(skills_blob):  # noqa: F811
    # rl.reskill_sac.q_network: concat, as flat SAC's (SAC paper, SPiRL's critic); RLlib's
    # multi-stream Q cost reskill_sac 2.15x the time per task step (docs/decisions.md#sac-q-network).
    from pipeline.runtime import init_ray

    init_ray(1)
    params = sac_params(residual_learner="sac", q_network="concat")
    algo = get_method("reskill_sac").build_config(Trial(params, TASK, 0, skills_blob)).build_algo()
    try:
        for level in (HIGH, RESIDUAL):
            assert_q_is_one_relu_mlp_on_state_and_action(algo.learner_group._learner.module[level],
                                                         hidden=[16])
    finally:
        algo.stop()


def test_reskill_sac_runs_through_the_sweep(skills_file, tmp_path, mlflow_store):  # noqa: F811
    records = run_tiny_sweep(sac_params(), skills_file, tmp_path)
    assert [(r["method"], r["seed"]) for r in records] == [("reskill_sac", 0)]
    assert records[0]["env_steps"] >= 400 and len(records[0]["successes"]) == 1
    # the residual's drift of the skills is measured at every evaluation (pipeline.rl.evaluation.drift)
    drift = records[0]["skill_drift"]
    assert drift["states"] == sac_params().rl.evaluation.drift_states > 0
    assert drift["gripper_m"] >= 0.0 and drift["object_m"] >= 0.0


def test_a_fixed_std_residual_learns_its_mean_only():
    import gymnasium as gym

    from pipeline.rl.modules.sac import FIXED_STD, LOG_STD_INIT, HierarchySACModule

    torch.manual_seed(0)
    config = {"fcnet_hiddens": [16], "fcnet_activation": "relu", "head_fcnet_hiddens": [],
              "head_fcnet_activation": None, "twin_q": True, LOG_STD_INIT: -2.5, FIXED_STD: True}
    module = HierarchySACModule(observation_space=gym.spaces.Box(-1, 1, (6,)),
                                action_space=gym.spaces.Box(-1, 1, (4,)), model_config=config)
    obs = torch.randn(32, 6)
    optimizer = torch.optim.Adam(module.pi.parameters(), lr=1e-2)
    for _ in range(5):  # a loss that would move both the mean and the log-std
        optimizer.zero_grad()
        module.forward_inference({"obs": obs})["action_dist_inputs"].sum().backward()
        optimizer.step()
    with torch.no_grad():
        mean, log_std = module.forward_inference({"obs": obs})["action_dist_inputs"].chunk(2, -1)
    assert mean.abs().max() > 0.05
    torch.testing.assert_close(log_std, torch.full_like(log_std, -2.5))


def test_spirl_acts_through_the_gaussian_prior_and_trains_through_the_sweep(  # noqa: F811
        skills_blob, skills_file, tmp_path, mlflow_store):
    base = load_params()
    own = dict(base.rl.spirl.model_dump(), batch_size=16, hidden=[16], learning_starts=0)
    params = tiny(base, ["spirl"], [0], spirl=own)
    method = get_method("spirl")
    env = method.make_env(method.env_config(Trial(params, TASK, 0, skills_blob)))
    env.reset()
    state, g = env.state.copy(), np.full(4, 0.5, np.float32)
    env.step({HIGH: g})  # no residual: the whole skill runs
    np.testing.assert_allclose(env.z, env.skills.gaussian_prior_inverse(g, state), rtol=1e-6)
    assert not np.allclose(env.z, env.skills.prior_inverse(g, state), atol=1e-3)
    records = run_tiny_sweep(params, skills_file, tmp_path)
    assert [(r["method"], r["seed"]) for r in records] == [("spirl", 0)]
    assert records[0]["env_steps"] >= 400 and len(records[0]["successes"]) == 1
    assert "skill_drift" not in records[0]  # no residual: no drift to measure


def _same(expected, got) -> bool:
    """Equal values of the same types, numpy arrays with the same dtype and shape, and an
    ``InfiniteLookbackBuffer`` with every attribute the same (data, lookback, space, ...)."""
    from ray.rllib.env.utils.infinite_lookback_buffer import InfiniteLookbackBuffer

    if type(expected) is not type(got):
        return False
    if isinstance(expected, np.ndarray):
        return (expected.dtype, expected.shape) == (got.dtype, got.shape) and \
            np.array_equal(expected, got)
    if isinstance(expected, InfiniteLookbackBuffer):
        return _same(vars(expected), vars(got))
    if isinstance(expected, (list, tuple)):
        return len(expected) == len(got) and all(map(_same, expected, got))
    if isinstance(expected, dict):
        return list(expected) == list(got) and all(_same(expected[k], got[k]) for k in expected)
    return expected == got


def test_the_two_level_buffer_samples_rllibs_episodes_and_metrics(skills_blob):  # noqa: F811
    """reskill_sac's buffer (SortedModuleReplayBuffer: pipeline.rl.replay.episodes's
    FastMultiAgentEpisodeReplayBuffer) returns, for SAC's request, RLlib's own one-step episodes,
    slot by slot, and RLlib's sample metrics, from a real env runner's episodes; any other
    request is RLlib's own code."""
    import tree
    from ray.rllib.env.single_agent_episode import SingleAgentEpisode
    from ray.rllib.utils.replay_buffers.multi_agent_episode_buffer import (
        MultiAgentEpisodeReplayBuffer,
    )

    from pipeline.rl.envs.runners import ReSkillEnvRunner
    from pipeline.rl.replay.episodes import FastMultiAgentEpisodeReplayBuffer
    from pipeline.rl.replay.episodes import SortedModuleReplayBuffer

    runner = ReSkillEnvRunner(config=get_method("reskill_sac").build_config(Trial(sac_params(), TASK, 0, skills_blob)))
    try:
        stored = runner.sample(num_episodes=4, random_actions=True)
    finally:
        runner.stop()
    assert len(stored) == 4 and all(e.is_numpy and e.is_truncated for e in stored)
    # The task's reward is 0 until success: a distinct reward in every stored transition makes
    # a reward taken from the wrong step show. And one episode ends in a termination, as if
    # the task had been solved at its last step, so that both done flags are drawn.
    rewards = np.random.default_rng(1)
    for episode in stored:
        for agent_episode in episode.agent_episodes.values():
            agent_episode.rewards.data[:] = rewards.standard_normal(len(agent_episode.rewards))
    ended = stored[0]
    ended.is_terminated, ended.is_truncated = True, False
    for agent_episode in ended.agent_episodes.values():
        agent_episode.is_terminated, agent_episode.is_truncated = True, False

    def filled(cls):
        buffer = cls(capacity=10_000)
        buffer.add(stored[:2])
        buffer.add(stored[2:])
        buffer.rng = np.random.default_rng(3)
        return buffer

    def metrics(buffer):
        return tree.map_structure(float, buffer.get_metrics())

    theirs, ours = filled(MultiAgentEpisodeReplayBuffer), filled(SortedModuleReplayBuffer)
    assert isinstance(ours, FastMultiAgentEpisodeReplayBuffer)
    # what SAC's training_step passes (RLlib 2.60, DQN's new-stack training step, n_step 1)
    request = {"num_items": 64, "n_step": 1, "gamma": 0.99, "batch_length_T": 0, "lookback": 0,
               "min_batch_length_T": 0, "beta": None, "sample_episodes": True}
    flags = set()
    for _ in range(4):  # consecutive batches: the generator advances the same way
        expected = theirs.sample(**request, modules_to_sample=sorted([HIGH, RESIDUAL]))
        got = ours.sample(**request)
        assert len(got) == len(expected) == 2 * 64
        for a, b in zip(expected, got):
            for slot in SingleAgentEpisode.__slots__:
                assert _same(getattr(a, slot), getattr(b, slot)), (slot, getattr(a, slot),
                                                                   getattr(b, slot))
            flags.add((a.module_id, a.is_terminated, a.is_truncated))
        assert [e.module_id for e in got] == [HIGH] * 64 + [RESIDUAL] * 64
        np.testing.assert_equal(metrics(ours), metrics(theirs))
    ends = ((False, False), (True, False), (False, True))  # mid-episode, terminated, truncated
    assert {(m, *end) for m in (HIGH, RESIDUAL) for end in ends} <= flags
    assert ours.sampled_timesteps == theirs.sampled_timesteps
    assert dict(ours.sampled_timesteps_per_module) == dict(theirs.sampled_timesteps_per_module)

    # another request (n_step 2, with infos): RLlib's own code, the same draws
    other = {**request, "n_step": 2, "include_infos": True}
    expected = theirs.sample(**other, modules_to_sample=sorted([HIGH, RESIDUAL]))
    got = ours.sample(**other)
    assert [(e.id_, e.t_started, list(e.get_rewards()), e.get_infos()) for e in expected] == \
        [(e.id_, e.t_started, list(e.get_rewards()), e.get_infos()) for e in got]
    np.testing.assert_equal(metrics(ours), metrics(theirs))


# -- the PPO residual beside the SAC high level (residual_learner: ppo) ---------------------------


def ppo_params(**changes):
    """``sac_params`` with the PPO residual, and the gate half open from the first step (the raw
    logistic at its centre, 0): the residual's corrections reach the task at once."""
    base = load_params()
    own = dict(base.rl.reskill_sac.model_dump(), batch_size=16, hidden=[16], learning_starts=0,
               residual_learner="ppo", **changes)
    return tiny(base, ["reskill_sac"], [0], reskill_sac=own,
                gate={"centre": 0.0, "growth": 1e-3, "from_zero": False})


def _state(module) -> dict:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def _moved(now: dict, before: dict) -> float:
    return sum(float((now[k] - before[k]).abs().sum()) for k in before)


def _equal(a: dict, b: dict) -> bool:
    """Same keys, and equal tensors (or arrays, or other values) under each."""
    def same(x, y):
        if isinstance(x, torch.Tensor) or isinstance(x, np.ndarray):
            return type(x) is type(y) and torch.equal(torch.as_tensor(x), torch.as_tensor(y))
        return x == y

    return list(a) == list(b) and all(same(a[k], b[k]) for k in a)


def test_a_ppo_residual_trains_beside_the_sac_high_level(skills_blob):  # noqa: F811
    """One real iteration: SAC updates the high level, one PPO update with reskill's residual
    module and settings updates the residual; the SAC learner and the replay buffer know
    nothing of the residual; the residual's PPO stats are in the results as the sweep reads
    them; the env runners act with both levels' new weights."""
    from pipeline.rl.algorithms.ppo import loss_settings as _loss_settings, module_spec
    from pipeline.rl.methods.reskill import build_ppo_config
    from pipeline.rl.learners.ppo import TwoRatePPOLearner
    from pipeline.rl.modules.ppo import GaussianPolicyModule
    from pipeline.rl.sweep.run import _flat_metrics
    from pipeline.runtime import init_ray

    init_ray(1)
    params = ppo_params()
    method = get_method("reskill_sac")
    config = method.build_config(Trial(params, TASK, 0, skills_blob))
    # the residual's PPO settings are reskill's (build_ppo_config applies them per module)
    reskill = build_ppo_config(Trial(params, TASK, 0, skills_blob), get_method("reskill"))
    ours, theirs = (c.get_config_for_module(RESIDUAL) for c in (config.residual_ppo, reskill))
    for key in (*_loss_settings(params.rl.residual), "learner_config_dict", "use_kl_loss",
                "use_critic", "use_gae", "grad_clip", "grad_clip_by", "shuffle_batch_per_epoch"):
        assert getattr(ours, key) == getattr(theirs, key), key
    assert ours.learner_class is theirs.learner_class is TwoRatePPOLearner

    algo = config.build_algo()
    try:
        sac_learner = algo.learner_group._learner
        ppo_learner = algo.residual_learner_group._learner
        # SAC neither holds nor optimises the residual
        assert list(sac_learner.module.keys()) == [HIGH]
        assert all(name.startswith(f"{HIGH}_") for name in
                   sac_learner.get_state(components="optimizer")["optimizer"])
        assert list(ppo_learner.module.keys()) == [RESIDUAL]
        residual = ppo_learner.module[RESIDUAL]
        assert type(residual) is GaussianPolicyModule
        expected = module_spec(params.rl.residual).model_config  # (+ RLlib's PPO defaults)
        assert {key: residual.model_config[key] for key in expected} == expected

        high_before = {part: _state(getattr(sac_learner.module[HIGH], part))
                       for part in ("pi", "qf")}
        residual_before = _state(residual)
        result = algo.train()
        learners = result["learners"]
        assert result["residual_weight"] > 0.4
        for part in ("pi", "qf"):
            assert _moved(_state(getattr(sac_learner.module[HIGH], part)), high_before[part]) > 0
        assert _moved(_state(residual), residual_before) > 0
        decisions = result["env_runners"]["num_agent_steps_sampled"][HIGH]
        assert learners[HIGH]["num_module_steps_trained"] == 16 * decisions  # SAC, as before
        # PPO's stats of the residual, as the sweep logs them per level (MLflow)
        metrics = _flat_metrics(result, [HIGH, RESIDUAL], 0.0)
        for key in ("policy_loss", "vf_loss", "vf_explained_var", "entropy", "curr_kl_coeff",
                    "vf_explained_var_before_update", "advantage_std"):
            assert math.isfinite(metrics[f"{RESIDUAL}/{key}"]), key

        # the buffer holds and samples the high level's transitions only
        buffer = algo.local_replay_buffer
        assert buffer.episodes and all(list(e.agent_episodes) == [HIGH] for e in buffer.episodes)
        assert buffer.added == []  # every sampled episode went to the PPO update
        sampled = buffer.sample(num_items=8, n_step=1, gamma=0.99, batch_length_T=0, lookback=0,
                                min_batch_length_T=0, beta=None, sample_episodes=True)
        assert len(sampled) == 8 and {e.module_id for e in sampled} == {HIGH}

        # evaluation and export read the env runners' modules: both levels' current weights
        modules = method.modules(algo)
        assert set(modules) == {HIGH, RESIDUAL}
        assert _equal(_state(modules[RESIDUAL]), _state(residual))
        assert _equal(_state(modules[HIGH].pi), _state(sac_learner.module[HIGH].pi))
        obs = np.zeros(modules[RESIDUAL].observation_space.shape, np.float32)
        with torch.no_grad():
            mean = residual.pi(torch.as_tensor(obs[None]))[0].numpy()
        np.testing.assert_allclose(method.act(modules[RESIDUAL], obs, stochastic=False), mean,
                                   rtol=1e-5, atol=1e-7)  # as reskill: the mean, not squashed
    finally:
        algo.stop()


def _snapshot(algo) -> dict:
    """Both levels' weights (learners and env runner) and the residual's optimiser state."""
    import tree

    learner = algo.residual_learner_group._learner
    out = {"residual": _state(learner.module[RESIDUAL]),
           "high": _state(algo.learner_group._learner.module[HIGH]),
           "runner residual": _state(algo.env_runner.module[RESIDUAL]),
           "runner high": _state(algo.env_runner.module[HIGH])}
    optimiser = learner.get_state(components="optimizer")["optimizer"]
    out["residual optimiser"] = {"/".join(map(str, path)): value
                                 for path, value in tree.flatten_with_path(optimiser)}
    return out


def test_a_restored_checkpoint_has_the_same_residual_and_high_level_and_trains_on(  # noqa: F811
        skills_blob, tmp_path):
    from pipeline.runtime import init_ray

    init_ray(1)
    params = ppo_params()
    method = get_method("reskill_sac")
    algo = method.build_config(Trial(params, TASK, 0, skills_blob)).build_algo()
    try:
        algo.train()
        algo.save_to_path(tmp_path / "algorithm")
        saved = _snapshot(algo)
    finally:
        algo.stop()
    assert (tmp_path / "algorithm" / "residual_learner_group").is_dir()
    # Adam's moments of the trained residual (none before its first update)
    assert any(isinstance(v, (torch.Tensor, np.ndarray))
               for v in saved["residual optimiser"].values())
    fresh = method.build_config(Trial(params, TASK, 0, skills_blob)).build_algo()
    try:
        assert not _equal(_snapshot(fresh)["residual"], saved["residual"])  # trained vs initial
        fresh.restore_from_path(tmp_path / "algorithm")
        restored = _snapshot(fresh)
        assert list(restored) == list(saved)
        for part in saved:
            assert _equal(restored[part], saved[part]), part
        result = fresh.train()
        assert result["training_iteration"] == 2
        assert _moved(_snapshot(fresh)["residual"], saved["residual"]) > 0
        assert math.isfinite(result["learners"][RESIDUAL]["vf_loss"])
    finally:
        fresh.stop()


def test_the_residual_learner_param_refuses_a_bad_value_by_name():
    from pipeline.config import ParamsError, validate_params

    raw = load_params().model_dump(mode="json")
    raw["rl"]["reskill_sac"]["residual_learner"] = "td3"
    with pytest.raises(ParamsError) as raised:
        validate_params(raw)
    message = str(raised.value)
    assert "rl.reskill_sac.residual_learner = 'td3'" in message and "'ppo' or 'sac'" in message


def test_a_zero_alpha_lr_holds_the_high_levels_temperature_while_it_learns(skills_blob):  # noqa: F811
    """``alpha_lr: 0`` is a fixed temperature: one iteration's SAC updates move the high level's
    policy and leave its KL weight at ``high_initial_alpha``; a negative lr is refused by name."""
    from pipeline.config import ParamsError, validate_params
    from pipeline.runtime import init_ray

    raw = load_params().model_dump(mode="json")
    raw["rl"]["reskill_sac"]["alpha_lr"] = -1e-4
    with pytest.raises(ParamsError, match=r"rl\.reskill_sac\.alpha_lr = -0\.0001"):
        validate_params(raw)

    init_ray(1)
    params = ppo_params(alpha_lr=0.0, high_initial_alpha=0.3)
    algo = get_method("reskill_sac").build_config(Trial(params, TASK, 0, skills_blob)).build_algo()
    try:
        high = algo.learner_group._learner.module[HIGH]
        before = _state(high.pi)
        learners = algo.train()["learners"]
        assert learners[HIGH]["num_module_steps_trained"] > 0
        assert _moved(_state(high.pi), before) > 0
        assert learners[HIGH]["alpha_value"] == pytest.approx(0.3, rel=1e-6)
    finally:
        algo.stop()


def test_the_residual_learner_is_part_of_reskill_sacs_trials_only():
    ppo, sac = ppo_params(), sac_params(residual_learner="sac")
    with_residual = get_method("reskill_sac").trial_params(ppo, TASK)
    assert with_residual["reskill_sac"]["residual_learner"] == "ppo"
    assert with_residual["residual"] == ppo.rl.residual.model_dump(mode="json")
    assert "residual" not in get_method("reskill_sac").trial_params(sac, TASK)
    # no residual: the trials' fingerprints as before the param existed
    alone = get_method("reskill_sac_no_residual")
    assert "residual_learner" not in alone.trial_params(ppo, TASK)["reskill_sac"]
    assert alone.trial_params(ppo, TASK) == alone.trial_params(sac, TASK)


def test_the_ppo_residuals_actions_reach_the_env_as_sampled(skills_blob):  # noqa: F811
    """As reskill's (normalize_actions off): a residual da outside [-1, 1] is not clipped to it,
    while the SAC high level's u is still mapped onto +-high_action_limit."""
    from pipeline.rl.envs.callbacks import _hierarchy_envs
    from pipeline.rl.envs.runners import ReSkillEnvRunner

    params = ppo_params()
    runner = ReSkillEnvRunner(config=get_method("reskill_sac").build_config(Trial(params, TASK, 0, skills_blob)))
    try:
        with torch.no_grad():  # a residual mean of 3: RLlib's normalize_actions would give 1
            runner.module[RESIDUAL].pi[-1].bias.fill_(3.0)
        (env,) = _hierarchy_envs(runner)
        received = {HIGH: [], RESIDUAL: []}
        step = env.step

        def recording(action_dict):
            for agent, action in action_dict.items():
                received[agent].append(np.array(action))
            return step(action_dict)

        env.step = recording
        (episode,) = runner.sample(num_episodes=1)
    finally:
        runner.stop()
    residual = episode.agent_episodes[RESIDUAL].get_actions()
    np.testing.assert_array_equal(np.stack(received[RESIDUAL]), residual)
    assert residual.max() > 2.0
    high = episode.agent_episodes[HIGH].get_actions()
    assert np.abs(high).max() <= 1.0
    np.testing.assert_allclose(np.stack(received[HIGH]), params.rl.high_action_limit * high,
                               rtol=1e-5, atol=1e-6)


def test_a_high_level_only_buffer_samples_as_from_the_whole_episodes(skills_blob):  # noqa: F811
    """With the PPO residual the buffer stores each episode without the residual's agent: the
    high level's batches are RLlib's own from the whole episodes, slot by slot, and the buffer
    counts the same env steps (its capacity)."""
    from ray.rllib.env.single_agent_episode import SingleAgentEpisode
    from ray.rllib.utils.replay_buffers.multi_agent_episode_buffer import (
        MultiAgentEpisodeReplayBuffer,
    )

    from pipeline.rl.envs.runners import ReSkillEnvRunner
    from pipeline.rl.replay.episodes import SortedModuleReplayBuffer

    runner = ReSkillEnvRunner(config=get_method("reskill_sac").build_config(Trial(ppo_params(), TASK, 0, skills_blob)))
    try:
        stored = runner.sample(num_episodes=3, random_actions=True)
    finally:
        runner.stop()
    theirs = MultiAgentEpisodeReplayBuffer(capacity=10_000)
    ours = SortedModuleReplayBuffer(capacity=10_000)
    ours.keep_only({HIGH})
    theirs.add(stored)
    ours.add(stored[:1])
    ours.add(stored[1:])
    assert ours.take_added() == stored and ours.added == []  # kept whole, for the residual
    assert all(set(e.agent_episodes) == {HIGH, RESIDUAL} for e in stored)  # not changed
    assert all(list(e.agent_episodes) == [HIGH] for e in ours.episodes)
    assert ours.get_num_timesteps() == theirs.get_num_timesteps()
    theirs.rng, ours.rng = np.random.default_rng(3), np.random.default_rng(3)
    request = {"num_items": 32, "n_step": 1, "gamma": 0.99, "batch_length_T": 0, "lookback": 0,
               "min_batch_length_T": 0, "beta": None, "sample_episodes": True}
    for _ in range(3):
        expected = theirs.sample(**request, modules_to_sample=[HIGH])
        got = ours.sample(**request)
        assert len(got) == len(expected) == 32
        for a, b in zip(expected, got):
            for slot in SingleAgentEpisode.__slots__:
                assert _same(getattr(a, slot), getattr(b, slot)), slot
