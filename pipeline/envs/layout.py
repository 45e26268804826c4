"""Index ranges of the flat observations (see the ``pipeline.envs`` docstring for the story).

Use these instead of magic indices: ``obs[BLOCK_LAYOUT["object_pos"]]``.
"""

from __future__ import annotations

from types import MappingProxyType


def _layout(*fields: tuple[str, int]) -> MappingProxyType:
    slices, start = {}, 0
    for name, width in fields:
        slices[name] = slice(start, start + width)
        start += width
    return MappingProxyType(slices)


# gymnasium-robotics' 25 Fetch features, in Fetch's order ("object" = the task object).
_FETCH_FEATURES = (
    ("grip_pos", 3),        # gripper site position (m, world frame)
    ("object_pos", 3),      # task object (block) position
    ("object_rel_pos", 3),  # object_pos - grip_pos
    ("gripper_state", 2),   # the two finger joint positions (m; ~0.05 open, ~0.024 on a 5 cm block)
    ("object_rot", 3),      # object orientation, xyz Euler angles (rad)
    ("object_velp", 3),     # object linear velocity relative to the gripper, times dt (m/step)
    ("object_velr", 3),     # object angular velocity times dt (rad/step)
    ("grip_velp", 3),       # gripper linear velocity times dt (m/step)
    ("gripper_vel", 2),     # finger joint velocities times dt
)

BLOCK_LAYOUT = _layout(*_FETCH_FEATURES, ("goal", 3))
"""BlockCollect, SlipperyPush, TableCleanup, PyramidStack: 28 values."""

HOOK_LAYOUT = _layout(
    *_FETCH_FEATURES,
    ("hook_pos", 3),        # the hook's grasp site on its bar
    ("hook_rot", 3),
    ("hook_velp", 3),       # relative to the gripper, times dt
    ("hook_velr", 3),
    ("hook_rel_pos", 3),    # hook_pos - grip_pos
    ("goal", 3),
)
"""HookCollect, ComplexHook: 43 values (the paper's 43-dim hook state)."""

BLOCK_OBS_DIM = BLOCK_LAYOUT["goal"].stop
HOOK_OBS_DIM = HOOK_LAYOUT["goal"].stop
FETCH_FEATURES_DIM = 25
"""The robot + object part that every layout starts with (Fetch's own observation)."""
GRIPPER = "grip_pos"
"""The field of the gripper's position, in every layout."""
