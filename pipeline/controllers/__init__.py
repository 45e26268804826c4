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

CONTROLLERS: dict[str, type[Controller]] = {
    "push": PushController,
    "pick_and_place": PickAndPlaceController,
    "hook": HookController,
}

_BLOCK_ENVS = (
    "ReSkill/BlockCollect-v0",
    "ReSkill/SlipperyPush-v0",
    "ReSkill/TableCleanup-v0",
    "ReSkill/PyramidStack-v0",
)
APPLIES_TO: dict[str, tuple[str, ...]] = {
    "push": _BLOCK_ENVS,
    "pick_and_place": _BLOCK_ENVS,
    "hook": ("ReSkill/HookCollect-v0", "ReSkill/ComplexHook-v0"),
}
"""Controller -> env ids it can run on (same observation layout), its collection env first."""

BASELINE_FOR: dict[str, str] = {
    "ReSkill/BlockCollect-v0": "push",  # the ladder's sanity task: the skills' own env
    "ReSkill/SlipperyPush-v0": "push",
    "ReSkill/TableCleanup-v0": "pick_and_place",
    "ReSkill/PyramidStack-v0": "pick_and_place",
    "ReSkill/ComplexHook-v0": "hook",
}
"""RL task -> the controller that matches it (the paper's "scripted controller"); BlockCollect is
the collection env itself, where the RL agent should reach what the controllers do."""


def make_controller(name: str, **kwargs) -> Controller:
    """A fresh controller by name; ``kwargs`` override its constants."""
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(CONTROLLERS)}")
    return CONTROLLERS[name](**kwargs)


__all__ = ["APPLIES_TO", "BASELINE_FOR", "CONTROLLERS", "Controller", "make_controller"]
