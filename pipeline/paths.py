"""Where the checkout is: the ground floor every layer may import for its default paths."""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
"""The checkout (or installed tree) root: data/, models/, runs/, results/ and mlflow.db below it."""
DEFAULT_PARAMS = REPO_ROOT / "params.yaml"
