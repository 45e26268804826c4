"""The MuJoCo scenes, composed in Python with ``mujoco.MjSpec``.

Every scene starts from one small MJCF document (``_SCENE_XML``): floor, light, the goal marker,
a table, the gripper's two position actuators and, through ``<include>``, the *installed*
gymnasium-robotics Fetch robot (``robot.xml``) and its materials, meshes and welds
(``shared.xml``). The Fetch XMLs find their meshes through a relative ``meshdir``, so the document
is written with absolute paths to the installed package at load time; nothing is copied into
this repository. Task objects (blocks, tray, hook, procedural objects, bumps) are then added to
the spec with the helpers below, and ``spec.compile()`` gives the ``MjModel``.

Naming convention (the env code relies on it): a movable object called ``name`` is a body
``name`` with a free joint ``name:joint`` and a site ``name`` at its reference point.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import gymnasium_robotics
import mujoco
import numpy as np

ASSETS = Path(gymnasium_robotics.__file__).resolve().parent / "envs" / "assets"
FETCH_ASSETS = ASSETS / "fetch"
ROBOT_XML = FETCH_ASSETS / "robot.xml"
TIMESTEP = 0.002
"""MuJoCo timestep of every scene (s), as in gymnasium-robotics' Fetch scenes."""


@dataclass(frozen=True)
class Table:
    """A box table; ``top`` is the height of its surface."""

    centre_xy: tuple[float, float]
    half_size_xy: tuple[float, float]
    top: float = 0.4

    @property
    def half_height(self) -> float:
        return self.top / 2


# gymnasium-robotics' FetchPush/PickAndPlace table: 0.5 x 0.7 m in front of the robot.
BLOCK_TABLE = Table(centre_xy=(1.3, 0.75), half_size_xy=(0.25, 0.35))
# The hook scene of Silver et al. (2018): a 1.0 x 0.9 m table reaching further from the robot.
HOOK_TABLE = Table(centre_xy=(1.65, 0.75), half_size_xy=(0.5, 0.45))

_SCENE_XML = """<mujoco model="{model}">
  <compiler angle="radian" coordinate="local" meshdir="{assets}/stls/fetch"
            texturedir="{assets}/textures"/>
  <option timestep="{timestep}"><flag warmstart="enable"/></option>
  <include file="{fetch}/shared.xml"/>
  <worldbody>
    <geom name="floor0" pos="{floor_x} 0.75 0" size="{floor_hx} 0.7 1" type="plane" condim="3"
          material="floor_mat"/>
    <body name="floor0" pos="{floor_x} 0.75 0">
      <site name="target0" pos="0 0 0.5" size="0.02 0.02 0.02" rgba="1 0 0 1" type="sphere"/>
    </body>
    <include file="{fetch}/robot.xml"/>
    <body name="table0" pos="{table_x} {table_y} {table_z}">
      <geom name="table0" size="{table_hx} {table_hy} {table_z}" type="box" mass="2000"
            material="table_mat"/>
    </body>
    <light directional="true" ambient="0.2 0.2 0.2" diffuse="0.8 0.8 0.8" specular="0.3 0.3 0.3"
           castshadow="false" pos="0 0 4" dir="0 0 -1" name="light0"/>
  </worldbody>
  <actuator>
    <position ctrllimited="true" ctrlrange="0 0.2" joint="robot0:l_gripper_finger_joint"
              kp="30000" name="robot0:l_gripper_finger_joint" user="1"/>
    <position ctrllimited="true" ctrlrange="0 0.2" joint="robot0:r_gripper_finger_joint"
              kp="30000" name="robot0:r_gripper_finger_joint" user="1"/>
  </actuator>
</mujoco>
"""


def table_scene(model: str, table: Table) -> mujoco.MjSpec:
    """The robot in front of ``table``, with no task objects yet."""
    floor_x = 0.8 if table is BLOCK_TABLE else table.centre_xy[0] - 0.23
    xml = _SCENE_XML.format(
        model=model,
        assets=ASSETS,
        fetch=FETCH_ASSETS,
        timestep=TIMESTEP,
        floor_x=floor_x,
        floor_hx=0.85 if table is BLOCK_TABLE else 1.0,
        table_x=table.centre_xy[0],
        table_y=table.centre_xy[1],
        table_z=table.half_height,
        table_hx=table.half_size_xy[0],
        table_hy=table.half_size_xy[1],
    )
    return mujoco.MjSpec.from_string(xml)


def _rgba(color) -> list[float]:
    return list(color) if len(color) == 4 else [*color, 1.0]


def add_free_body(spec: mujoco.MjSpec, name: str, pos, damping: float = 0.01) -> mujoco.MjsBody:
    """A body with a free joint ``name:joint`` and a reference site ``name`` at its origin."""
    body = spec.worldbody.add_body(name=name, pos=list(pos))
    body.add_joint(name=f"{name}:joint", type=mujoco.mjtJoint.mjJNT_FREE, damping=damping)
    body.add_site(
        name=name, pos=[0, 0, 0], size=[0.01, 0.01, 0.01], rgba=[1, 0, 0, 0.5],
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
    )
    return body


