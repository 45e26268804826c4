"""The one-pass sampling connectors give the episodes RLlib's default pipelines give."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from ray.rllib.core.columns import Columns

from pipeline.config import load_params
from pipeline.rl.agents import HIGH, RESIDUAL
from pipeline.rl.envs.connectors import ActionsToEnv, ObservationsToModule
from pipeline.rl.envs.skill_policy import FrozenSkills
from pipeline.rl.methods import get_method
from pipeline.rl.trial import Trial
from pipeline.skills.model import SkillModel, model_config

COLUMNS = (Columns.ACTION_LOGP, Columns.ACTION_DIST_INPUTS)


@pytest.fixture(scope="module")
def skills_blob():
    torch.manual_seed(0)
    return FrozenSkills(SkillModel(model_config(load_params().skills, 28, 4))).to_config()


def rllib_defaults(config):
    """``config`` sampling through RLlib's own default connector pipelines."""
    config = config.copy(copy_frozen=False)
    config._env_to_module_connector = None
    config._module_to_env_connector = None
    return config.env_runners(add_default_connectors_to_env_to_module_pipeline=True,
                              add_default_connectors_to_module_to_env_pipeline=True)


def sample(config, num_timesteps: int, explore: bool) -> list:
    runner = config.env_runner_cls(config=config)
    try:
        episodes = runner.sample(num_timesteps=num_timesteps, explore=explore)
        pipelines = [type(c).__name__ for p in (runner._env_to_module, runner._module_to_env)
                     for c in p.connectors]
    finally:
        runner.stop()
    return episodes, pipelines


def single_agent(episode):
    agents = getattr(episode, "agent_episodes", None)
    return agents.items() if agents is not None else [(None, episode)]


# reskill: two agents acting in turn, raw actions; ppo: one agent, clipped actions; reskill_sac:
# a SAC level's unsquashed actions beside the PPO residual's raw ones; hac: two SAC levels
@pytest.mark.parametrize("method, explore", [
    ("reskill", True), ("reskill", False), ("ppo", True), ("ppo", False), ("reskill_sac", True),
    ("sac", True), ("hac", True),
])
def test_one_pass_connectors_sample_the_episodes_of_rllibs_pipelines(skills_blob, method, explore):
    params = load_params()
    config = get_method(method).build_config(Trial(params, "slippery_push", 0, skills_blob))
    # past an episode's end, so that sub-envs reset mid-sample
    steps = (params.envs.slippery_push.max_episode_steps * 11 // 10 + 14) * \
        params.rl.num_envs_per_env_runner
    ours, our_pipelines = sample(config, steps, explore)
    theirs, their_pipelines = sample(rllib_defaults(config), steps, explore)
    assert our_pipelines == ["ObservationsToModule", "ActionsToEnv"]
    assert "GetActions" in their_pipelines
    assert len(ours) == len(theirs) > params.rl.num_envs_per_env_runner
    for mine, reference in zip(ours, theirs):
        assert mine.env_steps() == reference.env_steps()
        pairs = list(zip(single_agent(mine), single_agent(reference)))
        assert pairs
        for (agent, a), (_, b) in pairs:
            np.testing.assert_array_equal(a.get_observations(), b.get_observations(), agent)
            np.testing.assert_array_equal(a.get_actions(), b.get_actions(), agent)
            np.testing.assert_array_equal(a.get_rewards(), b.get_rewards(), agent)
            for column in COLUMNS:
                np.testing.assert_array_equal(a.get_extra_model_outputs(column),
                                              b.get_extra_model_outputs(column), column)
    if method == "reskill":
        assert {agent for e in ours for agent, _ in single_agent(e)} == {HIGH, RESIDUAL}


def test_one_pass_connectors_refuse_a_stateful_module():
    class Recurrent:
        def is_stateful(self):
            return True

    with pytest.raises(ValueError, match="stateless modules only"):
        ObservationsToModule()(rl_module=Recurrent(), batch={}, episodes=[])


def test_actions_to_env_clips_what_the_env_gets_and_keeps_the_sampled_action():
    import gymnasium as gym
    from ray.rllib.env.single_agent_episode import SingleAgentEpisode

    space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    connector = ActionsToEnv(input_action_space=space, normalize_actions=False, clip_actions=True)

    class Module:
        def get_exploration_action_dist_cls(self):
            from ray.rllib.core.distribution.torch.torch_distribution import TorchDiagGaussian
            return TorchDiagGaussian

    inputs = torch.tensor([[3.0, -3.0, -20.0, -20.0]])  # mean (3, -3), std ~0
    out = connector(rl_module=Module(), batch={Columns.ACTION_DIST_INPUTS: inputs},
                    episodes=[SingleAgentEpisode()], explore=True)
    np.testing.assert_allclose(out[Columns.ACTIONS], [[3.0, -3.0]], atol=1e-6)
    np.testing.assert_array_equal(out[Columns.ACTIONS_FOR_ENV], [[1.0, -1.0]])
