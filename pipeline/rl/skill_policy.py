"""The frozen skill model as the hierarchy env uses it: numpy in, numpy out, one state at a time.

The env runs on RLlib env runners that may sit on other nodes than the model file, so the model
travels inside the env config as its file dict (``SkillModel.to_file_dict()``: plain tensors and
numbers, a few hundred kB), not as a path.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.skills.model import SkillModel


class FrozenSkills:
    def __init__(self, model: SkillModel):
        self.model = model.eval().requires_grad_(False)
        self.horizon = int(model.horizon)
        self.latent_dim = int(model.latent_dim)

    @classmethod
    def from_file(cls, path: str | Path) -> "FrozenSkills":
        return cls(SkillModel.load(path))

    def to_config(self) -> dict[str, Any]:
        return self.model.to_file_dict()

    @classmethod
    def from_config(cls, blob: dict[str, Any]) -> "FrozenSkills":
        # One env step is a handful of tiny matmuls: more threads only add contention with the
        # other env runners and the learner on the same cores.
        torch.set_num_threads(1)
        return cls(SkillModel.from_file_dict(blob))

    @torch.no_grad()
    def decode(self, obs: np.ndarray, z: np.ndarray) -> np.ndarray:
        action = self.model.decode(torch.as_tensor(obs)[None], torch.as_tensor(z)[None])
        return action[0].numpy()

    @torch.no_grad()
    def prior_inverse(self, g: np.ndarray, obs: np.ndarray) -> np.ndarray:
        z = self.model.prior.inverse(torch.as_tensor(g)[None], torch.as_tensor(obs)[None])
        return z[0].numpy()
