"""The block tasks: BlockCollect (collection) and SlipperyPush, TableCleanup, PyramidStack.

All four share ``BLOCK_LAYOUT``: Fetch's 25 features of the gripper and the (red) block, then the
goal. What each downstream task changes, and why the scripted controllers fail there, is in the
class docstrings.
"""

from __future__ import annotations

import mujoco
import numpy as np

from pipeline.envs.params import (
    BlockCollectParams,
    PyramidStackParams,
    SlipperyPushParams,
    TableCleanupParams,
)
from pipeline.envs import scene
from pipeline.envs.base import ReSkillFetchEnv
from pipeline.envs.layout import BLOCK_LAYOUT

RED = (0.8, 0.1, 0.1)
BLUE = (0.1, 0.25, 0.85)


class BlockCollectEnv(ReSkillFetchEnv):
    """One 5 cm cube (mass 2) on an empty table; random block and goal on the table.

    Success: the block's xy within ``distance_threshold`` of the goal.
    """

    layout = BLOCK_LAYOUT
    params: BlockCollectParams

    def __init__(self, params: BlockCollectParams | None = None, **kwargs):
        super().__init__(params if params is not None else self.default_params(), **kwargs)

    @classmethod
    def default_params(cls):
        return BlockCollectParams()

    def _build_scene(self) -> mujoco.MjSpec:
        spec = scene.table_scene(type(self).__name__, scene.BLOCK_TABLE)
        p = self.params
        scene.add_block(spec, "object0", p.block_half_size, p.block_mass, RED)
        return spec

    def _sample_block_xy(self) -> np.ndarray:
        start = self.initial_gripper_xpos[:2]
        while True:
            xy = start + self.np_random.uniform(-self.params.obj_range, self.params.obj_range, 2)
            if np.linalg.norm(xy - start) >= self.params.min_block_gripper_distance:
                return xy

    def _place_objects(self) -> None:
        self._block_xy = self._sample_block_xy()
        self._set_free_joint("object0", [*self._block_xy, self.height_offset])

    def _sample_goal(self) -> np.ndarray:
        start = self.initial_gripper_xpos[:2]
        r = self.params.target_range
        while True:
            xy = start + self.np_random.uniform(-r, r, 2)
            if np.linalg.norm(xy - self._block_xy) >= self.params.min_goal_block_distance:
                return np.array([*xy, self.height_offset])

    def _is_success_now(self) -> bool:
        return self._object_xy_distance() < self.params.distance_threshold


class SlipperyPushEnv(BlockCollectEnv):
    """Push the block to a fixed goal; every geom's sliding friction lowered, fingers locked.

    The push controller's pushes were tuned on friction 1: here the block keeps sliding after
    the gripper stops, overshoots the goal and has to be chased back and forth.
    """

    block_gripper = True
    params: SlipperyPushParams

    @classmethod
    def default_params(cls):
        return SlipperyPushParams()

    def _configure_model(self, model: mujoco.MjModel) -> None:
        p = self.params
        scene.set_friction(model, p.sliding_friction, p.torsional_friction, p.rolling_friction)

    def _sample_goal(self) -> np.ndarray:
        xy = self.initial_gripper_xpos[:2] + np.asarray(self.params.goal_offset)
        return np.array([*xy, self.height_offset])

    def _place_objects(self) -> None:
        goal_xy = self.initial_gripper_xpos[:2] + np.asarray(self.params.goal_offset)
        while True:
            xy = self._sample_block_xy()
            if np.linalg.norm(xy - goal_xy) >= self.params.min_goal_block_distance:
                break
        self._block_xy = xy
        self._set_free_joint("object0", [*xy, self.height_offset])


