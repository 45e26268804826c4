"""The hook tasks: HookCollect (collection) and ComplexHook (unseen objects, bumps).

Scene after Silver et al. (2018), "Residual Policy Learning": a 1.0 x 0.9 m table; a hook
(0.8 m bar, 0.2 m head) lies within reach; the object to move is beyond the gripper's reach,
so the robot must grasp the hook and pull the object to a goal near the table's centre.
Observation: ``HOOK_LAYOUT`` (Fetch's 25 features of the gripper and the object, the hook's 15,
the goal).
"""

from __future__ import annotations

import mujoco
import numpy as np

from pipeline.envs.params import ComplexHookParams, HookCollectParams
from pipeline.envs import objects, scene
from pipeline.envs.base import ReSkillFetchEnv
from pipeline.envs.layout import HOOK_LAYOUT

HOOK_START = (1.35, 0.35)
"""Where the hook's bar centre starts (xy, m), as in Silver et al."""
RED = (0.8, 0.1, 0.1)
BLOCK_HALF = 0.025
"""HookCollect's block: the 5 cm Fetch cube. The goal's z is its resting height."""


class HookCollectEnv(ReSkillFetchEnv):
    """Pull a 5 cm block (out of reach) to the goal with the hook; success within 5 cm."""

    layout = HOOK_LAYOUT
    extra_object = "hook"
    table_top = scene.HOOK_TABLE.top
    params: HookCollectParams

    def __init__(self, params: HookCollectParams | None = None, **kwargs):
        super().__init__(params if params is not None else self.default_params(), **kwargs)

    @classmethod
    def default_params(cls):
        return HookCollectParams()

    def _build_scene(self) -> mujoco.MjSpec:
        spec = scene.table_scene(type(self).__name__, scene.HOOK_TABLE)
        scene.add_hook(spec, (*HOOK_START, self.table_top + scene.HOOK_BAR_HALF[2]))
        self._add_object(spec)
        return spec

    def _add_object(self, spec: mujoco.MjSpec) -> None:
        scene.add_block(spec, "object0", BLOCK_HALF, self.params.block_mass, RED)

    def _object_rest_z(self) -> float:
        return self.table_top + BLOCK_HALF

    def _place_objects(self) -> None:
        p = self.params
        goal_xy = np.asarray(p.goal_xy)
        while True:
            xy = np.array([self.np_random.uniform(*p.object_x_range), self.np_random.uniform(*p.object_y_range)])
            if np.linalg.norm(xy - goal_xy) >= p.min_object_goal_distance:
                break
        self._set_free_joint("object0", [*xy, self._object_rest_z()])
        self._set_free_joint("hook", [*HOOK_START, self.table_top + scene.HOOK_BAR_HALF[2]])

    def _sample_goal(self) -> np.ndarray:
        p = self.params
        xy = np.asarray(p.goal_xy) + self.np_random.uniform(-p.goal_noise, p.goal_noise, 2)
        return np.array([*xy, self.table_top + BLOCK_HALF])

    def _is_success_now(self) -> bool:
        return self._object_xy_distance() < self.params.distance_threshold


class ComplexHookEnv(HookCollectEnv):
    """HookCollect with an object drawn per episode from a procedural set, and rigid bumps.

    Each *scene* of the set is one object (a box, an upright cylinder or an L/T compound of two
    boxes, with random size, mass and friction) plus its own 8-9 low bumps scattered between
    the object and the goal. Scenes are generated from ``scene_seed``; ``object_set`` picks the
    train or the disjoint held-out set. One compiled model per scene is built on first use and
    cached, and ``reset`` switches to the episode's scene (same robot and joints, so the state
    layout never changes).
    """

    params: ComplexHookParams

    @classmethod
    def default_params(cls):
        return ComplexHookParams()

    def __init__(self, params: ComplexHookParams | None = None, **kwargs):
        params = params if params is not None else self.default_params()
        self._scenes = objects.scene_set(params)
        self._scene_index = 0
        self._models: dict[int, tuple] = {}  # scene -> (model, data, model names)
        super().__init__(params, **kwargs)

    @property
    def scene_index(self) -> int:
        """The scene (object + bumps) of the current episode, an index into ``scenes``."""
        return self._scene_index

    @property
    def scenes(self) -> tuple[objects.SceneSpec, ...]:
        return self._scenes

    def _build_scene(self) -> mujoco.MjSpec:
        spec = super()._build_scene()
        objects.add_bumps(spec, self._scenes[self._scene_index].bumps, self.table_top)
        return spec

    def _add_object(self, spec: mujoco.MjSpec) -> None:
        objects.add_object(spec, "object0", self._scenes[self._scene_index].object)

    def _object_rest_z(self) -> float:
        return self.table_top + self._scenes[self._scene_index].object.rest_height

    def _switch_scene(self, index: int) -> None:
        if index == self._scene_index and getattr(self, "model", None) is not None:
            return
        self._models[self._scene_index] = (self.model, self.data, self._model_names)
        self._scene_index = index
        if index in self._models:
            self.model, self.data, self._model_names = self._models[index]
            self._cache_ids()
        else:
            self._load_model(self._build_scene().compile())
            self._utils.reset_mocap_welds(self.model, self.data)  # as _env_setup did for scene 0
            self._models[index] = (self.model, self.data, self._model_names)
        renderer = getattr(self, "mujoco_renderer", None)
        if renderer is not None:  # the renderer holds the model it was made for
            renderer.close()
            renderer.model, renderer.data = self.model, self.data
            renderer._viewers, renderer.viewer = {}, None

    def _reset_sim(self):
        self._switch_scene(int(self.np_random.integers(len(self._scenes))))
        return super()._reset_sim()
