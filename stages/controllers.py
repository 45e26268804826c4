"""Evaluate a scripted controller on an env (the paper's "scripted controller" baseline).

    python -m stages.controllers --env ReSkill/SlipperyPush-v0 --controller push --episodes 100 --seed 0
    python -m stages.controllers --env ReSkill/PyramidStack-v0 --controller pick_and_place \
        --constant max_lift=0.09      # a controller constant overridden

Prints one JSON object (success_rate, episodes, ...); see pipeline/controllers/evaluate.py.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pipeline.paths import DEFAULT_PARAMS
from pipeline.config import load_or_exit


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m stages.controllers",
        description="Run a scripted controller for seeded episodes and print its success rate.",
    )
    parser.add_argument("--env", required=True, help="env id, e.g. ReSkill/BlockCollect-v0")
    parser.add_argument("--controller", required=True, help="push, pick_and_place or hook")
    parser.add_argument("--episodes", type=int, default=100, help="episodes (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the episode seeds (default 0)")
    parser.add_argument("--params", default=str(DEFAULT_PARAMS), metavar="PATH",
                        help="parameter file for the task parameters (default: params.yaml)")
    parser.add_argument("--constant", action="append", default=[], metavar="NAME=VALUE",
                        help="override one of the controller's constants (a number), e.g. "
                             "max_lift=0.09 for pick_and_place's carry height")
    parser.add_argument("--out", metavar="FILE", help="also write the JSON to FILE")
    args = parser.parse_args(argv)
    constants = {}
    for item in args.constant:
        name, sep, value = item.partition("=")
        try:
            constants[name] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name:
            parser.error(f"--constant {item!r}: expected NAME=NUMBER, e.g. max_lift=0.09")

    params = load_or_exit(args.params)
    from pipeline.controllers.evaluate import evaluate

    try:
        result = evaluate(args.env, args.controller, args.episodes, args.seed, params.envs,
                          constants)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
