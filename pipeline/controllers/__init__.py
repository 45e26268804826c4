"""Scripted controllers of the paper (appendix "Handcrafted Controllers").

    ctrl = make_controller("push"); ctrl.reset(); action = ctrl(obs)

Each reads only the flat observation (``pipeline.envs.layout``) and returns a 4-D action in
[-1, 1]. ``APPLIES_TO`` says on which envs each one can run (its collection env first);
``BASELINE_FOR`` names the controller that matches each downstream task.
"""

from __future__ import annotations

from pipeline.controllers.base import Controller
from pipeline.controllers.hook import HookController
from pipeline.controllers.pick_and_place import PickAndPlaceController
from pipeline.controllers.push import PushController
from pipeline.envs import TASKS, family_env_ids

CONTROLLERS: dict[str, type[Controller]] = {
    "push": PushController,
    "pick_and_place": PickAndPlaceController,
    "hook": HookController,
}

FAMILY: dict[str, str] = {"push": "block", "pick_and_place": "block", "hook": "hook"}
"""Controller -> the observation family it reads (``pipeline.envs.TASKS``)."""

APPLIES_TO: dict[str, tuple[str, ...]] = {
    name: family_env_ids(family) for name, family in FAMILY.items()
}
"""Controller -> env ids it can run on (same observation layout), its collection env first."""

BASELINE_FOR: dict[str, str] = {
    task.env_id: task.controller for task in TASKS
    if task.role == "downstream" or task.env_id == "ReSkill/BlockCollect-v0"
}
"""RL task -> the controller that matches it (the paper's "scripted controller"); BlockCollect is
the collection env itself, where the RL agent should reach what the controllers do."""


def make_controller(name: str, **kwargs) -> Controller:
    """A fresh controller by name; ``kwargs`` override its constants."""
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(CONTROLLERS)}")
    return CONTROLLERS[name](**kwargs)


__all__ = ["APPLIES_TO", "BASELINE_FOR", "CONTROLLERS", "Controller", "make_controller"]
