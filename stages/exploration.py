"""DVC stage exploration: Table 1 and Figure 6 of the paper from the agents' untrained policies.

    python -m stages.exploration    # models/skills/* -> results/exploration.json, metrics/exploration.json

See pipeline/rl/exploration.py; the report stage draws reports/exploration.png from it.
"""

from __future__ import annotations

import argparse
import json
import sys

from pipeline.paths import DEFAULT_PARAMS, REPO_ROOT
from pipeline.config import load_or_exit


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m stages.exploration",
        description="Measure the share of task steps that move an object for each exploration "
        "strategy of exploration.strategies (the methods' untrained policies) on "
        "exploration.tasks, and keep the paths of the first episodes on exploration.figure_task.",
    )
    parser.add_argument("--params", default=str(DEFAULT_PARAMS), metavar="PATH",
                        help="parameter file (default: params.yaml; its 'scale' picks the overlay)")
    args = parser.parse_args(argv)
    params = load_or_exit(args.params)
    from pipeline.exploration.tables import run_exploration_stage
    from pipeline.rl.stage import RLStageError

    try:
        metrics = run_exploration_stage(params, REPO_ROOT / "results" / "exploration.json",
                                        REPO_ROOT / "metrics" / "exploration.json")
    except RLStageError as err:
        print(f"error: bad parameters\n  {err}", file=sys.stderr)
        return 2
    print(json.dumps(metrics, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
