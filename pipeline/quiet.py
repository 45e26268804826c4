"""Silence third-party notices that every worker repeats and that are known to be harmless here.

Each entry names the notice and why it does not concern this project; anything else a library
logs (and every error) still shows. Installed on ``import pipeline`` (every stage, test and Ray
worker imports the package before these libraries speak), before any of them is imported:
logger filters attach by name, and the Farama notice is dropped from the dict it prints from.
"""

from __future__ import annotations

import logging

KNOWN_NOTICES: dict[str, tuple[str, ...]] = {
    # Ray turning token auth on for the embedded cluster, which runtime.init_ray gives a token
    "ray._private.authentication.authentication_token_setup": (
        "Token authentication is enabled for this Ray cluster",),
    # Tune's system monitor in every trial: there is no GPU to monitor on the machines this runs on
    "ray.tune.utils.util": ("Install gputil for GPU system monitoring",),
    # RLlib announcing the new API stack, which every method here is built on on purpose
    "ray.rllib.algorithms.algorithm_config": ("on the new API stack! This is the new default",),
    "ray.rllib.algorithms.sac.sac": ("You are running SAC on the new API stack",),
    # RLlib constructs its own deprecated RLModuleConfig inside RLModule (not our modules' API)
    "ray._common.deprecation": ("`RLModule(config=[RLModuleConfig object])` has been deprecated",),
}
"""Logger name -> message prefixes dropped from it."""

ADROIT_NOTICE_PREFIX = "AdroitHand"
"""gymnasium-robotics prints, on import, that its Adroit hand envs changed rewards in 1.2.1: the
project uses no Adroit env."""


class _DropKnown(logging.Filter):
    def __init__(self, prefixes: tuple[str, ...]):
        super().__init__()
        self.prefixes = prefixes

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        return not any(prefix in message for prefix in self.prefixes)


def silence_known_notices() -> None:
    for name, prefixes in KNOWN_NOTICES.items():
        logger = logging.getLogger(name)
        if not any(isinstance(f, _DropKnown) for f in logger.filters):
            logger.addFilter(_DropKnown(prefixes))
    try:
        import farama_notifications
    except ImportError:  # gymnasium-robotics without its notification package: nothing printed
        return
    robotics = farama_notifications.notifications.get("gymnasium_robotics", {})
    for version in [v for v, message in robotics.items() if message.startswith(ADROIT_NOTICE_PREFIX)]:
        del robotics[version]
