"""What every scripted controller shares: proportional moves read from the flat observation."""

from __future__ import annotations

from typing import Mapping

import numpy as np

OPEN, CLOSE, HOLD = 1.0, -1.0, 0.0
"""The 4th action value: open the fingers, close them, keep them where they are."""


class Controller:
    """A reactive state machine: ``reset()`` at each new episode, then ``action = ctrl(obs)``.

    Reads only the flat observation, through ``layout`` (``pipeline.envs.layout``).
    """

    layout: Mapping[str, slice]

    def reset(self) -> None:
        """Forget everything about the previous episode."""

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _get(self, obs: np.ndarray, name: str) -> np.ndarray:
        return obs[self.layout[name]]

    @staticmethod
    def move(grip: np.ndarray, target: np.ndarray, gain: float, gripper: float) -> np.ndarray:
        """Proportional step of the gripper towards ``target``, clipped to the action box."""
        xyz = np.clip(gain * (np.asarray(target) - grip), -1.0, 1.0)
        return np.array([*xyz, gripper], dtype=np.float64)

    @staticmethod
    def idle(gripper: float = HOLD) -> np.ndarray:
        return np.array([0.0, 0.0, 0.0, gripper], dtype=np.float64)


def check_observation(obs: np.ndarray, layout: Mapping[str, slice], who: str) -> np.ndarray:
    obs = np.asarray(obs, dtype=np.float64)
    size = layout["goal"].stop
    if obs.shape != (size,):
        raise ValueError(f"{who} expects a flat observation of shape ({size},), got {obs.shape}")
    return obs
