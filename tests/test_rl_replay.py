"""The flat SAC methods' replay buffer samples exactly what RLlib's samples, faster, and their
learner's fast update path trains the weights RLlib's code trains."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from ray.rllib.env.single_agent_episode import SingleAgentEpisode
from ray.rllib.utils.replay_buffers.episode_replay_buffer import EpisodeReplayBuffer

from pipeline.rl.replay.episodes import FastEpisodeReplayBuffer, one_step_train_batch
from pipeline.rl.trial import Trial
from tests.test_rl_methods import skills_blob, skills_file  # noqa: F401  (fixtures)


def episodes(count: int = 12, length: int = 9) -> list[SingleAgentEpisode]:
    rng = np.random.default_rng(0)
    spaces = {"observation_space": gym.spaces.Box(-np.inf, np.inf, (5,), np.float32),
              "action_space": gym.spaces.Box(-1.0, 1.0, (2,), np.float32)}
    made = []
    for e in range(count):
        episode = SingleAgentEpisode(**spaces)
        episode.add_env_reset(observation=rng.standard_normal(5).astype(np.float32),
                              infos={"t": 0})
        for t in range(length + e % 4):  # lengths differ: steps near the end are drawn too
            last = t == length + e % 4 - 1
            episode.add_env_step(observation=rng.standard_normal(5).astype(np.float32),
                                 action=rng.uniform(-1, 1, 2).astype(np.float32),
                                 reward=float(rng.standard_normal()), infos={"t": t + 1},
                                 terminated=last and e % 2 == 0, truncated=last and e % 2 == 1,
                                 extra_model_outputs={"action_logp": np.float32(-t)})
        made.append(episode.to_numpy())
    return made


def buffer(cls, stored):
    made = cls(capacity=10_000)
    made.add([episode for episode in stored])
    made.rng = np.random.default_rng(3)
    return made


def test_the_fast_buffer_samples_rllibs_transitions_and_metrics():
    stored = episodes()
    theirs, ours = buffer(EpisodeReplayBuffer, stored), buffer(FastEpisodeReplayBuffer, stored)
    done = []
    for _ in range(3):  # consecutive batches: the generator advances the same way
        request = {"num_items": 80, "n_step": 1, "gamma": 0.9, "sample_episodes": True}
        expected, got = theirs.sample(**request), ours.sample(**request)
        assert len(got) == len(expected) == 80
        for a, b in zip(expected, got):
            assert (a.id_, a.t_started, len(a)) == (b.id_, b.t_started, len(b))
            for name in ("get_observations", "get_actions", "get_rewards", "get_infos"):
                left, right = getattr(a, name)(), getattr(b, name)()
                if name == "get_infos":
                    assert left == right
                else:
                    np.testing.assert_array_equal(np.asarray(left), np.asarray(right))
            assert (a.is_terminated, a.is_truncated) == (b.is_terminated, b.is_truncated)
            assert set(a.extra_model_outputs) == set(b.extra_model_outputs) == {"n_step", "weights"}
            for key in ("n_step", "weights"):
                np.testing.assert_array_equal(a.extra_model_outputs[key].data,
                                              b.extra_model_outputs[key].data)
        done += [(e.is_terminated, e.is_truncated) for e in got]
    assert (True, False) in done and (False, True) in done  # both kinds of episode end drawn
    assert ours.sampled_timesteps == theirs.sampled_timesteps == 240
    assert ours.get_metrics() == theirs.get_metrics()


def test_other_requests_take_rllibs_own_path():
    stored = episodes()
    theirs, ours = buffer(EpisodeReplayBuffer, stored), buffer(FastEpisodeReplayBuffer, stored)
    request = {"num_items": 20, "n_step": 3, "gamma": 0.9, "sample_episodes": True}
    expected, got = theirs.sample(**request), ours.sample(**request)
    assert [(e.id_, e.t_started, float(e.get_rewards()[0])) for e in expected] == \
        [(e.id_, e.t_started, float(e.get_rewards()[0])) for e in got]


def _trained_weights(method_name: str, params, skills_blob, monkeypatch,
                     rllib_path: bool) -> tuple[dict, int]:
    """Every module's weights (the learners' modules: targets included) after three seeded
    iterations of ``method_name`` on the real task, with the SAC learner's fast train batch or
    (``rllib_path``) RLlib's learner connector; and how many batches the fast path made."""
    import pipeline.rl.learners.sac as sac_modules
    from pipeline.rl.methods import get_method
    from pipeline.runtime import init_ray
    from tests.test_rl_methods import TASK

    made = []

    def counted(learner, training_data):
        batch = None if rllib_path else one_step_train_batch(learner, training_data)
        made.append(batch is not None)
        return batch

    monkeypatch.setattr(sac_modules, "one_step_train_batch", counted)
    init_ray(1)
    algo = get_method(method_name).build_config(Trial(params, TASK, 0, skills_blob)).build_algo()
    try:
        for _ in range(3):
            algo.train()
        groups = [algo.learner_group] + [algo.residual_learner_group]
        weights = {}
        for group in [g for g in groups if g is not None]:  # a LearnerGroup is falsy
            for module_id in group._learner.module.keys():
                for name, tensor in group._learner.module[module_id].state_dict().items():
                    weights[f"{module_id}.{name}"] = tensor.detach().clone()
    finally:
        algo.stop()
    return weights, sum(made)


