"""Task parameters of the six environments: ``params.yaml`` section ``envs`` (one sub-section
per task, ``pipeline.envs.TASKS`` names which), composed into ``pipeline.config.Params``.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from pipeline.sections import NonNegativeFloat, NonNegativeInt, PositiveFloat, PositiveInt, Section

# Each task's physics and rules. Defaults follow /work/shared/REFERENCE.md (section 2); where the
# paper and the reference code differ the comment says which value is which. Scene geometry
# that is not a task parameter (the robot, the table, the hook) lives in pipeline/envs/scene.py.

XY = Annotated[tuple[float, float], Field(strict=False)]
"""An (x, y) pair; YAML lists are accepted."""
Range = Annotated[tuple[float, float], Field(strict=False)]
"""A closed (low, high) interval; YAML lists are accepted."""


class EnvTaskParams(Section):
    """What every task has: episode length, physics substeps per step, success distance."""

    max_episode_steps: PositiveInt = 50
    n_substeps: PositiveInt = 20
    """MuJoCo substeps of 0.002 s per env step (20 = 25 Hz)."""
    distance_threshold: PositiveFloat = 0.03
    """Success when the object's xy is this close to the goal (m)."""


class BlockCollectParams(EnvTaskParams):
    """Data collection for push and pick-and-place: one 5 cm cube, random block and goal."""

    block_half_size: PositiveFloat = 0.025
    block_mass: PositiveFloat = 2.0
    obj_range: PositiveFloat = 0.15
    """Block xy drawn uniformly within this of the gripper's start (Fetch's obj_range)."""
    target_range: PositiveFloat = 0.15
    """Goal xy drawn uniformly within this of the gripper's start (on the table)."""
    min_block_gripper_distance: NonNegativeFloat = 0.1
    min_goal_block_distance: NonNegativeFloat = 0.05
    """Rejects goals that start solved (not in the reference code, which allows them)."""


class SlipperyPushParams(BlockCollectParams):
    """Push to a fixed goal with every geom's friction lowered; fingers locked."""

    goal_offset: XY = (0.0, 0.0)
    """The fixed goal, as an xy offset from the gripper's start position (m)."""
    sliding_friction: PositiveFloat = 0.25
    """MuJoCo default 1.0."""
    torsional_friction: PositiveFloat = 5e-3
    rolling_friction: PositiveFloat = 1e-4
    max_episode_steps: PositiveInt = 100
    """The paper and the reference's gym registration: 100; the reference's RL config: 50."""


class TableCleanupParams(BlockCollectParams):
    """Put the block into a rigid tray (unseen at collection time)."""

    tray_offset: XY = (0.0, 0.12)
    """Tray centre as an xy offset from the gripper's start position (m)."""
    tray_base_half_size: PositiveFloat = 0.12
    tray_base_half_height: PositiveFloat = 0.008
    wall_distance: PositiveFloat = 0.14
    """Distance of each side board's centre from the tray centre (m)."""
    wall_half_length: PositiveFloat = 0.035
    """Half the board's length along its slope (m)."""
    wall_tilt: PositiveFloat = 0.84
    """Outward lean of each side board from the vertical (rad)."""
    height_tolerance: PositiveFloat = 0.01
    """Success needs the block's centre at most this below resting height on the base (m)."""
    # the reference shapes the reward with the gripper height after success; paper (and we): 0/1


class PyramidStackParams(BlockCollectParams):
    """Put the 5 cm red cube on top of a 7 cm blue cube."""

    blue_half_size: PositiveFloat = 0.035
    blue_mass: PositiveFloat = 10.0
    distance_threshold: PositiveFloat = 0.04
    """Red block's xy within this of the blue block's top centre."""
    height_tolerance: PositiveFloat = 0.01
    """Red block's centre within this of resting height on the blue block (m)."""
    min_blocks_distance: PositiveFloat = 0.12
    # the reference runs 50 substeps per step (10 Hz) for this task; 20 elsewhere
    n_substeps: PositiveInt = 50


class HookCollectParams(EnvTaskParams):
    """Data collection for hook skills: grasp a hook, pull an out-of-reach block to the goal."""

    max_episode_steps: PositiveInt = 100
    distance_threshold: PositiveFloat = 0.05
    goal_xy: XY = (1.65, 0.75)
    goal_noise: NonNegativeFloat = 0.05
    object_x_range: Range = (1.75, 1.9)
    object_y_range: Range = (0.7, 0.8)
    min_object_goal_distance: NonNegativeFloat = 0.1
    block_mass: PositiveFloat = 2.0


class ComplexHookParams(HookCollectParams):
    """Hook with procedurally generated unseen objects and rigid bumps on the table."""

    object_set: Literal["train", "held_out"] = "train"
    """Which of the two disjoint object sets episodes draw from: RL trains on ``train``, and
    ``rl.tasks.complex_hook.evaluate_on`` evaluates on ``held_out`` as well."""
    n_objects: PositiveInt = 24
    """Objects (each with its own bumps) per set."""
    scene_seed: NonNegativeInt = 0
    """Seeds both object sets and their bumps."""
    object_size_range: Range = (0.02, 0.04)
    """Half-extent of each primitive (m)."""
    object_mass_range: Range = (0.5, 10.0)
    object_friction_range: Range = (0.4, 1.2)
    bumps_range: tuple[PositiveInt, PositiveInt] = Field((8, 9), strict=False)
    """Number of bumps per scene, inclusive."""
    bump_half_height_range: Range = (0.002, 0.005)
    bump_half_size_range: Range = (0.01, 0.03)


class EnvsParams(Section):
    block_collect: BlockCollectParams = BlockCollectParams()
    slippery_push: SlipperyPushParams = SlipperyPushParams()
    table_cleanup: TableCleanupParams = TableCleanupParams()
    pyramid_stack: PyramidStackParams = PyramidStackParams()
    hook_collect: HookCollectParams = HookCollectParams()
    complex_hook: ComplexHookParams = ComplexHookParams()
