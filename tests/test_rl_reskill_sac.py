"""Off-policy ReSkill (``reskill_sac``): the prior-relative SAC of the high level, both levels
trained by RLlib's SAC on the hierarchy, and the method through the sweep."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pipeline.config import load_params
from pipeline.rl.hierarchy import HIGH, RESIDUAL
from pipeline.rl.methods import get_method
from pipeline.rl.sac_modules import SquashedGaussian, prior_relative
from tests.test_rl_methods import TASK, mlflow_store, run_tiny_sweep, skills_blob, skills_file, tiny  # noqa: F401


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

    from pipeline.rl.sac_modules import LOG_STD_INIT, HierarchySACModule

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
    from pipeline.rl.callbacks import TASK_STEPS
    from pipeline.runtime import init_ray

    init_ray(1)
    # the gate stays below 1 in one iteration: the residual's actor must not move (burn-in)
    params = sac_params(updates_per_decision=1.0, residual_actor_from_weight=1.0)
    method = get_method("reskill_sac")
    algo = method.build_config(params, TASK, 0, skills_blob).build_algo()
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


def test_reskill_sac_runs_through_the_sweep(skills_file, tmp_path, mlflow_store):  # noqa: F811
    records = run_tiny_sweep(sac_params(), skills_file, tmp_path)
    assert [(r["method"], r["seed"]) for r in records] == [("reskill_sac", 0)]
    assert records[0]["env_steps"] >= 400 and len(records[0]["successes"]) == 1


def test_a_fixed_std_residual_learns_its_mean_only():
    import gymnasium as gym

    from pipeline.rl.sac_modules import FIXED_STD, LOG_STD_INIT, HierarchySACModule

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
    env = method.make_env(method.env_config(params, TASK, 0, skills_blob))
    env.reset()
    state, g = env.state.copy(), np.full(4, 0.5, np.float32)
    env.step({HIGH: g})  # no residual: the whole skill runs
    np.testing.assert_allclose(env.z, env.skills.gaussian_prior_inverse(g, state), rtol=1e-6)
    assert not np.allclose(env.z, env.skills.prior_inverse(g, state), atol=1e-3)
    records = run_tiny_sweep(params, skills_file, tmp_path)
    assert [(r["method"], r["seed"]) for r in records] == [("spirl", 0)]
    assert records[0]["env_steps"] >= 400 and len(records[0]["successes"]) == 1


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
    """reskill_sac's buffer (SortedModuleReplayBuffer: pipeline.rl.replay's
    FastMultiAgentEpisodeReplayBuffer) returns, for SAC's request, RLlib's own one-step episodes,
    slot by slot, and RLlib's sample metrics, from a real env runner's episodes; any other
    request is RLlib's own code."""
    import tree
    from ray.rllib.env.single_agent_episode import SingleAgentEpisode
    from ray.rllib.utils.replay_buffers.multi_agent_episode_buffer import (
        MultiAgentEpisodeReplayBuffer,
    )

    from pipeline.rl.env_runner import ReSkillEnvRunner
    from pipeline.rl.replay import FastMultiAgentEpisodeReplayBuffer
    from pipeline.rl.sac_modules import SortedModuleReplayBuffer

    runner = ReSkillEnvRunner(config=get_method("reskill_sac").build_config(
        sac_params(), TASK, 0, skills_blob))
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
