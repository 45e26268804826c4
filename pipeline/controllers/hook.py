"""Reactive hook controller (paper Algorithm 4, after Silver et al. 2018)."""

from __future__ import annotations

import numpy as np

from pipeline.controllers.base import CLOSE, HOLD, OPEN, Controller, check_observation
from pipeline.envs.layout import HOOK_LAYOUT


class HookController(Controller):
    """Grasp the hook, put its head behind the object, sweep the object to the goal.

    1. object within ``done_threshold`` of the goal: stop.
    2. hook not grasped: grasp it at its site on the bar (over it: open, descend; between the
       fingers: close).
    3. hook not yet behind the object: move it (``gain``) to ``behind`` metres behind the
       object in x and ``aside`` to the side in y, at ``sweep_height``.
    4. else: sweep towards the goal at constant speed ``sweep_speed`` (action units).
    """

    layout = HOOK_LAYOUT

    def __init__(
        self,
        gain: float = 10.0,
        done_threshold: float = 0.01,
        grasp_offset: float = 0.005,
        approach_height: float = 0.1,
        over_tolerance: float = 0.01,
        inside_tolerance: float = 0.015,
        open_width: float = 0.045,
        closed_width: float = 0.02,
        behind: float = 0.5,
        aside: float = 0.05,
        sweep_height: float = 0.43,
        align_tolerance: float = 0.1,
        sweep_speed: float = 0.4,
    ):
        self.gain = gain
        self.done_threshold = done_threshold
        self.grasp_offset = grasp_offset
        self.approach_height = approach_height
        self.over_tolerance = over_tolerance
        self.inside_tolerance = inside_tolerance
        self.open_width = open_width
        self.closed_width = closed_width
        self.behind = behind
        self.aside = aside
        self.sweep_height = sweep_height
        self.align_tolerance = align_tolerance
        self.sweep_speed = sweep_speed

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = check_observation(obs, self.layout, type(self).__name__)
        grip = self._get(obs, "grip_pos")
        obj = self._get(obs, "object_pos")
        hook = self._get(obs, "hook_pos")
        goal = self._get(obs, "goal")
        fingers = self._get(obs, "gripper_state")

        to_goal = goal[:2] - obj[:2]
        if np.linalg.norm(to_goal) < self.done_threshold:
            return self.idle(CLOSE)

        grasp_point = hook + np.array([0.0, 0.0, self.grasp_offset])
        inside = np.linalg.norm(grip - grasp_point) < self.inside_tolerance
        if not (inside and np.all(fingers < self.closed_width)):
            return self._grasp(grip, grasp_point, fingers, inside)

        target = np.array([obj[0] - self.behind, obj[1] - self.aside, self.sweep_height])
        if hook[0] >= target[0] + self.align_tolerance or hook[1] + self.align_tolerance <= target[1]:
            return self.move(grip, target, self.gain, CLOSE)

        direction = to_goal / np.linalg.norm(to_goal)
        return np.array([*(self.sweep_speed * direction), 0.0, CLOSE])

    def _grasp(self, grip, grasp_point, fingers, inside) -> np.ndarray:
        if inside:
            return self.idle(CLOSE)
        if np.linalg.norm(grip[:2] - grasp_point[:2]) < self.over_tolerance:
            if np.any(fingers < self.open_width):
                return self.idle(OPEN)
            return self.move(grip, grasp_point, self.gain, OPEN)
        above = grasp_point + np.array([0.0, 0.0, self.approach_height])
        return self.move(grip, above, self.gain, HOLD)
