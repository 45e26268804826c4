"""The committed ``dvc.lock`` belongs to the tree it is committed with: every code and parameter
dependency it records hashes as those files do now, so a clone that pulls the run's outputs from
a remote has nothing to reproduce (docs/sharing.md)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import PurePosixPath

import yaml

from pipeline.paths import REPO_ROOT


def stage_outputs(lock: dict) -> set[PurePosixPath]:
    return {
        PurePosixPath(out["path"])
        for stage in lock["stages"].values()
        for out in stage.get("outs", [])
    }


def is_produced(path: str, outputs: set[PurePosixPath]) -> bool:
    # A dep that other stages write (data shards, a folder of skill models, the results) follows
    # the outputs present in this checkout, not the code: a clone without them reports it deleted.
    path = PurePosixPath(path)
    return any(path == out or out in path.parents or path in out.parents for out in outputs)


def stale_dependencies(status: dict, outputs: set[PurePosixPath]) -> dict[str, list[str]]:
    stale: dict[str, list[str]] = {}
    for stage, changes in status.items():
        for change in changes:
            if isinstance(change, str):  # "changed command", a stage the lock lacks, ...
                stale.setdefault(stage, []).append(change)
                continue
            for path, what in change.get("changed deps", {}).items():
                if not is_produced(path, outputs):
                    stale.setdefault(stage, []).append(f"{path}: {what}")
    return stale


def test_the_committed_lock_records_this_trees_code_and_parameters():
    lock = yaml.safe_load((REPO_ROOT / "dvc.lock").read_text())
    stages = yaml.safe_load((REPO_ROOT / "dvc.yaml").read_text())["stages"]
    locked = {name.split("@")[0] for name in lock["stages"]}
    assert set(stages) <= locked, f"dvc.lock has no entry for {sorted(set(stages) - locked)}"

    status = subprocess.run(
        [sys.executable, "-m", "dvc", "status", "--json"],
        cwd=REPO_ROOT, capture_output=True, text=True, check=True,
    )
    stale = stale_dependencies(json.loads(status.stdout or "{}"), stage_outputs(lock))
    assert not stale, (
        "dvc.lock was written by other code or parameters than this tree's; run the default "
        f"`make run` at this commit and commit its dvc.lock. Stale: {stale}"
    )
