"""DVC stage rl@<task>: the Tune sweep of methods x seeds of the hierarchical ReSkill agent.

    python -m stages.rl --task slippery_push    # -> runs/rl/, results/, metrics/rl-<task>.json

Joins RAY_ADDRESS when set; resumes an interrupted sweep; see pipeline/rl/stage.py.
"""

from __future__ import annotations

import argparse
import json
import sys

from pipeline.paths import DEFAULT_PARAMS
from pipeline.config import load_or_exit
from pipeline.runtime import check_services_or_exit


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m stages.rl",
        description="Train the hierarchical ReSkill agent and its ablations (rl.methods x "
        "rl.seeds) on one downstream task (rl.tasks.<NAME>) with RLlib PPO under Tune.",
    )
    parser.add_argument("--task", required=True, metavar="NAME", help="task (rl.tasks.NAME)")
    parser.add_argument("--params", default=str(DEFAULT_PARAMS), metavar="PATH",
                        help="parameter file (default: params.yaml; its 'scale' picks the overlay)")
    args = parser.parse_args(argv)

    params = load_or_exit(args.params)
    check_services_or_exit()  # before any work: a cluster or server that is down
    from pipeline.rl.stage import RLStageError, run_rl_stage

    try:
        metrics = run_rl_stage(params, args.task)
    except RLStageError as err:
        print(f"error: bad parameters\n  {err}", file=sys.stderr)
        return 2
    print(json.dumps(metrics, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
