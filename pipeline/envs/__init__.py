"""The six MuJoCo Fetch environments of ReSkill, registered with gymnasium on import.

    import pipeline.envs, gymnasium
    env = pipeline.envs.make_env("ReSkill/BlockCollect-v0")       # or gymnasium.make(...)

==========================  ======  =========================================================
id                          steps   scene
==========================  ======  =========================================================
ReSkill/BlockCollect-v0     50      one 5 cm cube, random block and goal (push + pick data)
ReSkill/SlipperyPush-v0     100     push to a fixed goal, friction 0.25, fingers locked
ReSkill/TableCleanup-v0     50      put the block into a rigid tray (~6 cm rim)
ReSkill/PyramidStack-v0     50      put the red 5 cm cube on a blue 7 cm cube (10 Hz)
ReSkill/HookCollect-v0      100     grasp a hook, pull an out-of-reach block (hook data)
ReSkill/ComplexHook-v0      100     unseen procedural objects + rigid bumps on the table
==========================  ======  =========================================================

Every env: action ``Box(-1, 1, (4,))`` (xyz gripper displacement, 5 cm per unit, through
mocap; the 4th value opens (+1) / closes (-1) both fingers), reward 1 on success else 0,
``info["is_success"]`` at every step, ``terminated`` always False (episodes end by truncation at
the time limit), reproducible ``reset(seed=...)``. Task parameters come from
``pipeline.config.EnvsParams`` (``params.yaml``, section ``envs``). ``TASKS`` is the one task
table (id, entry point, params field, observation family, collection or downstream, matching
controller); the id lists, the layouts and the controllers' ``APPLIES_TO`` / ``BASELINE_FOR``
derive from it.

Observation (flat ``Box`` of float64; index ranges as constants in ``pipeline.envs.layout``)
-----------------------------------------------------------------------------------------
The first 25 values are gymnasium-robotics' Fetch observation, in Fetch's order, with the task
object (the block; the red block in PyramidStack; the object to pull in the hook tasks)::

     0: 3  grip_pos         gripper position (world frame, m)
     3: 6  object_pos       task object position
     6: 9  object_rel_pos   object_pos - grip_pos
     9:11  gripper_state    the two finger joint positions
    11:14  object_rot       object orientation (xyz Euler, rad)
    14:17  object_velp      object linear velocity relative to the gripper, times dt
    17:20  object_velr      object angular velocity, times dt
    20:23  grip_velp        gripper linear velocity, times dt
    23:25  gripper_vel      finger joint velocities, times dt

Block tasks (``BLOCK_LAYOUT``, 28 values): then ``25:28 goal``. We append the real goal where
the reference code fed "19 features + goal + 3 zeros" (25 values): Fetch's 25 features keep
the velocities the paper's state description mentions, at the cost of 3 values.
Hook tasks (``HOOK_LAYOUT``, 43 values, the paper's 43-dim state): then the hook's grasp site
``25:28 hook_pos``, ``28:31 hook_rot``, ``31:34 hook_velp`` (relative to the gripper),
``34:37 hook_velr``, ``37:40 hook_rel_pos``, and ``40:43 goal``.
The goal is where the object should be: a table point (BlockCollect, SlipperyPush, hook tasks),
the centre of the tray's base (TableCleanup), the blue block's top (PyramidStack; it follows
the blue block). The tray, the blue block, the bumps and the object's shape are not observed.

Rendering: ``render_mode="rgb_array"`` works headless with ``MUJOCO_GL=egl`` (GPU or Mesa's
EGL) or ``MUJOCO_GL=osmesa`` (Debian package libosmesa6); set it before importing mujoco.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import gymnasium as gym

from pipeline.envs.params import EnvsParams
from pipeline.envs.layout import BLOCK_LAYOUT, BLOCK_OBS_DIM, HOOK_LAYOUT, HOOK_OBS_DIM



@dataclass(frozen=True)
class Task:
    """One row of the task table: everything else about the tasks derives from ``TASKS``."""

    env_id: str
    entry_point: str
    params_field: str
    """Field of ``EnvsParams`` (``params.yaml`` section ``envs.<field>``)."""
    family: Literal["block", "hook"]
    """Observation layout (``BLOCK_LAYOUT`` / ``HOOK_LAYOUT``); controllers run on their family."""
    role: Literal["collection", "downstream"]
    """Collection envs give the demonstrations; downstream envs are the RL tasks."""
    controller: str
    """The scripted controller that matches it: the paper's baseline on a downstream task (and
    on BlockCollect, the ladder's sanity task)."""


