"""The base of every parameter section and the constrained number types they use.

Its own module so that a section can live next to its owner (``pipeline/envs/params.py``,
``pipeline/skills/params.py``, each method's module, ...) while ``pipeline.config`` composes them
all, without an import cycle.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

PositiveInt = Annotated[int, Field(gt=0)]
NonNegativeInt = Annotated[int, Field(ge=0)]
PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]
UnitFloat = Annotated[float, Field(ge=0, le=1)]


class Section(BaseModel):
    """Base of every parameter section: unknown keys, type coercion, nan and inf are errors."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)

    def cross_checks(self, root: Section) -> list[Problem]:
        """What is wrong with this section given the whole parameter file ``root``: names it
        refers to that other sections define. ``pipeline.config`` calls it on each top-level
        section once every section is valid on its own; the owner of the names writes the check."""
        return []


Problem = tuple[str, Any, str]
"""One problem of a parameter file: (dotted key, value, why and what is allowed)."""
