"""The shared base of the six tasks: gymnasium-robotics' MuJoCo Fetch env, flat observations.

What it keeps from ``MujocoFetchEnv``: the mocap arm control (4-D action, 5 cm per unit, fixed
downward gripper), the robot's start-up routine (``_env_setup``), the finger lock
(``block_gripper``), rendering. What it changes:

- the scene is composed with ``MjSpec`` (``pipeline.envs.scene``) instead of read from a file;
- observations are one flat ``Box`` (``layout``) instead of Fetch's goal dict, built from ids
  looked up once (gymnasium-robotics looks every name up at every step);
- reward is 1 on success else 0, ``info["is_success"]`` at every step, never terminated
  (episodes run to the ``TimeLimit`` of the registration);
- each task says what success is (``_is_success_now``), how to place objects
  (``_place_objects``) and the goal (``_sample_goal``).
"""

from __future__ import annotations

import os
from typing import Any, ClassVar, Mapping

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium_robotics.envs.fetch.fetch_env import DEFAULT_CAMERA_CONFIG, MujocoFetchEnv
from gymnasium_robotics.utils import rotations

from pipeline.envs.params import EnvTaskParams
from pipeline.envs import scene
from pipeline.envs.mujoco_compat import FixedJointUtilsMixin

# Fetch's start pose (gymnasium-robotics' FetchPush/PickAndPlace); objects are placed at reset.
ROBOT_START_QPOS = {
    "robot0:slide0": 0.405,
    "robot0:slide1": 0.48,
    "robot0:slide2": 0.0,
}
GRIPPER_EXTRA_HEIGHT = 0.2  # gripper start height above Fetch's reference pose (m), as in Fetch
FINGER_JOINTS = ("robot0:l_gripper_finger_joint", "robot0:r_gripper_finger_joint")
FETCH_POSITION_SCALE = 0.05  # Fetch's largest gripper move per step and action unit (m)
FETCH_GRIPPER_QUAT = np.array([1.0, 0.0, 1.0, 0.0])  # Fetch's fixed gripper orientation "delta"


def render_modes() -> list[str]:
    """Offscreen modes always (MUJOCO_GL=egl or osmesa); "human" only where a display exists,
    so that gymnasium's check_env, which opens every declared mode, passes on headless hosts."""
    modes = ["rgb_array", "depth_array"]
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        modes.insert(0, "human")
    return modes


