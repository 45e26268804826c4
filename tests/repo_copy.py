"""A throw-away copy of this checkout for tests that run stages end to end.

Stages started with ``python -m`` from inside the copy import the copy's ``pipeline`` (the working
directory comes first on ``sys.path``), so every path they derive from the package (data,
models, runs, results, the MLflow store) lands inside the copy, never in the checkout.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from pipeline.paths import REPO_ROOT

VENV_BIN = Path(sys.executable).parent


def copy_checkout(dest: Path) -> Path:
    """Git's view of the checkout (tracked + untracked, not ignored), as a clone has it: DVC's
    config and plot templates, not its cache."""
    listed = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
        cwd=REPO_ROOT, capture_output=True, text=True, check=True,
    ).stdout.split("\0")
    for name in filter(None, listed):
        source = REPO_ROOT / name
        if not source.is_file():
            continue
        target = dest / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(source, target)
    return dest


def stage_env(**extra: str) -> dict[str, str]:
    """The environment for a command in the copy: the venv first, no telemetry, and no
    RAY_ADDRESS / MLFLOW_TRACKING_URI from the caller unless given in ``extra``."""
    env = dict(os.environ, DVC_NO_ANALYTICS="1", MLFLOW_DISABLE_TELEMETRY="true",
               RAY_USAGE_STATS_ENABLED="0", PATH=f"{VENV_BIN}{os.pathsep}{os.environ['PATH']}")
    env.pop("RAY_ADDRESS", None)
    env.pop("MLFLOW_TRACKING_URI", None)
    env.update(extra)
    return env


def run(args: list[str], cwd: Path, timeout: float,
        env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    result = subprocess.run(args, cwd=cwd, env=env or stage_env(), capture_output=True, text=True,
                            timeout=timeout)
    assert result.returncode == 0, (
        f"{' '.join(args)} failed:\n{result.stdout[-4000:]}\n{result.stderr[-4000:]}"
    )
    return result
