"""Scripted controllers: registry, action contract, success thresholds on seeded samples."""

from __future__ import annotations

import json

import numpy as np
import pytest

import pipeline.envs as E
from pipeline.controllers import APPLIES_TO, CONTROLLERS, make_controller
from pipeline.controllers.evaluate import evaluate, wilson_interval
from pipeline.envs.layout import BLOCK_LAYOUT


def test_registry():
    assert set(CONTROLLERS) == {"push", "pick_and_place", "hook"} == set(APPLIES_TO)
    for name, env_ids in APPLIES_TO.items():
        assert set(env_ids) <= set(E.ENV_IDS)
        assert env_ids[0] in E.COLLECTION_ENV_IDS
        assert isinstance(make_controller(name), CONTROLLERS[name])
    with pytest.raises(ValueError, match=r"'grasp'.*push, pick_and_place, hook"):
        make_controller("grasp")


def test_bad_observation_is_rejected():
    with pytest.raises(ValueError, match=r"\(43,\)"):
        make_controller("hook")(np.zeros(28))


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_actions_are_bounded(name):
    env = E.make_env(APPLIES_TO[name][0])
    ctrl = make_controller(name)
    obs, _ = env.reset(seed=5)
    ctrl.reset()
    for _ in range(30):
        action = ctrl(obs)
        assert action.shape == (4,) and np.all(np.abs(action) <= 1.0)
        obs, *_ = env.step(action)


# Measured with 200+ episodes in docs/envs.md; here smaller seeded samples.
@pytest.mark.parametrize(
    "env_id, name, episodes, at_least",
    [
        ("ReSkill/BlockCollect-v0", "push", 30, 0.9),
        ("ReSkill/BlockCollect-v0", "pick_and_place", 30, 0.9),
        ("ReSkill/HookCollect-v0", "hook", 15, 0.8),
    ],
)
def test_good_on_collection_envs(env_id, name, episodes, at_least):
    assert evaluate(env_id, name, episodes, seed=0)["success_rate"] >= at_least


@pytest.mark.parametrize(
    "env_id, name, episodes",
    [
        ("ReSkill/SlipperyPush-v0", "push", 40),
        ("ReSkill/TableCleanup-v0", "pick_and_place", 20),
        ("ReSkill/PyramidStack-v0", "pick_and_place", 10),
        ("ReSkill/ComplexHook-v0", "hook", 15),
    ],
)
def test_sub_optimal_on_downstream_tasks(env_id, name, episodes):
    assert evaluate(env_id, name, episodes, seed=0)["success_rate"] <= 0.6


def test_pick_and_place_never_lifts_above_3cm():
    env = E.make_env("ReSkill/PyramidStack-v0")
    ctrl = make_controller("pick_and_place")
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        ctrl.reset()
        rest = obs[BLOCK_LAYOUT["object_pos"]][2]
        for _ in range(50):
            obs, *_ = env.step(ctrl(obs))
            assert obs[BLOCK_LAYOUT["object_pos"]][2] - rest <= 0.03 + 0.003


def test_a_higher_carry_stacks_the_pyramid_and_a_wrong_constant_is_refused(capsys):
    """The 3 cm cap is what keeps pick_and_place off PyramidStack (docs/decisions.md#carry-height)."""
    from stages.controllers import main

    args = ["--env", "ReSkill/PyramidStack-v0", "--controller", "pick_and_place", "--episodes", "5"]
    assert main([*args, "--constant", "max_lift=0.09"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["constants"] == {"max_lift": 0.09} and result["success_rate"] >= 0.8
    assert main([*args, "--constant", "lift=0.09"]) == 2
    assert "not all are constants of controller 'pick_and_place'" in capsys.readouterr().err


def test_evaluate_command(capsys):
    from stages.controllers import main

    assert main(["--env", "ReSkill/BlockCollect-v0", "--controller", "push", "--episodes", "2"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["episodes"] == 2 and 0 <= result["success_rate"] <= 1
    assert main(["--env", "ReSkill/BlockCollect-v0", "--controller", "nope", "--episodes", "1"]) == 2
    low, high = wilson_interval(5, 10)
    assert low < 0.5 < high
