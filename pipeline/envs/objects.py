"""Procedural objects and bumps of ComplexHook, generated from a seed.

The original ComplexHook (Silver et al. 2018) drew ~1000 scene files with meshes from an
archive that is not available; here every scene is generated: one object built from primitives
(a box, an upright cylinder, or an L/T compound of two boxes) with random size, mass and
friction, and 8-9 low rigid bumps on the table between the object and the goal. The train and
held-out sets come from two independent child streams of ``numpy.random.SeedSequence
(scene_seed)``, so they are disjoint and each is reproducible on its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from pipeline.envs.params import ComplexHookParams

SET_NAMES = ("train", "held_out")
# Where bumps go (world xy, m): the strip the object is dragged through, between the goal
# (x ~ 1.6-1.7) and the object's start (x >= 1.75); the start region itself stays clear.
BUMP_X = (1.5, 1.72)
BUMP_Y = (0.6, 0.9)
_GEOM = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER}


@dataclass(frozen=True)
class Part:
    kind: str               # "box" or "cylinder"
    size: tuple[float, ...]  # MuJoCo geom size (half-extents; cylinder: radius, half-height)
    pos: tuple[float, float, float]


@dataclass(frozen=True)
class ObjectSpec:
    shape: str              # "box", "cylinder", "L", "T"
    parts: tuple[Part, ...]
    mass: float
    friction: float
    rest_height: float      # height of the body origin above the table when resting (m)
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class BumpSpec:
    kind: str
    size: tuple[float, ...]
    xy: tuple[float, float]


@dataclass(frozen=True)
class SceneSpec:
    object: ObjectSpec
    bumps: tuple[BumpSpec, ...]


def _object(rng: np.random.Generator, p: ComplexHookParams) -> ObjectSpec:
    lo, hi = p.object_size_range
    shape = str(rng.choice(["box", "cylinder", "L", "T"]))
    h = float(rng.uniform(lo, hi))  # half-height, shared by all parts
    if shape == "box":
        parts = (Part("box", (rng.uniform(lo, hi), rng.uniform(lo, hi), h), (0.0, 0.0, 0.0)),)
    elif shape == "cylinder":
        parts = (Part("cylinder", (rng.uniform(lo, hi), h), (0.0, 0.0, 0.0)),)
    else:
        # a main bar along x and a second box sticking out in +y (L: at one end, T: centred)
        ax, ay = rng.uniform(lo, hi), rng.uniform(lo / 2, lo)
        bx, by = rng.uniform(lo / 2, lo), rng.uniform(lo, hi)
        bx_pos = ax - bx if shape == "L" else 0.0
        parts = (
            Part("box", (ax, ay, h), (0.0, 0.0, 0.0)),
            Part("box", (bx, by, h), (bx_pos, ay + by, 0.0)),
        )
    parts = tuple(
        Part(q.kind, tuple(float(v) for v in q.size), tuple(float(v) for v in q.pos)) for q in parts
    )
    return ObjectSpec(
        shape=shape,
        parts=parts,
        mass=float(rng.uniform(*p.object_mass_range)),
        friction=float(rng.uniform(*p.object_friction_range)),
        rest_height=h,
        rgba=(*(float(c) for c in rng.uniform(0.2, 0.9, 3)), 1.0),
    )


def _bumps(rng: np.random.Generator, p: ComplexHookParams) -> tuple[BumpSpec, ...]:
    n = int(rng.integers(p.bumps_range[0], p.bumps_range[1] + 1))
    bumps = []
    for _ in range(n):
        kind = str(rng.choice(["box", "cylinder"]))
        half_h = float(rng.uniform(*p.bump_half_height_range))
        r = float(rng.uniform(*p.bump_half_size_range))
        size = (r, float(rng.uniform(*p.bump_half_size_range)), half_h) if kind == "box" else (r, half_h)
        xy = (float(rng.uniform(*BUMP_X)), float(rng.uniform(*BUMP_Y)))
        bumps.append(BumpSpec(kind, size, xy))
    return tuple(bumps)


def scene_set(p: ComplexHookParams, which: str | None = None) -> tuple[SceneSpec, ...]:
    """The ``n_objects`` scenes of the train or held-out set (default: ``p.object_set``)."""
    which = p.object_set if which is None else which
    if which not in SET_NAMES:
        raise ValueError(f"object set {which!r}: allowed are {', '.join(SET_NAMES)}")
    stream = np.random.SeedSequence(p.scene_seed).spawn(len(SET_NAMES))[SET_NAMES.index(which)]
    scenes = []
    for child in stream.spawn(p.n_objects):
        rng = np.random.default_rng(child)
        scenes.append(SceneSpec(_object(rng, p), _bumps(rng, p)))
    return tuple(scenes)


def add_object(spec: mujoco.MjSpec, name: str, obj: ObjectSpec) -> None:
    """The object as a free body (origin at its centre) with mass split by part volume."""
    volumes = [np.prod(q.size) * (8 if q.kind == "box" else 2 * np.pi) for q in obj.parts]
    body = spec.worldbody.add_body(name=name, pos=[0, 0, 0])
    body.add_joint(name=f"{name}:joint", type=mujoco.mjtJoint.mjJNT_FREE, damping=0.01)
    for k, (q, v) in enumerate(zip(obj.parts, volumes)):
        body.add_geom(
            name=name if k == 0 else f"{name}_part{k}", type=_GEOM[q.kind], size=list(q.size),
            pos=list(q.pos), mass=obj.mass * v / sum(volumes), condim=3,
            friction=[obj.friction, 5e-3, 1e-4], rgba=list(obj.rgba),
        )
    body.add_site(
        name=name, pos=[0, 0, 0], size=[0.01] * 3, rgba=[1, 0, 0, 0.5],
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
    )


def add_bumps(spec: mujoco.MjSpec, bumps: tuple[BumpSpec, ...], table_top: float) -> None:
    """Static bumps standing on the table (part of the world body: rigid, immovable)."""
    for k, b in enumerate(bumps):
        spec.worldbody.add_geom(
            name=f"bump{k}", type=_GEOM[b.kind], size=list(b.size),
            pos=[*b.xy, table_top + b.size[-1]], rgba=[0.45, 0.45, 0.5, 1], condim=3,
        )
