"""The six MuJoCo Fetch environments: registry, observation layout, seeding, task variations."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pipeline.envs as E
from pipeline.config import load_params
from pipeline.envs.params import ComplexHookParams, EnvsParams, SlipperyPushParams
from pipeline.envs import objects
from pipeline.envs.layout import BLOCK_LAYOUT, HOOK_LAYOUT


@pytest.fixture(scope="module")
def envs():
    made = {env_id: E.make_env(env_id) for env_id in E.ENV_IDS}
    yield made
    for env in made.values():
        env.close()


def test_registry_and_errors():
    assert len(E.ENV_IDS) == 6 and all(i in gym.registry for i in E.ENV_IDS)
    with pytest.raises(ValueError, match=r"'ReSkill/Nope-v0'.*ReSkill/BlockCollect-v0"):
        E.make_env("ReSkill/Nope-v0")
    env = E.make_env("ReSkill/BlockCollect-v0")
    with pytest.raises(ValueError, match="shape"):
        env.reset(seed=0)
        env.step(np.zeros(3))


def test_params_yaml_matches_defaults_and_reaches_env():
    assert load_params().envs == EnvsParams()
    slow = EnvsParams(slippery_push=SlipperyPushParams(sliding_friction=0.5, max_episode_steps=7))
    env = E.make_env("ReSkill/SlipperyPush-v0", slow)
    assert np.allclose(env.unwrapped.model.geom_friction[:, 0], 0.5)
    env.reset(seed=0)
    for t in range(7):
        _, _, terminated, truncated, _ = env.step(np.zeros(4))
        assert not terminated
    assert truncated


@pytest.mark.parametrize("env_id", E.ENV_IDS)
def test_observation_layout(envs, env_id):
    env = envs[env_id]
    layout = E.layout(env_id)
    obs, info = env.reset(seed=3)
    u = env.unwrapped
    assert env.observation_space.shape == obs.shape == (layout["goal"].stop,)
    assert env.observation_space.contains(obs) and "is_success" in info
    site = lambda name: u.data.site_xpos[mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_SITE, name)]  # noqa: E731
    assert np.allclose(obs[layout["grip_pos"]], site("robot0:grip"))
    assert np.allclose(obs[layout["object_pos"]], site("object0"))
    assert np.allclose(obs[layout["object_rel_pos"]], site("object0") - site("robot0:grip"))
    assert np.allclose(obs[layout["goal"]], u.goal)
    if layout is HOOK_LAYOUT:
        assert np.allclose(obs[layout["hook_pos"]], site("hook"))
    # the object is out of the gripper's reach in the hook tasks
    reach = np.linalg.norm(obs[layout["object_rel_pos"]][:2])
    assert reach > (0.3 if layout is HOOK_LAYOUT else 0.09)


def test_layout_constants():
    assert BLOCK_LAYOUT["goal"] == slice(25, 28) and E.BLOCK_OBS_DIM == 28
    assert HOOK_LAYOUT["hook_pos"] == slice(25, 28) and HOOK_LAYOUT["goal"] == slice(40, 43)
    assert E.HOOK_OBS_DIM == 43


@pytest.mark.parametrize("env_id", E.ENV_IDS)
def test_seeding_and_step_contract(envs, env_id):
    env = envs[env_id]
    actions = np.random.default_rng(0).uniform(-1, 1, (5, 4))
    runs = []
    for _ in range(2):
        obs, _ = env.reset(seed=11)
        trace = [obs]
        for a in actions:
            obs, reward, terminated, truncated, info = env.step(a)
            assert reward == float(info["is_success"]) and not terminated and not truncated
            trace.append(obs)
        runs.append(np.array(trace))
    assert np.array_equal(runs[0], runs[1])
    other, _ = env.reset(seed=12)
    assert not np.array_equal(other, runs[0][0])


@pytest.mark.parametrize("env_id", E.ENV_IDS)
def test_the_cached_fetch_action_moves_the_robot_as_gymnasium_robotics_does(envs, env_id):
    from gymnasium_robotics.envs.fetch.fetch_env import MujocoFetchEnv

    env = envs[env_id]
    u = env.unwrapped
    fetch_set_action = MujocoFetchEnv._set_action.__get__(u)  # the library's, look-ups per step
    actions = np.random.default_rng(3).uniform(-1, 1, (30, 4))
    traces = []
    for set_action in (u._set_action, fetch_set_action):
        u._set_action = set_action  # the instance attribute shadows the class's method
        try:
            env.reset(seed=5)
            trace = []
            for a in actions:
                obs = env.step(a)[0]
                trace.append(np.concatenate([obs, u.data.ctrl, u.data.mocap_pos.ravel(),
                                             u.data.mocap_quat.ravel()]))
        finally:
            del u._set_action
        traces.append(np.array(trace))
    assert np.array_equal(traces[0], traces[1])  # bit for bit
    assert np.ptp(traces[0][:, :3], axis=0).max() > 0.05  # and the gripper did move


@pytest.mark.parametrize("env_id", E.ENV_IDS)
def test_gymnasium_check_env(envs, env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # infinite Box bounds, as in every Fetch env
        check_env(envs[env_id].unwrapped, skip_render_check=True)


def test_rgb_array_headless():
    code = (
        "import pipeline.envs as E; env = E.make_env('ReSkill/BlockCollect-v0', "
        "render_mode='rgb_array', width=64, height=64); env.reset(seed=0); img = env.render(); "
        "assert img.shape == (64, 64, 3) and img.mean() > 10, img.mean(); print('ok')"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], env={**os.environ, "MUJOCO_GL": "egl"},
        capture_output=True, text=True, timeout=120,
    )
    if out.returncode != 0 and "egl" in out.stderr.lower():
        pytest.skip(f"no EGL on this host: {out.stderr[-300:]}")
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr[-2000:]


# -- task variations -------------------------------------------------------------------------


def _push_and_coast(env) -> float:
    """Same scripted push on the same block: how far (m) the block travels."""
    u = env.unwrapped
    env.reset(seed=0)
    start = u.initial_gripper_xpos[:2] + np.array([0.08, 0.0])
    u._set_free_joint("object0", [*start, u.height_offset])
    mujoco.mj_forward(u.model, u.data)
    obs = u._flat_obs()
    for _ in range(10):  # down to push height, behind the block
        obs, *_ = env.step(np.array([0.0, 0.0, 10 * (0.43 - obs[2]), -1.0]))
    for _ in range(3):   # a short, fast push along +x
        obs, *_ = env.step(np.array([1.0, 0.0, 0.0, -1.0]))
    for _ in range(15):  # the gripper stops; the block coasts
        obs, *_ = env.step(np.array([0.0, 0.0, 0.0, -1.0]))
    return float(np.linalg.norm(obs[BLOCK_LAYOUT["object_pos"]][:2] - start))


def test_slippery_push_block_slides_further(envs):
    normal = _push_and_coast(envs["ReSkill/BlockCollect-v0"])
    slippery = _push_and_coast(envs["ReSkill/SlipperyPush-v0"])
    assert slippery > normal + 0.02, (normal, slippery)
    env = envs["ReSkill/SlipperyPush-v0"]
    goals = {tuple(env.reset(seed=s)[0][BLOCK_LAYOUT["goal"]]) for s in range(3)}
    assert len(goals) == 1  # the goal is fixed


def _drop_block_at(env, xy, z):
    u = env.unwrapped
    env.reset(seed=0)
    u._set_free_joint("object0", [*xy, z])
    mujoco.mj_forward(u.model, u.data)
    for _ in range(15):
        _, _, _, _, info = env.step(np.array([0.0, 0.0, 0.0, 0.0]))
    return info["is_success"]


def test_table_cleanup_tray(envs):
    env = envs["ReSkill/TableCleanup-v0"]
    u = env.unwrapped
    tray = u._tray_xy()
    assert _drop_block_at(env, tray, 0.5)                 # dropped into the tray: success
    assert not _drop_block_at(env, tray + [0.0, -0.2], 0.43)  # beside it on the table: not
    # a carry 3 cm above the table runs into the rim: the block never gets over it
    from pipeline.controllers import make_controller

    ctrl = make_controller("pick_and_place")
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        ctrl.reset()
        for _ in range(50):
            obs, _, _, _, info = env.step(ctrl(obs))
            block = obs[BLOCK_LAYOUT["object_pos"]]
            inside = np.all(np.abs(block[:2] - tray) < u.params.tray_base_half_size)
            assert not (inside and block[2] > 0.44)
        assert not info["is_success"]


def test_pyramid_stack(envs):
    env = envs["ReSkill/PyramidStack-v0"]
    u = env.unwrapped
    assert u.dt == pytest.approx(0.1)  # 50 substeps: 10 Hz
    obs, _ = env.reset(seed=0)
    blue_top = obs[BLOCK_LAYOUT["goal"]]
    assert blue_top[2] == pytest.approx(0.4 + 0.07 + 0.025, abs=2e-3)
    assert _drop_block_at(env, blue_top[:2], blue_top[2] + 0.005)
    assert not _drop_block_at(env, blue_top[:2] + [0.0, 0.15], 0.43)


def test_complex_hook_object_sets():
    p = ComplexHookParams()
    train, held_out = objects.scene_set(p, "train"), objects.scene_set(p, "held_out")
    assert len(train) == len(held_out) == p.n_objects
    assert not {s.object for s in train} & {s.object for s in held_out}
    assert objects.scene_set(p, "train") == train  # reproducible
    assert objects.scene_set(ComplexHookParams(scene_seed=1), "train") != train
    assert len({s.object.shape for s in train}) >= 3
    for s in train + held_out:
        assert p.bumps_range[0] <= len(s.bumps) <= p.bumps_range[1]
        assert all(b.size[-1] <= 0.005 for b in s.bumps)
        lo, hi = p.object_mass_range
        assert lo <= s.object.mass <= hi
    with pytest.raises(ValueError, match="object set"):
        objects.scene_set(p, "test")


def test_complex_hook_scenes_per_episode(envs):
    env = envs["ReSkill/ComplexHook-v0"]
    u = env.unwrapped
    picked = []
    for seed in range(6):
        env.reset(seed=seed)
        picked.append(u.scene_index)
        bumps = [g for g in range(u.model.ngeom) if u.model.geom(g).name.startswith("bump")]
        assert len(bumps) == len(u.scenes[u.scene_index].bumps)
        assert u.model.body("object0").mass[0] == pytest.approx(u.scenes[u.scene_index].object.mass)
    assert len(set(picked)) > 1
    env.reset(seed=4)
    again = u.scene_index
    env.reset(seed=4)
    assert u.scene_index == again == picked[4]


@pytest.mark.parametrize("env_id", ["ReSkill/SlipperyPush-v0", "ReSkill/PyramidStack-v0"])
def test_the_feasibility_search_leaves_the_episode_as_it_found_it(env_id):
    # benchmarks/feasibility_probe.py's `search` tries skills on the task's own simulator and
    # restores it: the episode must then go on exactly as if nothing had been tried (Fetch's
    # mocap action reads positions the last step computed, so qpos/qvel alone are not enough).
    import torch

    from benchmarks.feasibility_probe import search_skill
    from pipeline.rl.envs.skill_policy import FrozenSkills
    from pipeline.skills.model import SkillModel, model_config

    torch.manual_seed(0)
    skills = FrozenSkills(SkillModel(model_config(load_params().skills, 28, 4)))

    def episode(search: bool) -> np.ndarray:
        env = E.make_env(env_id)
        obs, _ = env.reset(seed=3)
        for _ in range(5):
            obs, *_ = env.step(np.full(4, 0.3))
        if search:
            search_skill(env, skills, obs, np.random.default_rng(0), candidates=3)
        trace = [env.step(np.array([0.5, -0.5, 0.2, 0.0]))[0] for _ in range(12)]
        env.close()
        return np.array(trace)

    np.testing.assert_array_equal(episode(search=False), episode(search=True))
