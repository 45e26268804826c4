"""DVC stage skills@<dataset>: train the skill model (VAE + conditional real NVP prior).

    python -m stages.skills --dataset block     # data/trajectories/block -> models/skills/block/

Writes the model file, the skill-space figure, metrics.json and a per-epoch history.csv to
models/skills/NAME/, and one MLflow run in the experiment skills-NAME; see
pipeline/skills/stage.py.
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
        prog="python -m stages.skills",
        description="Train the skill embedding (VAE) and the state-conditioned skill prior "
        "(conditional real NVP) on one data set; params: section skills.",
    )
    parser.add_argument("--dataset", required=True, metavar="NAME",
                        help="data set (data/trajectories/NAME)")
    parser.add_argument("--params", default=str(DEFAULT_PARAMS), metavar="PATH",
                        help="parameter file (default: params.yaml; its 'scale' picks the overlay)")
    parser.add_argument("--data", metavar="DIR", help="data set folder (default: data/trajectories/NAME)")
    parser.add_argument("--out", metavar="DIR", help="output folder (default: models/skills/NAME)")
    parser.add_argument("--metrics", metavar="FILE",
                        help="metrics JSON (default: models/skills/NAME/metrics.json)")
    parser.add_argument("--history", metavar="FILE",
                        help="per-epoch CSV (default: models/skills/NAME/history.csv)")
    parser.add_argument("--checkpoint", metavar="FILE",
                        help="per-epoch training checkpoint, resumed from if it matches "
                        "(default: runs/skills/NAME/checkpoint.pt)")
    parser.add_argument("--no-mlflow", action="store_true", help="do not track the run in MLflow")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)

    params = load_or_exit(args.params)
    check_services_or_exit(ray=False, mlflow=not args.no_mlflow)  # before any work: a cluster or server that is down
    from pipeline.data.shards import DatasetError
    from pipeline.skills.stage import run_skills_stage
    from pipeline.skills.train import NonFiniteLoss

    try:
        metrics = run_skills_stage(params, args.dataset, args.data, args.out, args.metrics,
                                   args.history, track=not args.no_mlflow,
                                   progress=not args.no_progress,
                                   checkpoint_path=args.checkpoint)
    except DatasetError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except NonFiniteLoss as err:
        print(f"error: skills@{args.dataset}: {err}", file=sys.stderr)
        return 1
    print(json.dumps(metrics, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
