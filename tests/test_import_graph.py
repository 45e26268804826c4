"""Dependencies flow one way: the import graph of ``pipeline/`` and ``stages/`` has no circle.

The graph is read from the source (``ast``), imports inside function bodies included, so a
deferred import cannot hide a loop. ``from a import b`` counts as an edge to ``a.b`` when that is
a module of the project, else to ``a``; a package's ``__init__`` is the node of its name.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
ROOTS = ("pipeline", "stages")


def project_modules() -> dict[str, Path]:
    modules = {}
    for root in ROOTS:
        for path in sorted((REPO / root).rglob("*.py")):
            parts = list(path.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join(parts)] = path
    return modules


def imported(node: ast.AST, package: str, modules: dict[str, Path]) -> set[str]:
    """The project modules an ``import`` statement in ``package`` runs: the one it names
    (``from a import b``: ``a.b`` when that is a module, else ``a``) and the ``__init__`` of every
    package above it that the importer is not inside (Python runs those first); nothing for
    other statements."""
    if isinstance(node, ast.Import):
        targets = [alias.name for alias in node.names]
    elif isinstance(node, ast.ImportFrom):
        base = node.module or ""
        if node.level:
            anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
            base = ".".join([*anchor, *([base] if base else [])])
        targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base
                   for alias in node.names]
    else:
        return set()
    found = set()
    for target in targets:
        parts = target.split(".")
        prefixes = [".".join(parts[:i]) for i in range(len(parts), 0, -1)]
        runs = [prefix for prefix in prefixes if prefix in modules]
        found.update(runs[:1])
        found.update(p for p in runs[1:] if not (package == p or package.startswith(p + ".")))
    return found


def package_of(name: str, path: Path) -> str:
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


def imports_of(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules ``name`` imports anywhere in its file, function bodies included."""
    tree = ast.parse(path.read_text(), str(path))
    found = set().union(*(imported(node, package_of(name, path), modules) for node in ast.walk(tree)))
    return found - {name}


def import_graph() -> dict[str, set[str]]:
    modules = project_modules()
    return {name: imports_of(name, path, modules) for name, path in modules.items()}


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for succ in sorted(graph[node]):
            if succ not in index:
                visit(succ)
                low[node] = min(low[node], low[succ])
            elif succ in on_stack:
                low[node] = min(low[node], index[succ])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def test_the_graph_is_read_with_function_body_imports():
    graph = import_graph()
    # stages import the library; config composes the layers' params sections
    assert "pipeline.config" in graph["stages.rl"]
    assert "pipeline.envs.params" in graph["pipeline.config"]


def test_a_circle_is_found():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_circles():
    found = circles(import_graph())
    if found:
        graph = import_graph()
        lines = []
        for component in found:
            members = set(component)
            lines.append(f"{len(component)} modules: " + "; ".join(
                f"{m} -> {', '.join(sorted(graph[m] & members))}" for m in component))
        pytest.fail("import circles:\n" + "\n".join(lines))


HEAVY = {"ray", "torch", "mlflow", "matplotlib", "sklearn", "imageio", "tqdm", "mujoco",
         "gymnasium_robotics", "farama_notifications"}
"""Third-party packages a function may import where it needs them: each costs seconds or
hundreds of MB at import, and most stages or processes never reach the function."""


def modules_config_imports() -> set[str]:
    """``pipeline.config`` and what it imports at module level, transitively: every stage and
    test loads these to read the parameters, so they must stay light."""
    modules = project_modules()

    def top_level(name: str) -> set[str]:
        body = ast.parse(modules[name].read_text()).body
        return set().union(*(imported(node, package_of(name, modules[name]), modules)
                             for node in body))

    light, todo = set(), ["pipeline.config"]
    while todo:
        name = todo.pop()
        if name not in light:
            light.add(name)
            todo.extend(top_level(name) - light)
    return light


def test_imports_inside_functions_only_defer_what_is_heavy():
    """An import inside a function defers a heavy package (``HEAVY``), or a module of the project
    where the importer must stay light (what ``pipeline.config`` loads, and the stages, which
    answer ``--help`` and bad parameters before Ray or torch load), or says why on its line."""
    light = modules_config_imports()
    offenders = []
    for name, path in project_modules().items():
        lines = path.read_text().splitlines()
        for function in ast.walk(ast.parse("\n".join(lines))):
            if not isinstance(function, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(function):
                if not isinstance(node, (ast.Import, ast.ImportFrom)):
                    continue
                module = node.module if isinstance(node, ast.ImportFrom) else node.names[0].name
                if module.split(".")[0] in HEAVY or "#" in lines[node.lineno - 1]:
                    continue
                if module.startswith("pipeline") and (name in light or name.startswith("stages")):
                    continue
                offenders.append(f"{path.relative_to(REPO)}:{node.lineno} imports {module}")
    assert not offenders, "imports inside functions that defer nothing heavy:\n" + "\n".join(offenders)


def test_what_pipeline_config_loads_is_light():
    assert {"pipeline.rl.methods.reskill", "pipeline.rl.params"} <= modules_config_imports()
    assert not {"pipeline.rl.sweep.run", "pipeline.rl.algorithms.sac"} & modules_config_imports()


def test_reading_the_parameters_loads_no_ray_torch_or_mlflow():
    import subprocess
    import sys

    code = ("import sys, pipeline.config; pipeline.config.load_params(); "
            "print(sorted(m for m in ('ray', 'torch', 'mlflow') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"
