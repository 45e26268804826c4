"""What every flat method shares: the bare task as its env (``FlatTaskEnv``), one module."""

from __future__ import annotations

from typing import Any

from pipeline.rl.methods.base import Method


class FlatTaskMethod(Method):
    """A method that acts on the bare task, one action per task step, with a single module.
    Subclasses implement ``build_config`` and ``trial_params``."""

    def env_config(self, trial) -> dict[str, Any]:
        from pipeline.rl.envs.task_env import flat_env_config

        return flat_env_config(trial)

    def make_env(self, env_config: dict[str, Any]):
        from pipeline.rl.envs.task_env import FlatTaskEnv

        return FlatTaskEnv(env_config)

    def modules(self, algo) -> dict[str, Any]:
        from pipeline.rl.evaluation.evaluate import SINGLE_AGENT

        return {SINGLE_AGENT: algo.get_module()}
