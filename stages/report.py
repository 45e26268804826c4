"""DVC stage report: success-rate curves per task and reports/summary.md (pipeline/report).

    python -m stages.report        # results/*.json -> reports/
"""

from __future__ import annotations

import argparse
import sys

from pipeline.paths import DEFAULT_PARAMS
from pipeline.config import load_or_exit


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m stages.report",
        description="Plot success rate against env steps per task (mean and spread over seeds, "
        "one line per method, the scripted controller dashed) and write reports/summary.md.",
    )
    parser.add_argument("--params", default=str(DEFAULT_PARAMS), metavar="PATH",
                        help="parameter file (default: params.yaml; its 'scale' picks the overlay)")
    args = parser.parse_args(argv)
    params = load_or_exit(args.params)
    from pipeline.report.summary import write_report

    write_report(params)
    print("wrote reports/summary.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
