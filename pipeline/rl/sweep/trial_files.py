"""The layout of a trial's folder (``runs/rl/<task>/trials/<method>/seed-<seed>/``): the names that
the sweep writes and the tracking, export and resumption read, in one place."""

from __future__ import annotations

from pathlib import Path

TRIAL_FILE = "trial.json"
"""What the trial is (task, method, seed, fingerprint): a changed fingerprint clears the folder."""
STATE_FILE = "trial_state.json"
"""Inside ``CHECKPOINT_DIR``: the trial's curve and counters at its last checkpoint."""
CHECKPOINT_DIR = "checkpoint"
"""The last checkpoint (RLlib's algorithm state + ``STATE_FILE``): a killed trial resumes here;
deleted once the trial is finished."""
RESULT_FILE = "result.json"
"""Written last: the trial's evaluations; its presence marks the trial finished."""
POLICY_DIR = "policy"
"""The trial's exported final policy (``pipeline.rl.evaluation.export``), published under ``models/rl/``."""
VIDEO_NAME = "episode.gif"
"""The first episode of the final evaluation, rendered (``rl.evaluation.video``)."""


def trial_dir(run_dir: Path, method: str, seed: int) -> Path:
    return Path(run_dir) / "trials" / method / f"seed-{seed}"
