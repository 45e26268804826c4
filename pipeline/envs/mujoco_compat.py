"""gymnasium-robotics' MuJoCo helpers, with the joint look-ups fixed for MuJoCo >= 3.12.

gymnasium-robotics 1.4.2 compares ``model.jnt_type[j]`` (a numpy integer) against
``mujoco.mjtJoint`` members. From MuJoCo 3.12 on the enum no longer compares equal to numpy
integers, so ``set_joint_qpos`` and its three siblings (and ``robot_get_obs``, which calls them) assert. The upstream
fix is merged but unreleased; until it ships we keep MuJoCo 4.x (measured ~1.35x faster on the
Fetch scenes, see ``benchmarks/mujoco_versions.py``) and give every Fetch env this module as its
``_utils``. Everything not overridden here is gymnasium-robotics' own function.
"""

from __future__ import annotations

import types

import mujoco
import numpy as np
from gymnasium_robotics.utils import mujoco_utils

# Width of one joint in qpos and in qvel, keyed by the joint type as a plain int.
_QPOS_WIDTH = {
    int(mujoco.mjtJoint.mjJNT_FREE): 7,
    int(mujoco.mjtJoint.mjJNT_BALL): 4,
    int(mujoco.mjtJoint.mjJNT_SLIDE): 1,
    int(mujoco.mjtJoint.mjJNT_HINGE): 1,
}
_QVEL_WIDTH = {
    int(mujoco.mjtJoint.mjJNT_FREE): 6,
    int(mujoco.mjtJoint.mjJNT_BALL): 3,
    int(mujoco.mjtJoint.mjJNT_SLIDE): 1,
    int(mujoco.mjtJoint.mjJNT_HINGE): 1,
}


def _joint_slice(model, name: str, velocity: bool) -> slice:
    joint_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
    if joint_id == -1:
        raise KeyError(f"joint {name!r} is not part of the model")
    joint_type = int(model.jnt_type[joint_id])
    if velocity:
        start, width = int(model.jnt_dofadr[joint_id]), _QVEL_WIDTH[joint_type]
    else:
        start, width = int(model.jnt_qposadr[joint_id]), _QPOS_WIDTH[joint_type]
    return slice(start, start + width)


def _assign(target: np.ndarray, index: slice, name: str, value) -> None:
    value = np.asarray(value, dtype=np.float64)
    width = index.stop - index.start
    if value.size not in (1, width):
        raise ValueError(f"joint {name!r} takes {width} values, got shape {value.shape}")
    target[index] = value


def set_joint_qpos(model, data, name, value):
    _assign(data.qpos, _joint_slice(model, name, velocity=False), name, value)


def set_joint_qvel(model, data, name, value):
    _assign(data.qvel, _joint_slice(model, name, velocity=True), name, value)


def get_joint_qpos(model, data, name):
    return data.qpos[_joint_slice(model, name, velocity=False)].copy()


def get_joint_qvel(model, data, name):
    return data.qvel[_joint_slice(model, name, velocity=True)].copy()


def robot_get_obs(model, data, joint_names):
    """Positions and velocities of the robot's joints (names starting with "robot")."""
    names = [n for n in joint_names if n.startswith("robot")]
    if data.qpos is None or not names:
        return np.zeros(0), np.zeros(0)
    qpos = np.squeeze(np.array([get_joint_qpos(model, data, n) for n in names]))
    qvel = np.squeeze(np.array([get_joint_qvel(model, data, n) for n in names]))
    return qpos, qvel


def _build_utils() -> types.ModuleType:
    utils = types.ModuleType(__name__ + ".utils", mujoco_utils.__doc__)
    utils.__dict__.update(
        {k: v for k, v in vars(mujoco_utils).items() if not k.startswith("__")}
    )
    for fn in (set_joint_qpos, set_joint_qvel, get_joint_qpos, get_joint_qvel, robot_get_obs):
        setattr(utils, fn.__name__, fn)
    return utils


utils = _build_utils()
"""Drop-in replacement for ``gymnasium_robotics.utils.mujoco_utils`` (assign to ``env._utils``)."""


class FixedJointUtilsMixin:
    """Mix in before a gymnasium-robotics ``MujocoRobotEnv`` subclass to use the fixed helpers.

    ``MujocoRobotEnv.__init__`` assigns ``self._utils`` and then immediately builds the scene
    through it, so the helpers have to be swapped at the class level, not after construction.
    """

    @property
    def _utils(self):
        return utils

    @_utils.setter
    def _utils(self, _ignored):
        pass


def with_fixed_joint_utils(env_cls: type) -> type:
    """A subclass of a gymnasium-robotics env class that runs on MuJoCo >= 3.12."""
    return type(env_cls.__name__, (FixedJointUtilsMixin, env_cls), {})
