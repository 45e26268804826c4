"""Reactive push (paper Algorithm 2; constants from the reference controller)."""

from __future__ import annotations

import numpy as np

from pipeline.controllers.base import CLOSE, Controller, check_observation
from pipeline.envs.layout import BLOCK_LAYOUT


class PushController(Controller):
    """Push the block to the goal with closed fingers.

    Push point: the block moved ``push_offset`` away from the goal and ``push_height`` up.
    1. block within ``done_threshold`` of the goal: stop.
    2. gripper at push height, behind the block and lined up with the goal (bearing error below
       ``max_bearing_error``): move towards the goal at that height (``push_gain``).
    3. gripper over the push point: descend onto it (``gain``).
    4. else: go ``approach_height`` above the push point (``gain``).
    """

    layout = BLOCK_LAYOUT

    def __init__(
        self,
        push_offset: float = 0.075,
        push_height: float = 0.005,
        approach_height: float = 0.1,
        done_threshold: float = 0.01,
        max_bearing_error: float = np.deg2rad(45.0),
        height_tolerance: float = 0.01,
        over_tolerance: float = 0.02,
        behind_distance: float = 0.1,
        gain: float = 10.0,
        push_gain: float = 5.0,
    ):
        self.push_offset = push_offset
        self.push_height = push_height
        self.approach_height = approach_height
        self.done_threshold = done_threshold
        self.max_bearing_error = max_bearing_error
        self.height_tolerance = height_tolerance
        self.over_tolerance = over_tolerance
        self.behind_distance = behind_distance
        self.gain = gain
        self.push_gain = push_gain

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = check_observation(obs, self.layout, type(self).__name__)
        grip = self._get(obs, "grip_pos")
        block = self._get(obs, "object_pos")
        goal = self._get(obs, "goal")
        to_goal = goal[:2] - block[:2]
        distance = np.linalg.norm(to_goal)
        if distance < self.done_threshold:
            return self.idle(CLOSE)
        direction = to_goal / distance
        push_point = np.array([*(block[:2] - self.push_offset * direction), block[2] + self.push_height])

        grip_to_block = block[:2] - grip[:2]
        behind = np.linalg.norm(grip_to_block) < self.behind_distance
        bearing = np.arccos(
            np.clip(np.dot(grip_to_block, direction) / (np.linalg.norm(grip_to_block) + 1e-9), -1, 1)
        )
        at_height = abs(grip[2] - push_point[2]) < self.height_tolerance
        if at_height and behind and bearing < self.max_bearing_error:
            target = np.array([goal[0], goal[1], push_point[2]])
            return self.move(grip, target, self.push_gain, CLOSE)
        if np.linalg.norm(grip[:2] - push_point[:2]) < self.over_tolerance:
            return self.move(grip, push_point, self.gain, CLOSE)
        above = push_point + np.array([0.0, 0.0, self.approach_height])
        return self.move(grip, above, self.gain, CLOSE)