class TableCleanupEnv(BlockCollectEnv):
    """Put the block into a rigid tray; the goal is the centre of the tray's base.

    Success: the block rests on the tray's base: touches it, centre at most
    ``height_tolerance`` below resting height on it (the reference code reads a force sensor
    under the base). Pick-and-place carries the block at most 3 cm above the
    table, so it drives the block into the tray's ~6 cm high rim instead of over it.
    """

    params: TableCleanupParams

    @classmethod
    def default_params(cls):
        return TableCleanupParams()

    def _tray_xy(self) -> np.ndarray:
        # The tray is placed relative to where Fetch's gripper starts (known before compiling:
        # the Fetch start pose puts the gripper at BLOCK_GRIPPER_START_XY).
        return np.asarray(scene.BLOCK_GRIPPER_START_XY) + np.asarray(self.params.tray_offset)

    def _build_scene(self) -> mujoco.MjSpec:
        spec = super()._build_scene()
        p = self.params
        scene.add_tray(
            spec, self._tray_xy(), scene.BLOCK_TABLE.top, p.tray_base_half_size,
            p.tray_base_half_height, p.wall_distance, p.wall_half_length, p.wall_tilt,
        )
        return spec

    def _configure_model(self, model: mujoco.MjModel) -> None:
        self._tray_base_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "tray_base")
        self._block_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "object0")

    def _place_objects(self) -> None:
        # anywhere on the table that is clear of the tray (with a block's width to spare)
        p = self.params
        keep_out = p.wall_distance + p.wall_half_length + 2 * p.block_half_size
        tray = self._tray_xy()
        while True:
            xy = self._sample_block_xy()
            if np.max(np.abs(xy - tray)) > keep_out and scene.on_block_table(xy, p.block_half_size):
                break
        self._block_xy = xy
        self._set_free_joint("object0", [*xy, self.height_offset])

    def _sample_goal(self) -> np.ndarray:
        p = self.params
        z = scene.BLOCK_TABLE.top + 2 * p.tray_base_half_height + p.block_half_size
        return np.array([*self._tray_xy(), z])

    def _is_success_now(self) -> bool:
        # resting on the base's top face: touching it, and not merely its side from the table
        goal = self._current_goal()
        if self.data.site_xpos[self._object_sites[0]][2] < goal[2] - self.params.height_tolerance:
            return False
        return _touching(self.data, self._block_geom, {self._tray_base_geom})


class PyramidStackEnv(BlockCollectEnv):
    """Put the 5 cm red cube (mass 2) on top of a 7 cm blue cube (mass 10).

    The goal is the blue block's top centre (recomputed every step, so it follows the blue block
    if it is pushed). Success: the red block rests there: xy within ``distance_threshold``, its
    centre within ``height_tolerance`` of resting height, the blue block still on the table, and
    no finger touching the red block.
    Pick-and-place never lifts the red block 3 cm above the table, below the blue block's top.
    """

    params: PyramidStackParams

    @classmethod
    def default_params(cls):
        return PyramidStackParams()

    def _build_scene(self) -> mujoco.MjSpec:
        spec = super()._build_scene()
        p = self.params
        scene.add_block(spec, "object1", p.blue_half_size, p.blue_mass, BLUE)
        return spec

    def _configure_model(self, model: mujoco.MjModel) -> None:
        name2id = lambda kind, n: mujoco.mj_name2id(model, kind, n)  # noqa: E731
        self._blue_site = name2id(mujoco.mjtObj.mjOBJ_SITE, "object1")
        self._red_geom = name2id(mujoco.mjtObj.mjOBJ_GEOM, "object0")
        finger_bodies = {
            name2id(mujoco.mjtObj.mjOBJ_BODY, f"robot0:{s}_gripper_finger_link") for s in "lr"
        }
        self._finger_geoms = {g for g in range(model.ngeom) if model.geom_bodyid[g] in finger_bodies}

    def _place_objects(self) -> None:
        p = self.params
        blue_xy = self._sample_block_xy()
        while True:
            red_xy = self._sample_block_xy()
            if np.linalg.norm(red_xy - blue_xy) >= p.min_blocks_distance:
                break
        self._block_xy = red_xy
        self._set_free_joint("object0", [*red_xy, self.height_offset])
        self._set_free_joint("object1", [*blue_xy, self.table_top + p.blue_half_size])

    def _sample_goal(self) -> np.ndarray:
        return self._blue_top()

    def _blue_top(self) -> np.ndarray:
        p = self.params
        top = self.data.site_xpos[self._blue_site].copy()
        top[2] += p.blue_half_size + p.block_half_size
        return top

    def _current_goal(self) -> np.ndarray:
        self.goal = self._blue_top()
        return self.goal

    def _is_success_now(self) -> bool:
        p = self.params
        red = self.data.site_xpos[self._object_sites[0]]
        goal = self._blue_top()
        if np.linalg.norm(red[:2] - goal[:2]) >= p.distance_threshold:
            return False
        if abs(red[2] - goal[2]) >= p.height_tolerance:
            return False
        # on the table (a blue block pushed onto the floor does not count) and not held
        blue_z = self.data.site_xpos[self._blue_site][2]
        if abs(blue_z - (self.table_top + p.blue_half_size)) >= p.height_tolerance:
            return False
        return not _touching(self.data, self._red_geom, self._finger_geoms)


def _touching(data: mujoco.MjData, geom: int, others: set[int]) -> bool:
    """Is ``geom`` in contact with any of ``others``?"""
    for i in range(data.ncon):
        g1, g2 = data.contact.geom1[i], data.contact.geom2[i]
        if (g1 == geom and g2 in others) or (g2 == geom and g1 in others):
            return True
    return False
