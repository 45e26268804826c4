"""DVC stage bc@<dataset>: behaviour cloning on a collection data set (for ``bc_finetune``).

    python -m stages.bc --dataset block     # data/trajectories/block -> models/bc/block/

Writes the weights-only policy file ``policy.pt``, ``metrics.json`` (validation MSE, and the
MSE of predicting the mean action) and a per-epoch ``history.json``; see pipeline/bc/train.py.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pipeline.paths import DEFAULT_PARAMS, REPO_ROOT
from pipeline.config import load_or_exit


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m stages.bc",
        description="Fit the behaviour-cloning policy of one data set (the start of the "
        "bc_finetune baseline); params: section bc.",
    )
    parser.add_argument("--dataset", required=True, metavar="NAME",
                        help="data set (data/trajectories/NAME, models/skills/NAME)")
    parser.add_argument("--params", default=str(DEFAULT_PARAMS), metavar="PATH",
                        help="parameter file (default: params.yaml; its 'scale' picks the overlay)")
    parser.add_argument("--out", metavar="DIR", help="output folder (default: models/bc/NAME)")
    parser.add_argument("--no-progress", action="store_true", help="no per-epoch lines")
    args = parser.parse_args(argv)

    params = load_or_exit(args.params)
    if args.dataset not in params.collect.datasets:
        print(f"error: --dataset {args.dataset!r}: not in collect.datasets "
              f"({', '.join(params.collect.datasets)})", file=sys.stderr)
        return 2
    data_dir = REPO_ROOT / "data" / "trajectories" / args.dataset
    skills_file = REPO_ROOT / "models" / "skills" / args.dataset / "skill_model.pt"
    for path, stage in ((data_dir, "collect"), (skills_file, "skills")):
        if not path.exists():
            print(f"error: {path} is missing; run `dvc repro {stage}@{args.dataset}`",
                  file=sys.stderr)
            return 2
    from pipeline.data.shards import DatasetError
    from pipeline.bc.train import run_bc_stage

    out = Path(args.out) if args.out else REPO_ROOT / "models" / "bc" / args.dataset
    try:
        metrics = run_bc_stage(params, args.dataset, data_dir, skills_file, out,
                               progress=not args.no_progress)
    except DatasetError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(metrics, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
