"""DVC stage collect@<dataset>: run the scripted controllers with Perlin noise, write shards.

    python -m stages.collect --dataset block          # -> data/trajectories/block/ + metrics

Resumes an interrupted collection of the same parameters; see pipeline/collect.py.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pipeline.paths import DEFAULT_PARAMS
from pipeline.config import load_or_exit
from pipeline.runtime import check_services_or_exit


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m stages.collect",
        description="Collect one trajectory data set (params: collect.datasets.<NAME>) as "
        "Parquet shards; an interrupted run resumes where it stopped.",
    )
    parser.add_argument("--dataset", required=True, metavar="NAME", help="data set to collect")
    parser.add_argument("--params", default=str(DEFAULT_PARAMS), metavar="PATH",
                        help="parameter file (default: params.yaml; its 'scale' picks the overlay)")
    parser.add_argument("--out", metavar="DIR",
                        help="output folder (default: data/trajectories/NAME)")
    parser.add_argument("--metrics", metavar="FILE",
                        help="metrics JSON for dvc (default: metrics/collect-NAME.json)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)

    params = load_or_exit(args.params)
    check_services_or_exit(mlflow=False)  # before any work: a cluster or server that is down
    from pipeline.collect import CollectError, collect_dataset

    out = Path(args.out or f"data/trajectories/{args.dataset}")
    metrics = Path(args.metrics or f"metrics/collect-{args.dataset}.json")
    try:
        result = collect_dataset(params, args.dataset, out, metrics, progress=not args.no_progress)
    except CollectError as err:
        print(f"error: bad parameters\n  {err}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
