"""One trial's context, typed: what a method builds its env and its RLlib config from.

A trial is (task, seed) of one method under one parameter file, with the task's frozen skill
model. The sweep, the evaluation, the export and the exploration stage hand a ``Trial`` to the
method (``Method.env_config``, ``Method.build_config``); it crosses process boundaries (Tune's
trial processes, RLlib's env runners) as plain data, so it stays picklable and light.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True, eq=False)
class SkillModelBlob:
    """The task's frozen skill model as a trial carries it: the weights-only model file's dict
    (``SkillModel.to_file_dict``), which the envs rebuild their numpy decoder and priors from
    (``FrozenSkills.from_config``). The methods read it through these properties."""

    data: dict[str, Any]

    @classmethod
    def from_file(cls, path: str | Path) -> SkillModelBlob:
        from pipeline.rl.envs.skill_policy import FrozenSkills  # torch: only where a model is read

        return cls(FrozenSkills.from_file(path).to_config())

    @property
    def horizon(self) -> int:
        """Task steps per skill, H."""
        return int(self.data["config"]["horizon"])

    @property
    def normalization(self) -> dict[str, Any]:
        """The collection data's state statistics (``mean``, ``std``) the model was trained with."""
        return self.data["normalization"]

    @property
    def obs_mean(self) -> list[float]:
        return [float(x) for x in self.normalization["mean"]]

    @property
    def obs_std(self) -> list[float]:
        return [float(x) for x in self.normalization["std"]]


@dataclass(frozen=True)
class Trial:
    """One trial: ``task`` x ``seed`` under ``params`` (a ``pipeline.config.Params``), with the
    task's skill model. A dict is accepted for ``skills`` (a model file's dict) and wrapped.
    ``inputs``: the method's other input files as data (``Method.trial_inputs``), read by the
    sweep's driver, since the node a trial runs on may not see the driver's files; empty where
    the trial is built beside the files (replay, benchmarks), and the method reads them itself."""

    params: Any
    task: str
    seed: int
    skills: SkillModelBlob
    inputs: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        if isinstance(self.skills, dict):
            object.__setattr__(self, "skills", SkillModelBlob(self.skills))
        if not isinstance(self.skills, SkillModelBlob):
            raise TypeError(f"Trial.skills takes a SkillModelBlob, got {type(self.skills).__name__}")

    @property
    def rl(self):
        """The parameter file's ``rl`` section."""
        return self.params.rl

    @property
    def env_id(self) -> str:
        """The gymnasium id of the task (``rl.tasks.<task>.env``)."""
        return self.params.rl.tasks[self.task].env

    def with_seed(self, seed: int) -> Trial:
        """The same trial with another seed (an evaluation episode's env seeds its start)."""
        return dataclasses.replace(self, seed=seed)