TASKS: tuple[Task, ...] = (
    Task("ReSkill/BlockCollect-v0", "pipeline.envs.block:BlockCollectEnv", "block_collect",
         "block", "collection", "push"),
    Task("ReSkill/SlipperyPush-v0", "pipeline.envs.block:SlipperyPushEnv", "slippery_push",
         "block", "downstream", "push"),
    Task("ReSkill/TableCleanup-v0", "pipeline.envs.block:TableCleanupEnv", "table_cleanup",
         "block", "downstream", "pick_and_place"),
    Task("ReSkill/PyramidStack-v0", "pipeline.envs.block:PyramidStackEnv", "pyramid_stack",
         "block", "downstream", "pick_and_place"),
    Task("ReSkill/HookCollect-v0", "pipeline.envs.hook:HookCollectEnv", "hook_collect",
         "hook", "collection", "hook"),
    Task("ReSkill/ComplexHook-v0", "pipeline.envs.hook:ComplexHookEnv", "complex_hook",
         "hook", "downstream", "hook"),
)
_BY_ID = {task.env_id: task for task in TASKS}
ENV_IDS: tuple[str, ...] = tuple(_BY_ID)
BLOCK_ENV_IDS = tuple(t.env_id for t in TASKS if t.family == "block")
HOOK_ENV_IDS = tuple(t.env_id for t in TASKS if t.family == "hook")
COLLECTION_ENV_IDS = tuple(t.env_id for t in TASKS if t.role == "collection")
DOWNSTREAM_ENV_IDS = tuple(t.env_id for t in TASKS if t.role == "downstream")
_LAYOUTS = {"block": BLOCK_LAYOUT, "hook": HOOK_LAYOUT}


def family_env_ids(family: str) -> tuple[str, ...]:
    """The env ids of one family, its collection env first."""
    members = [t for t in TASKS if t.family == family]
    return tuple(t.env_id for t in sorted(members, key=lambda t: t.role != "collection"))

_DEFAULTS = EnvsParams()


def task_params(env_id: str, envs_params: EnvsParams | None = None):
    """The task parameters of ``env_id`` (from ``envs_params``; None = the defaults)."""
    _check_id(env_id)
    return getattr(envs_params if envs_params is not None else _DEFAULTS, _BY_ID[env_id].params_field)


def with_task_params(envs_params: EnvsParams, env_id: str, changes: dict[str, Any]) -> EnvsParams:
    """``envs_params`` with ``changes`` applied to ``env_id``'s own section, validated (a key the
    section does not have, or a value out of range, raises naming it)."""
    _check_id(env_id)
    field = _BY_ID[env_id].params_field
    raw = envs_params.model_dump(mode="json")
    raw[field] = {**raw[field], **changes}
    return EnvsParams.model_validate(raw)


def layout(env_id: str):
    """The observation layout (index ranges) of ``env_id``."""
    _check_id(env_id)
    return _LAYOUTS[_BY_ID[env_id].family]


def make_env(env_id: str, envs_params: EnvsParams | None = None, **kwargs: Any) -> gym.Env:
    """Build ``env_id`` with its parameters from ``envs_params`` (None = the defaults).

    ``kwargs`` go to ``gymnasium.make`` (e.g. ``render_mode="rgb_array"``); the episode length
    is the task's ``max_episode_steps`` unless ``max_episode_steps`` is given.
    """
    params = task_params(env_id, envs_params)
    kwargs.setdefault("max_episode_steps", params.max_episode_steps)
    return gym.make(env_id, params=params, **kwargs)


def _check_id(env_id: str) -> None:
    if env_id not in _BY_ID:
        raise ValueError(f"unknown env id {env_id!r}; allowed: {', '.join(ENV_IDS)}")


def _register() -> None:
    for task in TASKS:
        if task.env_id in gym.registry:
            continue
        gym.register(
            id=task.env_id,
            entry_point=task.entry_point,
            max_episode_steps=getattr(_DEFAULTS, task.params_field).max_episode_steps,
        )


_register()

__all__ = [
    "BLOCK_ENV_IDS", "BLOCK_LAYOUT", "BLOCK_OBS_DIM", "COLLECTION_ENV_IDS", "ENV_IDS",
    "HOOK_ENV_IDS", "HOOK_LAYOUT", "HOOK_OBS_DIM", "layout", "make_env", "task_params",
]
