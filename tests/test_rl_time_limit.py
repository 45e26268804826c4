"""``rl.time_limit``: the episode's time limit as a truncation (bootstrapped, the default) or as
the task's end (terminal, with the time left in the inputs), for the hierarchy and the flat
envs alike, and in the episodes RLlib samples."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import load_params
from pipeline.rl.envs.hierarchy import HIGH, RESIDUAL
from pipeline.rl.methods import get_method
from pipeline.rl.trial import Trial
from tests.test_rl_methods import TASK, skills_blob, skills_file  # noqa: F401  (fixtures)


def with_time_limit(time_limit: str, time_aware: bool = True):
    raw = load_params().model_dump(mode="json")
    raw["rl"].update(time_limit=time_limit, time_aware=time_aware)
    return type(load_params()).model_validate(raw)


def episode_end(env, hierarchical: bool):
    """(terminated, truncated, task steps) of one episode of zero actions."""
    obs, _ = env.reset(seed=3)
    steps = 0
    while True:
        if hierarchical:
            acting = HIGH if HIGH in obs else RESIDUAL
            obs, _, terminated, truncated, _ = env.step({acting: np.zeros(4, np.float32)})
            steps += acting == RESIDUAL
            if terminated["__all__"] or truncated["__all__"]:
                return terminated["__all__"], truncated["__all__"], steps
        else:
            obs, _, terminated, truncated, _ = env.step(np.zeros(4, np.float32))
            steps += 1
            if terminated or truncated:
                return terminated, truncated, steps


@pytest.mark.parametrize("method", ["reskill", "ppo"])
@pytest.mark.parametrize("time_limit", ["bootstrap", "terminal"])
def test_the_time_limit_ends_the_episode_as_the_param_says(skills_blob, method, time_limit):
    params = with_time_limit(time_limit)
    m = get_method(method)
    env = m.make_env(m.env_config(Trial(params, TASK, 0, skills_blob)))
    terminated, truncated, steps = episode_end(env, hierarchical=method == "reskill")
    assert steps == params.envs.slippery_push.max_episode_steps  # the limit, either way
    assert (terminated, truncated) == ((True, False) if time_limit == "terminal" else (False, True))


def test_rllibs_sampled_episodes_end_terminated_with_a_terminal_time_limit(skills_blob):
    from tests.test_rl_methods import tiny
    from pipeline.runtime import init_ray

    init_ray(1)
    params = tiny(with_time_limit("terminal"), ["reskill"], [0])
    algo = get_method("reskill").build_config(Trial(params, TASK, 0, skills_blob)).build_algo()
    try:
        episodes = algo.env_runner.sample(num_episodes=1, random_actions=True)
        done = [e for e in episodes if e.is_done]
        assert done and all(e.is_terminated and not e.is_truncated for e in done)
    finally:
        algo.stop()


def test_a_terminal_time_limit_without_the_time_in_the_inputs_is_refused():
    with pytest.raises(ValueError, match=r"rl.time_limit = 'terminal': terminal needs "
                                         r"rl.time_aware: true"):
        with_time_limit("terminal", time_aware=False)
