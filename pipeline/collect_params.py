"""Parameters of the collection stage (``params.yaml`` sections ``collect``), next to
``pipeline/collect.py``: which data sets exist, the env and controllers of each, and how their
trajectories are kept and sharded."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, field_validator

from pipeline.sections import (
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    Problem,
    Section,
)


class DatasetParams(Section):
    """One collected data set: the env it is collected in and the controllers that act."""

    env: str
    """Gymnasium id of the collection env (``pipeline.envs.ENV_IDS``)."""
    controllers: dict[str, PositiveFloat] = Field(min_length=1)
    """Controller name (``pipeline.controllers.CONTROLLERS``) -> relative weight of being
    drawn for an episode (the paper: push and pick-and-place with probability 1/2 each)."""
    episodes: PositiveInt
    """Episodes to run (kept trajectories are fewer, see ``collect.horizon``/``keep_failed``)."""
    carry_height: Annotated[tuple[NonNegativeFloat, NonNegativeFloat], Field(strict=False)] = (
        0.03, 0.03)
    """(low, high), m: how far above the table ``pick_and_place`` carries the block, drawn
    uniformly per episode. The paper's controller never lifts it more than 3 cm (why it fails
    on TableCleanup and PyramidStack); the reference's carries it 10 cm above the goal and
    drops it. Higher carries put lifts in the data that the downstream tasks need."""

    @field_validator("carry_height")
    @classmethod
    def _an_interval(cls, value: tuple[float, float]) -> tuple[float, float]:
        if value[0] > value[1]:
            raise ValueError("low must not exceed high")
        return value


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
    steps_after_success: NonNegativeInt | None = 20
    """Steps recorded after the first successful step: 0 ends the trajectory there, null runs
    to the time limit (docs/decisions.md#steps-after-success). Success is judged at the last step
    with the object at rest, so the skills must see the controllers settle and release at the
    goal; the default 2H shows them that."""
    episodes_per_shard: PositiveInt = 1000
    """Episode indices per Parquet shard (fixed contiguous ranges; the unit of resumption)."""
    episodes_per_task: PositiveInt = 5
    """Episodes per unit of work sent to an actor (scheduling only, not the data)."""
    num_actors: PositiveInt | None = None
    """Collection actors; null = one per CPU of the Ray cluster. Does not change the data."""

    def cross_checks(self, root: Section) -> list[Problem]:
        from pipeline.controllers import (
            CONTROLLERS,  # the controllers import the envs (MuJoCo)
        )

        return [(f"collect.datasets.{name}.controllers.{controller}",
                 dataset.controllers[controller],
                 f"unknown controller; allowed: {', '.join(CONTROLLERS)}")
                for name, dataset in self.datasets.items() for controller in dataset.controllers
                if controller not in CONTROLLERS]
