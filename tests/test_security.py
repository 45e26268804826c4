"""Security defaults (docs/reliability.md): no file a user might
download is unpickled, the embedded Ray cluster runs no dashboard and refuses a client without
its token, and `make ui` serves MLflow on the loopback interface only.

Ray 2.60's core gRPC servers (GCS, raylet, workers) listen on every interface and Ray refuses a
loopback node IP (``services.resolve_ip_for_localhost``), so token auth is what keeps other
machines out; docs/reliability.md, says so.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.paths import REPO_ROOT

SOURCES = [p for folder in ("pipeline", "stages", "benchmarks")
           for p in sorted((REPO_ROOT / folder).rglob("*.py"))]

# calls that unpickle whatever a file holds
UNPICKLERS = {("pickle", "load"), ("pickle", "loads"), ("cloudpickle", "load"),
              ("cloudpickle", "loads"), ("joblib", "load"), ("pd", "read_pickle"),
              ("pandas", "read_pickle"), ("dill", "load")}


def _calls(tree: ast.AST):
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            owner = node.func.value
            name = owner.id if isinstance(owner, ast.Name) else getattr(owner, "attr", None)
            yield node, name, node.func.attr


def _keyword(node: ast.Call, name: str):
    for keyword in node.keywords:
        if keyword.arg == name and isinstance(keyword.value, ast.Constant):
            return keyword.value.value
    return None


def test_every_torch_load_is_weights_only_and_nothing_is_unpickled():
    assert len(SOURCES) > 50
    offences = []
    for path in SOURCES:
        for node, owner, attr in _calls(ast.parse(path.read_text(), str(path))):
            where = f"{path.relative_to(REPO_ROOT)}:{node.lineno}"
            if owner == "torch" and attr == "load" and _keyword(node, "weights_only") is not True:
                offences.append(f"{where}: torch.load without weights_only=True")
            if (owner, attr) in UNPICKLERS:
                offences.append(f"{where}: {owner}.{attr} unpickles its input")
            if owner == "np" and attr == "load" and _keyword(node, "allow_pickle") is True:
                offences.append(f"{where}: np.load(allow_pickle=True)")
    assert offences == []


def test_make_ui_serves_mlflow_on_loopback_only():
    dry_run = subprocess.run(["make", "-n", "ui"], cwd=REPO_ROOT, capture_output=True, text=True,
                             timeout=60, check=True).stdout
    command = next(line for line in dry_run.splitlines() if "mlflow ui" in line)
    assert "--host 127.0.0.1" in command


@pytest.fixture
def embedded_ray():
    import ray

    from pipeline import runtime

    if ray.is_initialized():
        ray.shutdown()
    runtime.init_ray(num_cpus=1)
    yield ray._private.worker.global_worker.node
    runtime.shutdown_ray()


def _the_clusters_token() -> str:
    # where Ray looks, in its order: the variable, the file it names, then ~/.ray/auth_token
    # (written by Ray for any local cluster started without a token, e.g. by an earlier test)
    if os.environ.get("RAY_AUTH_TOKEN"):
        return os.environ["RAY_AUTH_TOKEN"]
    path = os.environ.get("RAY_AUTH_TOKEN_PATH") or Path.home() / ".ray" / "auth_token"
    return Path(path).read_text().strip()


def _join(gcs_address: str, token: str | None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_AUTH")}
    env["HOME"] = str(Path(os.environ.get("TMPDIR", "/tmp")) / "no-ray-home")  # no ~/.ray token
    if token is not None:
        env.update(RAY_AUTH_TOKEN=token, RAY_AUTH_MODE="token")
    code = f"import ray; ray.init(address={gcs_address!r}); print('joined')"
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          timeout=120)


def test_the_embedded_cluster_has_no_dashboard_and_refuses_a_wrong_token(embedded_ray):
    import psutil

    assert not embedded_ray.address_info.get("webui_url")
    ours = [psutil.Process(), *psutil.Process().children(recursive=True)]
    # Ray keeps a minimal dashboard head (usage stats, no web frontend): on loopback if at all
    for process in ours:
        command = process.cmdline()
        if any(part.endswith("dashboard/dashboard.py") for part in command):
            assert "--host=127.0.0.1" in command and "--disable-frontend" in command
    listening = {c.laddr.port for p in ours for c in p.net_connections("inet")
                 if c.status == psutil.CONN_LISTEN}
    assert 8265 not in listening  # the dashboard's port

    token = _the_clusters_token()
    refused = _join(embedded_ray.gcs_address, "f" * len(token))
    assert refused.returncode != 0 and "token" in refused.stderr.lower()
    joined = _join(embedded_ray.gcs_address, token)  # the same client with the right token
    assert joined.returncode == 0 and "joined" in joined.stdout, joined.stderr[-2000:]