def add_block(
    spec: mujoco.MjSpec, name: str, half_size: float, mass: float, rgba, pos=(0.0, 0.0, 0.0)
) -> mujoco.MjsBody:
    """A free cube of edge ``2 * half_size`` (the Fetch block: condim 3, damping 0.01)."""
    body = add_free_body(spec, name, pos)
    body.add_geom(
        name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=[half_size] * 3, mass=mass,
        condim=3, rgba=_rgba(rgba),
    )
    return body


def add_tray(
    spec: mujoco.MjSpec,
    centre_xy,
    table_top: float,
    base_half_size: float,
    base_half_height: float,
    wall_distance: float,
    wall_half_length: float,
    wall_tilt: float,
) -> None:
    """A static tray: a square base and four side boards leaning outwards by ``wall_tilt``.

    Each board is a thin box whose lower edge sits on the base's rim; its centre is
    ``wall_distance`` from the tray centre, so with the default tilt the rim stands ~5 cm above
    the base and ~6 cm above the table: too high for a block carried 3 cm above the table.
    """
    thickness = 0.004  # half-thickness of a side board (m)
    tray = spec.worldbody.add_body(name="tray", pos=[*centre_xy, table_top])
    tray.add_geom(
        name="tray_base", type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[base_half_size, base_half_size, base_half_height],
        pos=[0, 0, base_half_height], rgba=[0.55, 0.35, 0.2, 1],
    )
    rise = wall_half_length * np.cos(wall_tilt)
    z = 2 * base_half_height + rise
    half_width = wall_distance + wall_half_length * np.sin(wall_tilt)  # covers the corners
    for k, (dx, dy) in enumerate(((1, 0), (-1, 0), (0, 1), (0, -1))):
        # An unrotated board stands upright with its normal along y; lean its top outwards
        # (about its long axis x), then turn it to face (dx, dy).
        lean, yaw, quat = np.zeros(4), np.zeros(4), np.zeros(4)
        mujoco.mju_axisAngle2Quat(lean, [1.0, 0.0, 0.0], -wall_tilt)
        mujoco.mju_axisAngle2Quat(yaw, [0.0, 0.0, 1.0], np.arctan2(-dx, dy))
        mujoco.mju_mulQuat(quat, yaw, lean)
        tray.add_geom(
            name=f"tray_wall{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[half_width, thickness, wall_half_length],
            pos=[dx * wall_distance, dy * wall_distance, z], quat=list(quat),
            rgba=[0.55, 0.35, 0.2, 1],
        )


# The hook of Silver et al. (2018): a 0.8 m bar with a 0.2 m head at its far end.
HOOK_BAR_HALF = (0.4, 0.015, 0.015)
HOOK_HEAD_HALF = (0.015, 0.1, 0.015)
HOOK_HEAD_POS = (0.4, 0.085, 0.0)
HOOK_SITE_X = -0.25
"""The hook's reference site (and grasp point) on the bar, from the bar's centre (m)."""


def add_hook(spec: mujoco.MjSpec, pos, mass_each: float = 2.0) -> mujoco.MjsBody:
    """The hook as a free body; its site ``hook`` is the grasp point on the bar."""
    hook = spec.worldbody.add_body(name="hook", pos=list(pos))
    hook.add_joint(name="hook:joint", type=mujoco.mjtJoint.mjJNT_FREE, damping=0.01)
    for name, size, gpos in (
        ("hook_base", HOOK_BAR_HALF, (0.0, 0.0, 0.0)),
        ("hook_head", HOOK_HEAD_HALF, HOOK_HEAD_POS),
    ):
        hook.add_geom(
            name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(size), pos=list(gpos),
            mass=mass_each, condim=3, rgba=[0.2, 0.2, 0.2, 1],
        )
    hook.add_site(
        name="hook", pos=[HOOK_SITE_X, 0, 0], size=[0.005] * 3, rgba=[1, 0, 0, 1],
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
    )
    return hook


def set_friction(model: mujoco.MjModel, sliding: float, torsional: float, rolling: float) -> None:
    """Set the friction of every geom (MuJoCo takes the larger of the two geoms in a contact)."""
    model.geom_friction[:] = (sliding, torsional, rolling)


BLOCK_GRIPPER_START_XY = (1.3419, 0.7491)
"""Where Fetch's start routine puts the gripper over the block table (measured; the envs read
the exact value from the simulation as ``initial_gripper_xpos``)."""


def on_block_table(xy, margin: float) -> bool:
    """Is ``xy`` on the block table with ``margin`` to spare?"""
    t = BLOCK_TABLE
    return bool(np.all(np.abs(np.asarray(xy) - t.centre_xy) <= np.asarray(t.half_size_xy) - margin))
