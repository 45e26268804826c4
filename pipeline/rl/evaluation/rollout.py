"""Replay an exported policy (``models/rl/<task>/<method>/seed-<n>/``): seeded episodes, a video.

The episodes run exactly as the sweep's evaluation does (``pipeline.rl.evaluation.evaluate``: the
trial's own env config, the residual gate at the end of training, episode seeds ``episode_seed``
.. ``episode_seed + episodes - 1``, ``rl.evaluation.batch_envs`` side by side, the trial's
``rl.torch_threads``), so with the evaluation's seed and episodes (the defaults) the success rate
repeats the trial's final evaluation, episode for episode. ``residual_weight`` runs them with the
residual's gate at another weight instead (0: the skills as decoded, the high level's own
choices alone), to measure what the trained residual adds.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.paths import REPO_ROOT
from pipeline.rl.evaluation.evaluate import run_episodes, torch_threads
from pipeline.rl.evaluation.export import PolicyFileError, load_policy
from pipeline.rl.methods.base import METHODS
from pipeline.rl.stage import policies_dir


def policy_folder(task: str, method: str, seed: int) -> Path:
    return policies_dir(task) / method / f"seed-{seed}"


def default_video_path(task: str, method: str, seed: int, stochastic: bool) -> Path:
    mode = "stochastic" if stochastic else "deterministic"
    return REPO_ROOT / "rollouts" / task / f"{method}-seed-{seed}-{mode}.gif"


def rollout(task: str, method: str, seed: int, episodes: int | None = None,
            episode_seed: int | None = None, stochastic: bool = False,
            video_path: Path | None = None, folder: Path | None = None,
            skills_file: Path | None = None, residual_weight: float | None = None) -> dict:
    """Run the exported policy of (task, method, seed); returns the outcomes as a JSON-able dict.

    ``episodes`` and ``episode_seed`` default to the trial's own evaluation settings
    (``rl.evaluation``); ``folder`` overrides where the policy is read from, ``skills_file``
    the skill model it was trained with (default: the path it recorded); ``residual_weight``
    the residual's gate (default: the policy's own at the end of training).
    """
    if residual_weight is not None and not 0.0 <= residual_weight <= 1.0:
        raise ValueError(f"--residual-weight {residual_weight}: must be in [0, 1] (0: the skills "
                         "as decoded, 1: the residual in full)")

    folder = Path(folder) if folder else policy_folder(task, method, seed)
    if not folder.is_dir():
        raise PolicyFileError(f"no exported policy for --task {task} --method {method} --seed "
                              f"{seed} at {folder}; train it with `dvc repro rl@{task}` (its "
                              f"rl.methods and seeds must include {method} and {seed})")
    policy = load_policy(folder, skills_file)
    if (policy.task, policy.method.name, policy.seed) != (task, method, seed):
        raise PolicyFileError(f"{folder}: holds task {policy.task}, method {policy.method.name}, "
                              f"seed {policy.seed}, not {task}, {method}, {seed}")
    if residual_weight is not None and not getattr(policy.method, "uses_residual", False):
        with_one = [name for name, m in METHODS.items() if getattr(m, "uses_residual", False)]
        raise ValueError(f"--residual-weight {residual_weight}: method {method} has no residual "
                         f"(methods with one: {', '.join(with_one)})")
    gate = policy.residual_weight if residual_weight is None else residual_weight
    evaluation = policy.params.rl.evaluation
    episodes = evaluation.episodes if episodes is None else episodes
    episode_seed = evaluation.seed if episode_seed is None else episode_seed
    if episodes < 1:
        raise ValueError(f"--episodes {episodes}: must be at least 1")
    seeds = list(range(episode_seed, episode_seed + episodes))
    # the env config of the sweep's evaluation: its seed is rl.evaluation.seed, whatever the
    # episodes' seeds
    threads = policy.params.rl.torch_threads
    with torch_threads(threads):  # the trial's: the same sums, the same episodes
        outcomes = run_episodes(policy.method, policy.env_config(evaluation.seed), policy.modules,
                                seeds, gate=gate, stochastic=stochastic,
                                video_path=video_path, batch_envs=evaluation.batch_envs)
    return {
        "task": task, "method": method, "seed": seed, "policy": str(folder),
        "trained_env_steps": policy.env_steps, "residual_weight": gate,
        "trained_residual_weight": policy.residual_weight,
        "mode": "stochastic" if stochastic else "deterministic", "torch_threads": threads,
        "episodes": episodes, "episode_seeds": [seeds[0], seeds[-1]],
        "success_rate": sum(outcomes) / episodes, "successes": outcomes,
        "video": str(video_path) if video_path else None,
    }
