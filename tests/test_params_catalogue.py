"""A catalogue of bad parameters: every leaf of params.yaml, given a wrong type and (numbers) an
out-of-range value, is refused with its dotted key in the message.

The cases are generated from the file itself, so a new parameter is covered the day it is added;
a new number without a bound fails `test_every_number_is_bounded` until it is given one or is
listed in UNBOUNDED with the reason. docs/reliability.md quotes the counts that
`python tests/test_params_catalogue.py` prints.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import yaml

if __name__ == "__main__":  # `python tests/test_params_catalogue.py` prints the counts
    sys.path[:0] = [str(Path(__file__).resolve().parent.parent), str(Path(__file__).parent)]

from param_files import with_value  # tests/param_files.py
from pipeline.paths import REPO_ROOT
from pipeline.config import ParamsError, validate_params

BASE = yaml.safe_load((REPO_ROOT / "params.yaml").read_text())

# Numbers whose every real value is legal: offsets and log-stds are signed and unbounded by nature.
UNBOUNDED = {
    "envs.slippery_push.goal_offset.*": "a signed xy offset of the goal from the gripper",
    "envs.table_cleanup.tray_offset.*": "a signed xy offset of the tray from the gripper",
    "envs.hook_collect.goal_xy.*": "a table position (m); the scene builder checks reachability",
    "envs.hook_collect.object_x_range.*": "table positions (m)",
    "envs.hook_collect.object_y_range.*": "table positions (m)",
    "rl.high.log_std_init": "log of a standard deviation: any real",
    "rl.residual.log_std_init": "log of a standard deviation: any real",
    "rl.bc_finetune.log_std_init": "log of a standard deviation: any real",
    "rl.ppo.log_std_init": "log of a standard deviation: any real",
    "rl.reskill_sac.residual_log_std_init": "log of a standard deviation: any real",
}

# Candidates outside any sensible range; a bounded number must refuse at least one of them.
OUT_OF_RANGE_INT = (-1, 0, 10**12)
OUT_OF_RANGE_FLOAT = (-1.0, 0.0, 1.5, 1.0e12, float("nan"), float("inf"))


def leaves(node, prefix: tuple = ()) -> Iterator[tuple[tuple, object]]:
    """(path, value) of every leaf; list elements are leaves of their own (path ends in index)."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield from leaves(value, (*prefix, key))
    elif isinstance(node, list) and node:
        yield prefix, node  # the list as a whole (a wrong type for the list itself)
        for index, value in enumerate(node):
            yield from leaves(value, (*prefix, index))
    else:
        yield prefix, node


def dotted(path: tuple) -> str:
    return ".".join(map(str, path))


def pattern(path: tuple) -> str:
    """The UNBOUNDED key of a path: list indices become '*'."""
    return ".".join("*" if isinstance(part, int) else str(part) for part in path)


def wrong_types(value) -> list:
    """Values of a type the leaf cannot take (strict validation: no coercion)."""
    if isinstance(value, bool):
        return ["yes", 1]
    if isinstance(value, int):
        return ["3", [1]]  # not 1.5: a float field may be written as an int (10000)
    if isinstance(value, float):
        return ["0.5", True]
    if isinstance(value, str):
        return [7, ["x"]]
    if isinstance(value, list):
        return ["x", {"a": 1}]
    if value is None:
        return [{"not": "a value"}]
    raise AssertionError(f"unexpected leaf type {type(value).__name__}")


def out_of_range(value) -> tuple:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return ()
    return OUT_OF_RANGE_INT if isinstance(value, int) else OUT_OF_RANGE_FLOAT


def refusal(path: tuple, value) -> str | None:
    """The error message if ``value`` at ``path`` is refused, else None."""
    try:
        validate_params(with_value(BASE, path, value), "params.yaml")
    except ParamsError as err:
        return str(err)
    return None


def _names_key(message: str, path: tuple) -> bool:
    return dotted(path) in message


CASES = [(path, value) for path, value in leaves(BASE) if path]


def test_the_catalogue_covers_the_whole_file():
    numbers = [p for p, v in CASES if out_of_range(v)]
    assert len(CASES) > 250 and len(numbers) > 150  # guards against a walker that stops early
    assert {p[0] for p, _ in CASES} == set(BASE)


def test_every_leaf_refuses_a_wrong_type_naming_its_key():
    failures = []
    for path, value in CASES:
        for bad in wrong_types(value):
            message = refusal(path, bad)
            if message is None or not _names_key(message, path):
                failures.append(f"{dotted(path)} = {bad!r}: {message or 'accepted'}")
    assert failures == []


def test_every_number_is_bounded():
    """Each number refuses some out-of-range value, naming its key; UNBOUNDED ones refuse nan."""
    failures = []
    for path, value in CASES:
        candidates = out_of_range(value)
        if not candidates:
            continue
        refused = [bad for bad in candidates
                   if (message := refusal(path, bad)) is not None and _names_key(message, path)]
        if pattern(path) in UNBOUNDED:
            if isinstance(value, float) and float("nan") not in refused and not any(
                    bad != bad for bad in refused):
                failures.append(f"{dotted(path)}: accepts nan")
        elif not refused:
            failures.append(f"{dotted(path)}: accepts all of {candidates}")
    assert failures == []


def test_unbounded_list_is_not_stale():
    patterns = {pattern(p) for p, v in CASES if out_of_range(v)}
    assert sorted(set(UNBOUNDED) - patterns) == []


def catalogue_counts() -> dict[str, int]:
    wrong = sum(len(wrong_types(v)) for _, v in CASES)
    ranged = sum(len(out_of_range(v)) for p, v in CASES if pattern(p) not in UNBOUNDED)
    return {"leaves": len(CASES), "wrong_type_cases": wrong, "out_of_range_cases": ranged,
            "numbers": sum(1 for _, v in CASES if out_of_range(v))}


if __name__ == "__main__":
    print(catalogue_counts())
