"""Suite-wide collection order.

The suite runs on pytest-xdist workers, a test file per worker at a time (`--dist loadfile`,
pyproject.toml). The end-to-end files (marked `slow`) each take minutes and are the suite's
critical path, so they are handed out first and the other workers run the short files beside
them; the order inside every file is kept.
"""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)  # stable: files keep their order
