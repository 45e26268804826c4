"""HAC (``hac``): the subgoal space, the two-level env, the low level's test-mode exploration, the
relabelled transitions of a sampled episode, and the method through the sweep."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.config import load_params
from pipeline.rl.algorithms.hac import HIGH, LOW, DETERMINISTIC_LOG_STD
from pipeline.rl.methods import get_method
from pipeline.rl.trial import Trial
from tests.test_rl_methods import (  # noqa: F401
    TASK,
    assert_q_is_one_relu_mlp_on_state_and_action,
    mlflow_store,
    run_tiny_sweep,
    skills_blob,
    skills_file,
    tiny,
)

torch.set_num_threads(1)


def hac_params(**changes):
    base = load_params()
    own = dict(base.rl.hac.model_dump(), batch_size=16, hidden=[16], learning_starts=0, **changes)
    return tiny(base, ["hac"], [0], hac=own)


@pytest.fixture
def env(skills_blob):  # noqa: F811
    from pipeline.rl.algorithms.hac import HACEnv

    config = get_method("hac").env_config(Trial(hac_params(), TASK, 0, skills_blob))
    return HACEnv({**config, "subgoal_test_rate": 1.0})  # every attempt a test


def test_evaluation_tests_no_subgoal(skills_blob):  # noqa: F811
    method = get_method("hac")
    env = method.make_env(method.env_config(
        Trial(hac_params(subgoal_test_rate=1.0), TASK, 0, skills_blob)))
    env.reset(seed=0)
    obs, *_ = env.step({HIGH: np.zeros(6, np.float32)})
    assert env.test_rate == 0.0 and obs[LOW][-1] == 0.0


def test_the_subgoal_box_maps_actions_both_ways_and_reaches_within_the_threshold(env):
    space = env.space
    u = np.array([0.5, -1.0, 0.2, 0.0, 1.0, -0.3], np.float32)
    subgoal = space.from_action(u)
    np.testing.assert_allclose(space.to_action(subgoal), u, atol=1e-6)
    np.testing.assert_allclose(space.to_action(space.centre + 5 * space.half_range), 1.0)
    near = subgoal + np.array([0.03, 0, 0, 0, 0.03, 0], np.float32)
    assert space.reached(near, subgoal)
    assert not space.reached(subgoal + np.array([0, 0, 0, 0.06, 0, 0], np.float32), subgoal)
    assert not space.reached(subgoal + np.array([0.06, 0, 0, 0, 0, 0], np.float32), subgoal)


def test_an_attempt_ends_at_its_subgoal_or_after_h_steps(env):
    obs, infos = env.reset(seed=4)
    assert set(obs) == {HIGH}
    here = infos[HIGH]["achieved"]
    # a subgoal where the gripper and the block already are: reached after one still step
    obs, rewards, *_, infos = env.step({HIGH: env.space.to_action(here)})
    assert set(obs) == {LOW} and obs[LOW][-1] == 1.0  # every attempt a test here
    obs, rewards, *_, infos = env.step({LOW: np.zeros(4, np.float32)})
    assert set(obs) == {HIGH} and rewards[LOW] == 0.0
    assert infos[HIGH]["tested"] and not infos[HIGH]["missed"]
    assert infos[HIGH]["object_path"].shape == (1, 3)
    # a subgoal at the box's far corner: H steps at -1, then the high level again, missed
    env.step({HIGH: np.ones(6, np.float32)})
    for step in range(env.horizon):
        obs, rewards, *_, infos = env.step({LOW: np.zeros(4, np.float32)})
        assert rewards[LOW] == -1.0
        assert set(obs) == ({HIGH} if step == env.horizon - 1 else {LOW})
    assert infos[HIGH]["missed"] and infos[HIGH]["object_path"].shape == (env.horizon, 3)
    np.testing.assert_allclose(obs[HIGH], env._state())


def test_the_low_levels_test_flag_changes_only_its_exploration(env):
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from pipeline.rl.algorithms.hac import HACLowModule

    module = RLModuleSpec(module_class=HACLowModule, observation_space=env.observation_spaces[LOW],
                          action_space=env.action_spaces[LOW],
                          model_config={"fcnet_hiddens": [16], "fcnet_activation": "relu",
                                        "head_fcnet_hiddens": [], "twin_q": True}).build()
    obs = torch.randn(5, env.observation_spaces[LOW].shape[0])
    obs[:, -1] = 0.0
    flagged = obs.clone()
    flagged[:2, -1] = 1.0
    with torch.no_grad():
        plain = module.forward_inference({"obs": obs})["action_dist_inputs"]
        same = module.forward_inference({"obs": flagged})["action_dist_inputs"]
        explore = module.forward_exploration({"obs": flagged})["action_dist_inputs"]
    assert torch.equal(plain, same)  # the flag's input weights are zero
    mean, log_std = explore.chunk(2, dim=-1)
    assert torch.equal(mean, plain.chunk(2, dim=-1)[0])
    assert torch.all(log_std[:2] == DETERMINISTIC_LOG_STD)
    assert torch.equal(log_std[2:], plain.chunk(2, dim=-1)[1][2:])


def test_a_sampled_episode_becomes_hindsight_transitions_per_level(skills_blob):  # noqa: F811
    from pipeline.rl.replay.hindsight import HindsightReplayBuffer
    from pipeline.runtime import init_ray

    init_ray(1)
    params = hac_params(her_goals=2, subgoal_test_rate=0.5)
    method = get_method("hac")
    algo = method.build_config(Trial(params, TASK, 0, skills_blob)).build_algo()
    try:
        buffer = algo.local_replay_buffer
        assert isinstance(buffer, HindsightReplayBuffer)
        (episode,) = algo.env_runner.sample(num_episodes=1, random_actions=True)[:1]
    finally:
        algo.stop()
    fresh = HindsightReplayBuffer(capacity=100_000)
    fresh.rng = np.random.default_rng(0)
    trial = Trial(params, TASK, 0, skills_blob)
    fresh.configure(**method.hindsight_config(trial, method.env_config(trial)))
    fresh.add([episode])

    high, low = episode.agent_episodes[HIGH], episode.agent_episodes[LOW]
    attempts, steps = len(high), len(low)
    infos = high.get_infos()
    missed = sum(bool(i["tested"] and i["missed"]) for i in infos[1:])
    assert steps == 100 and 10 <= attempts <= steps
    assert fresh.added_counts == {"high": attempts, "high_penalty": missed,
                                  "high_her": 2 * attempts, "low": steps, "low_her": 2 * steps}
    assert fresh.rings[HIGH].size == attempts * 3 + missed and fresh.rings[LOW].size == 3 * steps
    ring = fresh.rings[HIGH]._arrays
    # hindsight actions: the subgoal reached, not the one proposed
    reached = np.stack([i["achieved"] for i in infos[1:]])
    np.testing.assert_allclose(ring["actions"][:attempts], fresh.space.to_action(reached), atol=1e-6)
    np.testing.assert_allclose(ring["rewards"][:attempts], high.get_rewards())
    penalties = ring["rewards"][attempts:attempts + missed]
    assert np.all(penalties == -params.rl.hac.test_penalty)
    assert np.all(ring["terminateds"][attempts:attempts + missed])
    # hindsight goals: the goal in the observation is where the object ended an attempt
    goals = ring["obs"][attempts + missed:fresh.rings[HIGH].size, fresh.goal] * fresh.goal_std + fresh.goal_mean
    ends = reached[:, 3:]
    assert len(goals) == 2 * attempts
    assert max(np.min(np.abs(ends - g).max(-1)) for g in goals) < 1e-5
    # the low level's: the attempt's own end as goal is reached (reward 0, terminal) at its end
    low_ring = fresh.rings[LOW]._arrays
    her = slice(steps, 3 * steps)
    last_step_of_attempt = np.array([a != b for a, b in zip(
        [i["attempt"] for i in low.get_infos()[:steps]],
        [i["attempt"] for i in low.get_infos()[1:steps]] + [-1])])
    # each step's first copy has its attempt's last state as goal: reached at that last step
    first_copies = low_ring["rewards"][her][::2]
    assert np.all(first_copies[last_step_of_attempt] == 0.0)
    assert np.all(low_ring["terminateds"][her][::2][last_step_of_attempt])
    assert set(np.unique(low_ring["rewards"][:3 * steps])) <= {0.0, -1.0}
    batch = fresh.sample(32)
    assert set(batch.columns) == {HIGH, LOW} and len(batch) == 64
    assert batch.columns[LOW]["obs"].shape == (32, low.observation_space.shape[0])
    assert np.all(batch.columns[LOW]["obs"][:, -1] == 0.0)  # stored without the test flag


def test_hac_trains_both_levels_and_runs_through_the_sweep(skills_blob, skills_file, tmp_path,  # noqa: F811
                                                            mlflow_store):  # noqa: F811
    from pipeline.runtime import init_ray

    init_ray(1)
    params = hac_params(updates_per_step=0.05)
    method = get_method("hac")
    algo = method.build_config(Trial(params, TASK, 0, skills_blob)).build_algo()
    try:
        for level in (HIGH, LOW):  # HAC's critics: one MLP on [s, a] (params.rl.hac.q_network)
            assert_q_is_one_relu_mlp_on_state_and_action(
                algo.learner_group._learner.module[level], params.rl.hac.hidden)
        before = {level: [p.detach().clone() for p in algo.learner_group._learner.module[level].pi.parameters()]
                  for level in (HIGH, LOW)}
        result = algo.train()
        for level in (HIGH, LOW):
            assert result["learners"][level]["num_module_steps_trained"] > 0
            now = algo.learner_group._learner.module[level].pi.parameters()
            assert any(not torch.equal(p, q) for p, q in zip(now, before[level]))
    finally:
        algo.stop()
    records = run_tiny_sweep(params, skills_file, tmp_path)
    assert [(r["method"], r["seed"]) for r in records] == [("hac", 0)]
    assert records[0]["env_steps"] >= 400 and len(records[0]["successes"]) == 1
