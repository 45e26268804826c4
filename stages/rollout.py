"""Replay a trained policy: seeded episodes of an exported policy, success rate as JSON, a video.

    python -m stages.rollout --task slippery_push --method reskill --seed 0 --episodes 5
    python -m stages.rollout --task slippery_push --method reskill --seed 0 --residual-weight 0

Not a DVC stage: it reads what ``rl@<task>`` exported (models/rl/<task>/<method>/seed-<n>/)
and writes only the video (default rollouts/<task>/<method>-seed-<n>-<mode>.gif).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m stages.rollout",
        description="Replay the policy that `dvc repro rl@<task>` trained and exported for one "
        "(task, method, seed): run seeded episodes, print the success rate as JSON, write a GIF "
        "of every episode. With the default episodes and episode seed it repeats the trial's "
        "final evaluation.",
    )
    parser.add_argument("--task", required=True, metavar="NAME", help="task (rl.tasks.NAME)")
    parser.add_argument("--method", required=True, metavar="NAME", help="method (rl.methods)")
    parser.add_argument("--seed", required=True, type=int, metavar="N", help="the trial's seed")
    parser.add_argument("--episodes", type=int, default=None, metavar="K",
                        help="episodes to run (default: the trial's rl.evaluation.episodes)")
    parser.add_argument("--episode-seed", type=int, default=None, metavar="S",
                        help="seed of the first episode; episode k uses S + k (default: the "
                        "trial's rl.evaluation.seed, i.e. the episodes of its evaluations)")
    parser.add_argument("--video", type=Path, default=None, metavar="PATH",
                        help="GIF of the episodes (default: rollouts/<task>/<method>-seed-<n>-"
                        "<mode>.gif)")
    parser.add_argument("--no-video", action="store_true", help="do not render")
    parser.add_argument("--stochastic", action="store_true",
                        help="sample actions as in training (default: deterministic, the mode)")
    parser.add_argument("--residual-weight", type=float, default=None, metavar="W",
                        help="run with the residual's gate at W in [0, 1] (0: the skills as "
                        "decoded, what the high level alone achieves; default: the policy's own "
                        "weight at the end of training)")
    parser.add_argument("--policy", type=Path, default=None, metavar="DIR",
                        help="read the policy from DIR instead of models/rl/<task>/<method>/seed-<n>")
    parser.add_argument("--skill-model", type=Path, default=None, metavar="PATH",
                        help="the skill model the policy was trained with (default: the path "
                        "recorded in its policy.json)")
    args = parser.parse_args(argv)
    if args.episodes is not None and args.episodes < 1:
        parser.error(f"--episodes {args.episodes}: must be at least 1")

    from pipeline.rl.evaluation.export import PolicyFileError
    from pipeline.rl.evaluation.rollout import default_video_path, rollout

    video = None if args.no_video else (
        args.video or default_video_path(args.task, args.method, args.seed, args.stochastic))
    try:
        result = rollout(args.task, args.method, args.seed, episodes=args.episodes,
                         episode_seed=args.episode_seed, stochastic=args.stochastic,
                         video_path=video, folder=args.policy, skills_file=args.skill_model,
                         residual_weight=args.residual_weight)
    except (PolicyFileError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