class ReSkillFetchEnv(FixedJointUtilsMixin, MujocoFetchEnv):
    """A Fetch task with a flat observation: Fetch's 25 features, extra features, the goal."""

    metadata = {"render_modes": render_modes(), "render_fps": 25}  # fps per instance: __init__
    layout: ClassVar[Mapping[str, slice]]
    block_gripper: ClassVar[bool] = False
    object_name: ClassVar[str] = "object0"
    """The task object whose features fill Fetch's object slots."""
    extra_object: ClassVar[str | None] = None
    """A second object with the same 15 features appended (the hook), or None."""

    def __init__(
        self,
        params: EnvTaskParams,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
        default_camera_config: dict | None = None,
    ):
        self.params = params
        # Fetch's base class asserts render_fps == 1 / dt: a task with other substeps (the
        # 10 Hz PyramidStack) needs its own metadata.
        self.metadata = {
            "render_modes": render_modes(),
            "render_fps": int(round(1.0 / (scene.TIMESTEP * params.n_substeps))),
        }
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r}: allowed are {self.metadata['render_modes']} or None"
            )
        super().__init__(
            default_camera_config=default_camera_config or DEFAULT_CAMERA_CONFIG,
            model_path=str(scene.ROBOT_XML),  # unused: _initialize_simulation builds the spec
            n_substeps=params.n_substeps,
            gripper_extra_height=GRIPPER_EXTRA_HEIGHT,
            block_gripper=self.block_gripper,
            has_object=True,
            target_in_the_air=False,
            target_offset=0.0,
            obj_range=getattr(params, "obj_range", 0.0),
            target_range=getattr(params, "target_range", 0.0),
            distance_threshold=params.distance_threshold,
            initial_qpos=dict(ROBOT_START_QPOS),
            reward_type="sparse",
            render_mode=render_mode,
            width=width,
            height=height,
        )
        size = self.layout["goal"].stop
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float64)

    # -- what a task defines ------------------------------------------------------------------

    def _build_scene(self) -> mujoco.MjSpec:
        """The task's scene (robot, table, objects), uncompiled."""
        raise NotImplementedError

    def _configure_model(self, model: mujoco.MjModel) -> None:
        """Change the compiled model (e.g. frictions). Default: nothing."""

    def _place_objects(self) -> None:
        """Put the task objects where this episode starts (use ``self.np_random``)."""
        raise NotImplementedError

    def _is_success_now(self) -> bool:
        """Is the task solved in the current state?"""
        raise NotImplementedError

    def _current_goal(self) -> np.ndarray:
        """The goal as observed; by default the one sampled at reset."""
        return self.goal

    # -- simulation ---------------------------------------------------------------------------

    def _initialize_simulation(self):
        self._load_model(self._build_scene().compile())
        self._env_setup(initial_qpos=self.initial_qpos)
        self.initial_time = self.data.time
        self.initial_qpos = np.copy(self.data.qpos)
        self.initial_qvel = np.copy(self.data.qvel)

    def _load_model(self, model: mujoco.MjModel) -> None:
        self._configure_model(model)
        self.model = model
        self.data = mujoco.MjData(model)
        self._model_names = self._utils.MujocoModelNames(model)
        model.vis.global_.offwidth = self.width
        model.vis.global_.offheight = self.height
        self._cache_ids()

    def _cache_ids(self) -> None:
        m = self.model

        def site(name):
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
            if i < 0:
                raise KeyError(f"site {name!r} is not part of the {type(self).__name__} scene")
            return i

        self._grip_site = site("robot0:grip")
        self._object_sites = [site(self.object_name)]
        if self.extra_object is not None:
            self._object_sites.append(site(self.extra_object))
        joints = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in FINGER_JOINTS]
        self._finger_qpos = np.array([m.jnt_qposadr[j] for j in joints])
        self._finger_qvel = np.array([m.jnt_dofadr[j] for j in joints])
        self._velocity = np.zeros(6)
        # _set_action's look-ups: the mocap bodies and the bodies welded to them, and the qpos
        # address of each actuator's joint (Fetch's two finger position actuators)
        if m.nmocap != 1:
            raise ValueError(f"{type(self).__name__}: Fetch's action moves one mocap body, the "
                             f"scene has {m.nmocap}")
        if not np.all(m.actuator_biastype != 0):
            raise ValueError(f"{type(self).__name__}: Fetch's gripper action sets position "
                             "actuators only (ctrl = qpos + action)")
        self._welds = []
        for kind, a, b in zip(m.eq_type, m.eq_obj1id, m.eq_obj2id):
            if kind == mujoco.mjtEq.mjEQ_WELD:
                self._welds.append((int(m.body_mocapid[a]), int(b)) if m.body_mocapid[a] != -1
                                   else (int(m.body_mocapid[b]), int(a)))
        self._actuator_qpos = np.array([m.jnt_qposadr[m.actuator_trnid[i, 0]] for i in range(m.nu)])

    def _site_velocity(self, site_id: int) -> tuple[np.ndarray, np.ndarray]:
        """(linear, angular) world-frame velocity of a site, as Fetch's get_site_xvel*."""
        mujoco.mj_objectVelocity(
            self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, site_id, self._velocity, 0
        )
        return self._velocity[3:].copy(), self._velocity[:3].copy()

    def _set_action(self, action):
        # Fetch's own action (BaseFetchEnv._set_action, then mujoco_utils' ctrl_set_action and
        # mocap_set_action), the same arithmetic in the same order, with the welds and actuators
        # looked up once (_cache_ids) instead of on every step: ~100 -> ~30 us a step, against
        # ~1 ms for the step's mj_step (tests/test_envs.py checks it bit for bit).
        d = self.data
        gripper = 0.0 if self.block_gripper else action[3]
        d.ctrl[:] = d.qpos[self._actuator_qpos] + gripper
        for mocap, body in self._welds:  # the mocap back onto the body it drives
            d.mocap_pos[mocap] = d.xpos[body]
            d.mocap_quat[mocap] = d.xquat[body]
        d.mocap_pos[:] = d.mocap_pos + action[:3] * FETCH_POSITION_SCALE
        d.mocap_quat[:] = d.mocap_quat + FETCH_GRIPPER_QUAT

    def _step_callback(self):
        if self.block_gripper:
            # Fetch's finger lock, without its full mj_forward (a constraint solve, ~5% of a
            # step): the observation needs only positions and velocities, and the next mj_step
            # recomputes everything else from qpos/qvel anyway.
            self.data.qpos[self._finger_qpos] = 0.0
            self.data.qvel[self._finger_qvel] = 0.0
            mujoco.mj_kinematics(self.model, self.data)
            mujoco.mj_comPos(self.model, self.data)
            mujoco.mj_comVel(self.model, self.data)

    def _reset_sim(self):
        mujoco.mj_resetData(self.model, self.data)
        self.data.time = self.initial_time
        self.data.qpos[:] = self.initial_qpos
        self.data.qvel[:] = self.initial_qvel
        self._place_objects()
        mujoco.mj_forward(self.model, self.data)
        return True

    def _set_free_joint(self, name: str, pos, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
        self._utils.set_joint_qpos(self.model, self.data, f"{name}:joint", [*pos, *quat])
        self._utils.set_joint_qvel(self.model, self.data, f"{name}:joint", np.zeros(6))

    def _env_setup(self, initial_qpos):
        super()._env_setup(initial_qpos)
        # Fetch reads the object's resting height here; ours are placed per episode, so the
        # height is computed (block tasks: a block on the table; hook tasks set their own).
        self.height_offset = self.table_top + getattr(self.params, "block_half_size", 0.0)

    table_top: ClassVar[float] = scene.BLOCK_TABLE.top

    # -- observation --------------------------------------------------------------------------

    def _features(self) -> np.ndarray:
        """Fetch's 25 features (+ 15 for the extra object), in Fetch's order."""
        d, dt = self.data, self.dt
        grip_pos = d.site_xpos[self._grip_site].copy()
        grip_velp = self._site_velocity(self._grip_site)[0] * dt
        gripper_state = d.qpos[self._finger_qpos]
        gripper_vel = d.qvel[self._finger_qvel] * dt
        parts = []
        for k, sid in enumerate(self._object_sites):
            pos = d.site_xpos[sid].copy()
            rot = rotations.mat2euler(d.site_xmat[sid].reshape(3, 3))
            velp, velr = self._site_velocity(sid)
            velp = velp * dt - grip_velp
            velr = velr * dt
            rel = pos - grip_pos
            if k == 0:
                parts += [grip_pos, pos, rel, gripper_state, rot, velp, velr, grip_velp, gripper_vel]
            else:  # the extra object's block, in the reference code's order
                parts += [pos, rot, velp, velr, rel]
        return np.concatenate(parts)

    def _get_obs(self):
        # Fetch's dict; BaseRobotEnv.__init__ reads it once. The public API is _flat_obs().
        features = self._features()
        return {
            "observation": features,
            "achieved_goal": features[3:6].copy(),
            "desired_goal": np.asarray(self._current_goal(), dtype=np.float64).copy(),
        }

    def _flat_obs(self) -> np.ndarray:
        return np.concatenate([self._features(), self._current_goal()])

    # -- gymnasium API ------------------------------------------------------------------------

    def render(self):
        self._render_callback()
        # gymnasium's renderer makes its GL context current only when it holds several viewers;
        # with several envs in one process another env's context may be current: make ours so.
        viewer = self.mujoco_renderer._viewers.get(self.render_mode)
        if viewer is not None and self.render_mode != "human":
            viewer.make_context_current()
        return self.mujoco_renderer.render(self.render_mode)

    def _render_callback(self):
        # show the goal marker where the (possibly moving) goal is
        self.goal = np.asarray(self._current_goal(), dtype=np.float64)
        super()._render_callback()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        # gym.Env.reset seeds np_random; GoalEnv.reset would insist on a Dict observation space.
        gym.Env.reset(self, seed=seed)
        while not self._reset_sim():
            pass
        self.goal = self._sample_goal().copy()
        obs = self._flat_obs()
        if self.render_mode == "human":
            self.render()
        return obs, {"is_success": self._is_success_now()}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {action.shape}")
        action = np.clip(action, self.action_space.low, self.action_space.high)
        self._set_action(action)
        self._mujoco_step(action)
        self._step_callback()
        if self.render_mode == "human":
            self.render()
        obs = self._flat_obs()
        success = self._is_success_now()
        return obs, float(success), False, False, {"is_success": success}

    def compute_reward(self, achieved_goal, desired_goal, info):
        """Sparse 0/1 on the xy distance (for goal relabelling); the env's own reward is
        ``info["is_success"]``, which some tasks define by more than distance."""
        return relabelling_reward(achieved_goal, desired_goal, self.distance_threshold)

    def _object_xy_distance(self, site_id: int | None = None) -> float:
        sid = self._object_sites[0] if site_id is None else site_id
        return float(np.linalg.norm(self.data.site_xpos[sid][:2] - self._current_goal()[:2]))


def relabelling_reward(achieved_goal, desired_goal, distance_threshold: float) -> np.ndarray:
    """The tasks' goal-relabelling reward (``compute_reward``): 1 where the achieved xy is within
    ``distance_threshold`` of the desired xy, else 0 (float32)."""
    d = np.linalg.norm(np.asarray(achieved_goal)[..., :2] - np.asarray(desired_goal)[..., :2], axis=-1)
    return (d < distance_threshold).astype(np.float32)
