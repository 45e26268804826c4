"""Parameters of behaviour cloning (``params.yaml`` section ``bc``): the policy ``bc@<dataset>``
fits on a collection data set, which the ``bc_finetune`` method fine-tunes (``pipeline.bc.train``)."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from pipeline.sections import PositiveFloat, PositiveInt, Section


class BCParams(Section):
    hidden: list[PositiveInt] = Field(default=[64, 64], min_length=1)
    """Tanh MLP of the policy's mean; must equal ``rl.bc_finetune.hidden`` (it is fine-tuned)."""
    epochs: PositiveInt = 20
    lr: PositiveFloat = 1e-3
    """Adam."""
    batch_size: PositiveInt = 256
    val_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.1
    """Share of trajectories held out for the validation MSE (the best epoch is kept)."""
