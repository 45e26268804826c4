"""DVC stage rl@<task>: the Tune sweep of methods x seeds of the hierarchical ReSkill agent.

    python -m stages.rl --task slippery_push    # -> runs/rl/, results/, metrics/rl-<task>.json
    python -m stages.rl --plan --nodes 4 --cores 32   # the sweep's cost, nothing trained

Joins RAY_ADDRESS when set; resumes an interrupted sweep; see pipeline/rl/stage.py.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from pipeline.paths import DEFAULT_PARAMS
from pipeline.config import SCALES, load_or_exit
from pipeline.runtime import check_services_or_exit


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m stages.rl",
        description="Train the hierarchical ReSkill agent and its ablations (rl.methods x "
        "rl.seeds) on one downstream task (rl.tasks.<NAME>) with RLlib PPO under Tune.",
    )
    parser.add_argument("--task", metavar="NAME", help="task (rl.tasks.NAME); with --plan, "
                        "default every task")
    parser.add_argument("--params", default=str(DEFAULT_PARAMS), metavar="PATH",
                        help="parameter file (default: params.yaml; its 'scale' picks the overlay)")
    parser.add_argument("--scale", choices=SCALES, default=None,
                        help="with --plan: this scale's overlay instead of the file's 'scale'")
    parser.add_argument("--plan", action="store_true",
                        help="print the trials, task steps, core-hours and wall time of the "
                        "sweep (pipeline/rl/sweep/plan.py) and train nothing")
    parser.add_argument("--nodes", type=int, default=1, help="with --plan: nodes (default 1)")
    parser.add_argument("--cores", type=int, default=None,
                        help="with --plan: cores per node (default: this machine's)")
    args = parser.parse_args(argv)
    if args.plan:
        return plan_or_exit(args)
    if args.task is None:
        parser.error("--task is required (or --plan)")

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


def plan_or_exit(args) -> int:
    params = load_or_exit(args.params, args.scale)
    cores = args.cores if args.cores is not None else os.cpu_count()
    if args.nodes < 1 or cores < 1:
        print(f"error: --nodes {args.nodes} --cores {cores}: both must be at least 1",
              file=sys.stderr)
        return 2
    if args.task is not None and args.task not in params.rl.tasks:
        print(f"error: --task {args.task!r}: allowed: {', '.join(params.rl.tasks)}",
              file=sys.stderr)
        return 2
    from pipeline.rl.sweep.plan import format_plan, plan

    try:
        print(format_plan(plan(params, [args.task] if args.task else None), args.nodes, cores))
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
