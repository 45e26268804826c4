"""The private RLlib methods this package overrides, and the Ray version they were checked against.

The modules keyed below (``envs/runners.py``, ``learners/``, ``algorithms/``, ``modules/sac.py``
and ``replay/episodes.py``) replace or extend
methods RLlib does not promise to keep (leading underscore, or a signature it changes between
releases). A Ray upgrade could rename one (the override would silently stop being called) or
change what it must do (the override would train differently). So each of those modules calls
``check_rllib`` at import: with another Ray version than ``CHECKED_RAY_VERSION``, or with one
of the overridden methods gone, the import fails and names what to re-check. After re-checking
each override against the new RLlib source, update ``CHECKED_RAY_VERSION``; to try a version
before that, set ``RESKILL_UNCHECKED_RAY=1`` (a warning instead of the error).

Each of those modules says in its docstring why RLlib's public hooks do not serve there and
names the test that pins the override against RLlib's own class. Where an object's class is
swapped after RLlib builds it (the SAC replay buffers, one module-to-env connector), the reason
is that RLlib 2.60's config accepts no class there; ``tests/test_rllib_overrides.py`` fails once
it does.
"""

from __future__ import annotations

import importlib
import os
import warnings
from importlib.metadata import version as installed_version

CHECKED_RAY_VERSION = "2.60.0"
UNCHECKED_ENV = "RESKILL_UNCHECKED_RAY"

OVERRIDES: dict[str, list[tuple[str, str, str]]] = {
    # our module -> (RLlib module, class, method it overrides or relies on)
    "pipeline/rl/envs/runners.py": [
        ("ray.rllib.env.multi_agent_env_runner", "MultiAgentEnvRunner", "_try_env_reset"),
        ("ray.rllib.env.multi_agent_env_runner", "MultiAgentEnvRunner", "_sample"),
        ("ray.rllib.env.multi_agent_env_runner", "MultiAgentEnvRunner", "_increase_sampled_metrics"),
        ("ray.rllib.env.multi_agent_env_runner", "MultiAgentEnvRunner", "_log_env_steps"),
        ("ray.rllib.env.single_agent_env_runner", "SingleAgentEnvRunner", "_try_env_reset"),
    ],
    "pipeline/rl/learners/ppo.py": [
        ("ray.rllib.algorithms.ppo.torch.ppo_torch_learner", "PPOTorchLearner",
         "_create_iterator_if_necessary"),
        ("ray.rllib.algorithms.ppo.torch.ppo_torch_learner", "PPOTorchLearner",
         "compute_loss_for_module"),
        ("ray.rllib.algorithms.ppo.torch.ppo_torch_learner", "PPOTorchLearner",
         "_make_batch_if_necessary"),
        ("ray.rllib.algorithms.ppo.torch.ppo_torch_learner", "PPOTorchLearner",
         "_set_slicing_by_batch_id"),
        ("ray.rllib.connectors.learner", "GeneralAdvantageEstimation", "__call__"),
    ],
    "pipeline/rl/algorithms/ppo.py": [
        ("ray.rllib.algorithms.algorithm", "Algorithm", "_setup_logdir"),
    ],
    "pipeline/rl/algorithms/sac.py": [
        ("ray.rllib.algorithms.algorithm", "Algorithm", "_setup_logdir"),
        ("ray.rllib.utils.checkpoints", "Checkpointable", "_check_component"),
        ("ray.rllib.utils.checkpoints", "Checkpointable", "_get_subcomponents"),
        ("ray.rllib.connectors.module_to_env.normalize_and_clip_actions",
         "NormalizeAndClipActions", "recompute_output_action_space"),
    ],
    "pipeline/rl/replay/episodes.py": [
        ("ray.rllib.utils.replay_buffers.episode_replay_buffer", "EpisodeReplayBuffer",
         "_sample_episodes"),
        ("ray.rllib.utils.replay_buffers.episode_replay_buffer", "EpisodeReplayBuffer",
         "_update_sample_metrics"),
        ("ray.rllib.utils.replay_buffers.multi_agent_episode_buffer",
         "MultiAgentEpisodeReplayBuffer", "_sample_independent"),
    ],
    "pipeline/rl/learners/sac.py": [
        ("ray.rllib.core.learner.torch.torch_learner", "TorchLearner", "_update"),
        ("ray.rllib.core.learner.learner", "Learner", "_make_module"),
    ],
    "pipeline/rl/modules/sac.py": [
        ("ray.rllib.core.distribution.torch.torch_distribution", "TorchSquashedGaussian",
         "_squashed_logp"),
        ("ray.rllib.core.distribution.torch.torch_distribution", "TorchSquashedGaussian",
         "_squash"),
    ],
}


class RLlibVersionError(ImportError):
    """The installed Ray is not the one the overrides were checked against."""


def _missing() -> list[str]:
    missing = []
    for ours, overridden in OVERRIDES.items():
        for module, cls, method in overridden:
            try:
                owner = getattr(importlib.import_module(module), cls)
            except (ImportError, AttributeError):
                missing.append(f"{ours}: {module}.{cls} (gone)")
                continue
            if not hasattr(owner, method):
                missing.append(f"{ours}: {cls}.{method} (gone)")
    return missing


def check_rllib(version: str | None = None) -> None:
    """Raise ``RLlibVersionError`` unless Ray is ``CHECKED_RAY_VERSION`` and every overridden
    method still exists (``RESKILL_UNCHECKED_RAY=1``: warn instead)."""
    version = version or installed_version("ray")
    problems = []
    if version != CHECKED_RAY_VERSION:
        listed = "; ".join(f"{ours}: {', '.join(f'{c}.{m}' for _, c, m in overridden)}"
                           for ours, overridden in OVERRIDES.items())
        problems.append(f"Ray {version} is installed, but pipeline/rl overrides private RLlib "
                        f"methods checked against Ray {CHECKED_RAY_VERSION} only; re-check each "
                        f"against the new RLlib source ({listed}), then set CHECKED_RAY_VERSION "
                        "in pipeline/rl/rllib_overrides.py")
    gone = _missing()
    if gone:
        problems.append("overridden RLlib methods no longer exist: " + "; ".join(gone))
    if not problems:
        return
    message = " | ".join(problems)
    if os.environ.get(UNCHECKED_ENV) == "1":
        warnings.warn(f"{UNCHECKED_ENV}=1: {message}", stacklevel=2)
        return
    raise RLlibVersionError(f"{message} (or set {UNCHECKED_ENV}=1 to try it anyway)")
