"""`make bench` runs the throughput scripts as they are, with no arguments: each one it names
exists and needs none (a script with a required argument would stop the loop)."""

from __future__ import annotations

import ast
import re

from pipeline.paths import REPO_ROOT


def _bench_scripts() -> list[str]:
    makefile = (REPO_ROOT / "Makefile").read_text()
    match = re.search(r"^THROUGHPUT := ((?:.*\\\n)*.*)$", makefile, re.MULTILINE)
    assert match, "Makefile: no THROUGHPUT list"
    return match.group(1).replace("\\\n", " ").split()


def _required_arguments(source: str) -> list[str]:
    """The argparse arguments of a script that must be given: positional or required=True."""
    required = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "add_argument":
            names = [a.value for a in node.args if isinstance(a, ast.Constant)]
            positional = names and not str(names[0]).startswith("-")
            flagged = any(k.arg == "required" and getattr(k.value, "value", False) is True
                          for k in node.keywords)
            optional_positional = any(k.arg == "nargs" and getattr(k.value, "value", None)
                                      in ("?", "*") for k in node.keywords)
            if flagged or (positional and not optional_positional):
                required.append(str(names[0]))
    return required


def test_make_bench_names_scripts_that_run_without_arguments():
    scripts = _bench_scripts()
    assert "rl_throughput" in scripts
    for name in scripts:
        path = REPO_ROOT / "benchmarks" / f"{name}.py"
        assert path.is_file(), f"Makefile THROUGHPUT: {name} has no benchmarks/{name}.py"
        assert _required_arguments(path.read_text()) == [], f"{name} needs arguments"


def test_the_required_argument_check_sees_them():
    assert _required_arguments((REPO_ROOT / "benchmarks" / "plot_curves.py").read_text()) == [
        "runs", "--out"]
