"""Pick and place that carries the block low: at most 3 cm above the table by default (Alg. 3)."""

from __future__ import annotations

import numpy as np

from pipeline.controllers.base import CLOSE, HOLD, OPEN, Controller, check_observation
from pipeline.envs.layout import BLOCK_LAYOUT


class PickAndPlaceController(Controller):
    """Grasp the block, carry it low to the goal, release it there.

    1. block within ``done_threshold`` (xy) of the goal: open the fingers (release) and stop.
    2. block grasped (inside the fingers, fingers closed on it): carry it to the goal, its
       bottom at most ``max_lift`` above the table (the paper: the controller never lifts the
       block more than 3 cm, which is why it fails on TableCleanup and PyramidStack).
    3. block between the open fingers: close them.
    4. gripper over the block: open the fingers, then descend to the grasp point
       (``grasp_offset`` below the block centre).
    5. else: go ``approach_height`` above the block.

    The table height is the block's height in the first observation of the episode (it starts
    resting on the table), so the controller reads nothing but observations.
    """

    layout = BLOCK_LAYOUT

    def __init__(
        self,
        gain: float = 10.0,
        grasp_offset: float = -0.005,
        approach_height: float = 0.1,
        max_lift: float = 0.03,
        done_threshold: float = 0.02,
        over_tolerance: float = 0.01,
        inside_tolerance: float = 0.01,
        open_width: float = 0.045,
        closed_width: float = 0.027,
    ):
        self.gain = gain
        self.grasp_offset = grasp_offset
        self.approach_height = approach_height
        self.max_lift = max_lift
        self.done_threshold = done_threshold
        self.over_tolerance = over_tolerance
        self.inside_tolerance = inside_tolerance
        self.open_width = open_width
        self.closed_width = closed_width
        self.reset()

    def reset(self) -> None:
        self._rest_z = None

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = check_observation(obs, self.layout, type(self).__name__)
        grip = self._get(obs, "grip_pos")
        block = self._get(obs, "object_pos")
        goal = self._get(obs, "goal")
        fingers = self._get(obs, "gripper_state")
        if self._rest_z is None:
            self._rest_z = float(block[2])

        if np.linalg.norm(goal[:2] - block[:2]) < self.done_threshold:
            return self.idle(OPEN)
        grasp_point = block + np.array([0.0, 0.0, self.grasp_offset])
        inside = np.linalg.norm(grip - grasp_point) < self.inside_tolerance
        closed = np.all(fingers < self.closed_width)
        if inside and closed:
            # carried low whatever the goal's height: never above rest + max_lift
            carry_z = self._rest_z + self.max_lift
            target = np.array([goal[0], goal[1], carry_z + self.grasp_offset])
            return self.move(grip, target, self.gain, CLOSE)
        if inside:
            return self.idle(CLOSE)
        if np.linalg.norm(grip[:2] - grasp_point[:2]) < self.over_tolerance:
            if np.any(fingers < self.open_width):
                return self.idle(OPEN)
            return self.move(grip, grasp_point, self.gain, OPEN)
        above = grasp_point + np.array([0.0, 0.0, self.approach_height])
        return self.move(grip, above, self.gain, HOLD)
