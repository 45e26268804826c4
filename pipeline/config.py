"""Typed parameters: the one place that reads ``params.yaml`` and rejects bad input.

``params.yaml`` holds the default (laptop) scale. ``params/<scale>.yaml`` files are overlays: they
may only change keys that ``params.yaml`` already has, and the top-level ``scale`` key picks which
overlay is merged in (``make run SCALE=smoke`` sets it). Every section is a frozen pydantic model
that forbids unknown keys, so a typo anywhere stops a stage before any work starts, with a message
that names the key, the value and what is allowed.

Sections are added by the part of the pipeline that owns them; keep each one next to its siblings
in the order the data flows (run, envs, noise, collect, skills, rl, report).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_PARAMS = REPO_ROOT / "params.yaml"
SCALES = ("default", "smoke", "paper")

PositiveInt = Annotated[int, Field(gt=0)]
NonNegativeInt = Annotated[int, Field(ge=0)]
PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]
UnitFloat = Annotated[float, Field(ge=0, le=1)]


class Section(BaseModel):
    """Base of every parameter section: unknown keys and type coercion are errors."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


# ---------------------------------------------------------------------------------------------
# run: what every stage shares
# ---------------------------------------------------------------------------------------------


class RunParams(Section):
    seed: NonNegativeInt = 0
    """Root seed; every stage derives its own streams from it (numpy SeedSequence spawn keys)."""
    num_cpus: PositiveInt | None = None
    """CPUs for the embedded Ray cluster; null = all of this machine. Ignored with RAY_ADDRESS."""


# ---------------------------------------------------------------------------------------------
# envs: task parameters of the six environments (pipeline/envs)
# ---------------------------------------------------------------------------------------------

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
    # reference config: 50 steps; the paper says 100
    max_episode_steps: PositiveInt = 50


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

    object_set: Literal["train", "held_out"] = "held_out"
    """Which of the two disjoint object sets episodes draw from."""
    n_objects: PositiveInt = 24
    """Objects (each with its own bumps) per set."""
    scene_seed: NonNegativeInt = 0
    """Seeds both object sets and their bumps."""
    object_size_range: Range = (0.02, 0.04)
    """Half-extent of each primitive (m)."""
    object_mass_range: Range = (0.5, 5.0)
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


# ---------------------------------------------------------------------------------------------
# noise + collect: Perlin noise and the collection stage (pipeline/noise.py, pipeline/collect.py)
# ---------------------------------------------------------------------------------------------

class NoiseParams(Section):
    """Seeded 1-D Perlin noise added to the controllers' actions (pipeline/noise.py).

    Default chosen by measuring skill diversity (README, "Data collection"). The reference code's
    setting is ``octaves=3, period=1000, amplitude=0.5, random_phase=false``: sampled at
    step/1000 it is a drift of a few hundredths of an action unit per episode.
    """

    octaves: PositiveInt = 2
    """Octaves summed; octave k runs 2**k times faster with weight persistence**k."""
    period: PositiveFloat = 20.0
    """Env steps per noise period of the first (slowest) octave."""
    amplitude: NonNegativeFloat = 0.3
    """Peak absolute noise in action units (the octave sum is normalised to [-1, 1] first)."""
    persistence: PositiveFloat = 0.5
    """Weight ratio between consecutive octaves."""
    random_phase: bool = True
    """Start each octave and channel at a random point of its lattice (false: at a lattice
    point, where Perlin noise is 0: the noise then starts at 0 as in the reference code)."""
    channels: list[bool] = Field(default=[True, True, True, False], min_length=1)
    """Per action channel: add noise or not (x, y, z on; the gripper off)."""


class DatasetParams(Section):
    """One collected data set: the env it is collected in and the controllers that act."""

    env: str
    """Gymnasium id of the collection env (``pipeline.envs.ENV_IDS``)."""
    controllers: dict[str, PositiveFloat] = Field(min_length=1)
    """Controller name (``pipeline.controllers.CONTROLLERS``) -> relative weight of being
    drawn for an episode (the paper: push and pick-and-place with probability 1/2 each)."""
    episodes: PositiveInt
    """Episodes to run (kept trajectories are fewer, see ``collect.horizon``/``keep_failed``)."""


class CollectParams(Section):
    datasets: dict[str, DatasetParams] = {
        "block": DatasetParams(
            env="ReSkill/BlockCollect-v0",
            controllers={"push": 1.0, "pick_and_place": 1.0},
            episodes=4000,
        ),
        "hook": DatasetParams(env="ReSkill/HookCollect-v0", controllers={"hook": 1.0}, episodes=2000),
    }
    """The data sets; ``collect@<name>`` in dvc.yaml runs one of them."""
    horizon: PositiveInt = 10
    """Skill horizon H: a trajectory is kept only if it is longer than H steps."""
    keep_failed: bool = True
    """Keep trajectories whose episode did not succeed (they carry ``success = false``)."""
    stop_on_success: bool = True
    """End a trajectory at the first step the env reports success (the rest is idling)."""
    episodes_per_shard: PositiveInt = 1000
    """Episode indices per Parquet shard (fixed contiguous ranges; the unit of resumption)."""
    episodes_per_task: PositiveInt = 10
    """Episodes per unit of work sent to an actor (scheduling only, not the data)."""
    num_actors: PositiveInt | None = None
    """Collection actors; null = one per CPU of the Ray cluster. Does not change the data."""