@pytest.mark.parametrize("residual_learner", ["ppo", "sac"])
def test_reskill_sacs_fast_train_batch_trains_rllibs_weights_bit_for_bit(
        skills_blob, monkeypatch, residual_learner):
    from tests.test_rl_reskill_sac import sac_params

    params = sac_params(residual_learner=residual_learner)
    ours, fast = _trained_weights("reskill_sac", params, skills_blob, monkeypatch, False)
    monkeypatch.undo()
    theirs, rllib = _trained_weights("reskill_sac", params, skills_blob, monkeypatch, True)
    assert fast > 0 and rllib == 0
    assert set(ours) == set(theirs) and any(".target" in name for name in ours)
    assert any(name.startswith("residual.") for name in ours)
    for name in ours:
        assert torch.equal(ours[name], theirs[name]), name


def _trained_sac_weights(skills_blob, monkeypatch, rllib_path: bool) -> tuple[dict, int]:
    """Flat SAC's weights (module and targets) after three seeded iterations on the real task,
    with the learner's fast per-update path or (``rllib_path``) RLlib's own code for each of its
    three pieces; and how many train batches the fast path made."""
    from ray.rllib.algorithms.sac.torch.sac_torch_learner import SACTorchLearner

    import pipeline.rl.learners.sac as sac_modules
    from pipeline.config import load_params
    from pipeline.rl.evaluation.evaluate import SINGLE_AGENT
    from pipeline.rl.methods import get_method
    from pipeline.runtime import init_ray
    from tests.test_rl_methods import TASK, tiny

    made = []

    def counted(learner, training_data):
        batch = one_step_train_batch(learner, training_data)
        made.append(batch is not None)
        return batch

    monkeypatch.setattr(sac_modules, "one_step_train_batch", counted)
    if rllib_path:
        for name in ("_make_batch_if_necessary", "apply_gradients", "after_gradient_based_update"):
            monkeypatch.setattr(sac_modules.FiniteSACLearner, name, getattr(SACTorchLearner, name))
    init_ray(1)
    sac = {"batch_size": 32, "hidden": [16], "learning_starts": 100, "updates_per_step": 0.25}
    params = tiny(load_params(), ["sac"], [0], env_steps=600,
                  sac=dict(load_params().rl.sac.model_dump(), **sac))
    method = get_method("sac")
    algo = method.build_config(Trial(params, TASK, 0, skills_blob)).build_algo()
    try:
        for _ in range(3):
            algo.train()
        # the learner's module: the env runners' copy holds no target networks
        module = algo.learner_group._learner.module[SINGLE_AGENT]
        weights = {name: tensor.detach().clone() for name, tensor in module.state_dict().items()}
    finally:
        algo.stop()
    return weights, sum(made)


def test_flat_sacs_fast_update_path_trains_rllibs_weights_bit_for_bit(skills_blob, monkeypatch):
    ours, fast_batches = _trained_sac_weights(skills_blob, monkeypatch, rllib_path=False)
    monkeypatch.undo()
    theirs, rllib_batches = _trained_sac_weights(skills_blob, monkeypatch, rllib_path=True)
    assert fast_batches > 0 and rllib_batches == 0  # each run took the path it names
    assert set(ours) == set(theirs) and any("target" in name for name in ours)
    for name in ours:
        assert torch.equal(ours[name], theirs[name]), name