# ---------------------------------------------------------------------------------------------
# the whole file
# ---------------------------------------------------------------------------------------------


class Params(Section):
    scale: Literal["default", "smoke", "paper"] = "default"
    run: RunParams = RunParams()
    envs: EnvsParams = EnvsParams()
    noise: NoiseParams = NoiseParams()
    collect: CollectParams = CollectParams()


class ParamsError(ValueError):
    """A parameter file is unreadable, has an unknown key, or a value out of range."""


def load_params(path: str | Path = DEFAULT_PARAMS, scale: str | None = None) -> Params:
    """Read ``path``, merge the overlay of its (or the given) scale, validate, return it typed."""
    path = Path(path)
    base = _read_yaml(path)
    scale = scale if scale is not None else base.get("scale", "default")
    if scale not in SCALES:
        raise ParamsError(f"{path}: scale = {scale!r}: allowed values are {', '.join(SCALES)}")
    overlay_path = path.parent / "params" / f"{scale}.yaml"
    merged = _merge(dict(base, scale=scale), _read_yaml(overlay_path), overlay_path, ())
    try:
        return Params.model_validate(merged)
    except ValidationError as err:
        raise ParamsError(_describe(err, path, scale)) from None


def load_or_exit(path: str | Path = DEFAULT_PARAMS) -> Params:
    """For stages: the validated parameters, or a one-paragraph error and exit status 2."""
    try:
        return load_params(path)
    except ParamsError as err:
        print(f"error: bad parameters\n{err}", file=sys.stderr)
        raise SystemExit(2) from None


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ParamsError(f"parameter file {path} does not exist") from None
    except yaml.YAMLError as err:
        raise ParamsError(f"{path} is not valid YAML: {err}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ParamsError(f"{path}: the top level must be a mapping, got {type(data).__name__}")
    return data


def _merge(base: dict, overlay: dict, overlay_path: Path, where: tuple) -> dict:
    """Deep-merge ``overlay`` into ``base``; an overlay may not invent keys."""
    merged = dict(base)
    for key, value in overlay.items():
        here = ".".join(map(str, (*where, key)))
        if key not in base:
            known = ", ".join(sorted(map(str, base))) or "(none)"
            raise ParamsError(
                f"{overlay_path}: unknown key {here!r}: an overlay may only change keys that "
                f"params.yaml has; known here: {known}"
            )
        if isinstance(value, dict) and isinstance(base[key], dict):
            merged[key] = _merge(base[key], value, overlay_path, (*where, key))
        else:
            merged[key] = value
    return merged


def _describe(err: ValidationError, path: Path, scale: str) -> str:
    source = str(path) if scale == "default" else f"{path} + params/{scale}.yaml"
    lines = []
    for e in err.errors():
        key = ".".join(str(part) for part in e["loc"]) or "(top level)"
        if e["type"] == "extra_forbidden":
            lines.append(f"  {key} = {e['input']!r}: unknown key ({_allowed_keys(e['loc'])})")
        else:
            lines.append(f"  {key} = {e['input']!r}: {e['msg']}")
    return f"{source}: {len(lines)} invalid parameter(s)\n" + "\n".join(lines)


def _allowed_keys(loc: tuple) -> str:
    """The keys allowed beside an unknown one, found by walking the model along ``loc``."""
    model: Any = Params
    for part in loc[:-1]:
        field = getattr(model, "model_fields", {}).get(part)
        if field is None:
            # inside a dict of sections (e.g. per-env parameters): the value type is the model
            args = getattr(model, "__args__", ())
            model = args[-1] if args else None
            if model is None:
                return "see params.yaml"
            continue
        model = field.annotation
        args = [a for a in getattr(model, "__args__", ()) if isinstance(a, type)]
        if not (isinstance(model, type) and issubclass(model, BaseModel)) and args:
            model = args[-1]
    fields = getattr(model, "model_fields", None)
    return "allowed: " + ", ".join(fields) if fields else "see params.yaml"


def set_scale(scale: str, path: str | Path = DEFAULT_PARAMS) -> None:
    """Rewrite the ``scale:`` line of ``path`` in place (comments kept), after validating."""
    path = Path(path)
    load_params(path, scale=scale)  # refuse a scale whose merged parameters are invalid
    text = path.read_text()
    new, count = re.subn(r"(?m)^scale:.*$", f"scale: {scale}", text, count=1)
    if count == 0:
        new = f"scale: {scale}\n" + text
    if new != text:
        tmp = path.with_suffix(".yaml.tmp")
        tmp.write_text(new)
        tmp.replace(path)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m pipeline.config", description="Check or switch the pipeline's parameters."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    check = sub.add_parser("check", help="validate params.yaml (+ its scale overlay), print them")
    check.add_argument("--params", default=str(DEFAULT_PARAMS))
    switch = sub.add_parser("set-scale", help="set the scale that params.yaml selects")
    switch.add_argument("scale", choices=SCALES)
    switch.add_argument("--params", default=str(DEFAULT_PARAMS))
    args = parser.parse_args(argv)
    try:
        if args.command == "check":
            print(yaml.safe_dump(load_params(args.params).model_dump(), sort_keys=False), end="")
        else:
            set_scale(args.scale, args.params)
            print(f"{args.params}: scale = {args.scale}")
    except ParamsError as err:
        print(f"error: bad parameters\n{err}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
