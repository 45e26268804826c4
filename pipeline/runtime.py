"""Runtime defaults: where Ray runs and where MLflow tracks, in one place.

- Ray: an embedded local cluster sized to this machine (or to ``run.num_cpus``), unless
  ``RAY_ADDRESS`` is set, in which case the stage joins that cluster instead.
- MLflow: a sqlite database at the repository root (absolute path, so it does not depend on the
  working directory), unless ``MLFLOW_TRACKING_URI`` is set.

Nothing here writes outside the repository and the system temp dir: Ray keeps its session files
under the temp dir, and the embedded cluster gets a fresh per-process auth token through the
environment instead of Ray's default ``~/.ray/auth_token`` file.
"""

from __future__ import annotations

import logging
import os
import secrets
import socket
import sys
import urllib.error
import urllib.request
from pathlib import Path

from pipeline.paths import REPO_ROOT
from pipeline.sections import NonNegativeInt, PositiveInt, Section


class RunParams(Section):
    """What every stage shares (``params.yaml`` section ``run``)."""

    seed: NonNegativeInt = 0
    """Root seed; every stage derives its own streams from it (numpy SeedSequence spawn keys)."""
    num_cpus: PositiveInt | None = None
    """CPUs for the embedded Ray cluster; null = all of this machine. Ignored with RAY_ADDRESS."""

MLFLOW_DB = REPO_ROOT / "mlflow.db"
MLFLOW_ARTIFACTS = REPO_ROOT / "mlartifacts"
DEFAULT_TRACKING_URI = f"sqlite:///{MLFLOW_DB}"
MLFLOW_EXPERIMENT_KIND = ("mlflow.experimentKind", "custom_model_development")
"""Marks an experiment as model training for MLflow's API and search. MLflow 3.18's UI does not
read it for its landing page (a fresh browser opens ``#/experiments/<id>`` on the GenAI
overview): ``make ui`` prints each experiment's runs-table URL (``pipeline.mlflow_ui``)."""


SERVICE_TIMEOUT_S = 5.0
"""How long a stage waits for a cluster or tracking server named in the environment to answer
before it stops (Ray itself retries its GCS connection for minutes)."""


class ServiceError(RuntimeError):
    """A cluster or server named by the environment does not answer."""


def check_services(ray: bool = True, mlflow: bool = True,
                   timeout: float = SERVICE_TIMEOUT_S) -> None:
    """Before a stage does any work: the cluster of ``RAY_ADDRESS`` and the server of
    ``MLFLOW_TRACKING_URI``, where set, accept a connection within ``timeout`` seconds; else
    ``ServiceError`` naming the variable, its value and what to do."""

    address = ray_address() if ray else None
    if address and address not in ("auto", "local"):
        host, _, port = address.removeprefix("ray://").rpartition(":")
        try:
            socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout).close()
        except (OSError, ValueError) as err:
            raise ServiceError(
                f"RAY_ADDRESS={address!r}: no Ray cluster answers there within {timeout:.0f} s "
                f"({err}); start it (`ray start --head --port PORT`) or unset RAY_ADDRESS to "
                "run on an embedded local cluster") from None
    uri = mlflow_tracking_uri() if mlflow else ""
    if uri.startswith(("http://", "https://")):
        try:
            urllib.request.urlopen(uri.rstrip("/") + "/health", timeout=timeout).close()
        except urllib.error.HTTPError:
            pass  # it answers (an auth proxy, an older server without /health): reachable
        except (OSError, ValueError) as err:
            raise ServiceError(
                f"MLFLOW_TRACKING_URI={uri!r}: no MLflow server answers there within "
                f"{timeout:.0f} s ({getattr(err, 'reason', err)}); start it (`mlflow server "
                "--host 127.0.0.1 --port PORT`) or unset MLFLOW_TRACKING_URI to track into the "
                "project's store (mlflow.db)") from None


def check_services_or_exit(ray: bool = True, mlflow: bool = True) -> None:
    """For stages: ``check_services``, or a one-paragraph error and exit status 2."""

    try:
        check_services(ray=ray, mlflow=mlflow)
    except ServiceError as err:
        print(f"error: unreachable service\n  {err}", file=sys.stderr)
        raise SystemExit(2) from None


def ray_address() -> str | None:
    """The cluster to join, or None for an embedded local one."""
    return os.environ.get("RAY_ADDRESS") or None


def init_ray(num_cpus: int | None = None) -> None:
    """Start (or join) Ray once per process. ``num_cpus`` only sizes an embedded cluster."""
    import ray

    if ray.is_initialized():
        return
    address = ray_address()
    if address is None:
        _give_embedded_cluster_a_token()
        # Ray starts the workers of an embedded cluster at nice 15, which on a shared machine
        # hands their CPU to anything else running; here the workers are the work.
        os.environ.setdefault("RAY_worker_niceness", "0")
        ray.init(
            address="local",
            num_cpus=num_cpus,
            include_dashboard=False,
            logging_level=logging.WARNING,
            log_to_driver=True,
        )
    else:
        # A driver given an explicit address sends the cluster's token only in token mode
        # (Ray does not turn it on by itself for an address); keep auth on when a token is given.
        if os.environ.get("RAY_AUTH_TOKEN") or os.environ.get("RAY_AUTH_TOKEN_PATH"):
            os.environ.setdefault("RAY_AUTH_MODE", "token")
        ray.init(address=address, logging_level=logging.WARNING)


def shutdown_ray() -> None:
    import ray

    if ray.is_initialized():
        ray.shutdown()


def _give_embedded_cluster_a_token() -> None:
    # Ray >= 2.5x turns token auth on for local clusters and, lacking a token, writes one to
    # ~/.ray/auth_token. A token in the environment keeps auth on (never disable it: anyone who
    # reaches the ports could run code) and is inherited by the workers Ray spawns.
    has_token = (
        os.environ.get("RAY_AUTH_TOKEN")
        or os.environ.get("RAY_AUTH_TOKEN_PATH")
        or (Path.home() / ".ray" / "auth_token").exists()
    )
    if not has_token:
        os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)


def mlflow_tracking_uri() -> str:
    """``MLFLOW_TRACKING_URI`` if set, else the project's sqlite store at the repo root.

    Read at every call (tests and users may set it after import). ``mlflow.set_tracking_uri``
    exports the variable itself, so after ``init_mlflow`` it may hold our own default again.
    """
    return os.environ.get("MLFLOW_TRACKING_URI") or DEFAULT_TRACKING_URI


def artifact_location(uri: str) -> str | None:
    """Where a new experiment of the store ``uri`` keeps its artifacts: a sqlite store beside
    its database file (``mlartifacts/``; the project's store: at the repo root), any other
    store (a server) where it decides. MLflow's own default for a file-based store is
    ``./mlruns`` in whatever directory the process happens to run in."""
    if uri == DEFAULT_TRACKING_URI:
        return MLFLOW_ARTIFACTS.as_uri()
    if uri.startswith("sqlite:///"):
        return (Path(uri.removeprefix("sqlite:///")).resolve().parent / "mlartifacts").as_uri()
    return None


def init_mlflow(experiment: str) -> str:
    """Point MLflow at the project's store and select (creating if needed) ``experiment``.

    Artifacts of a new experiment go where ``artifact_location`` says. Returns the experiment id.
    """
    import mlflow

    uri = mlflow_tracking_uri()
    mlflow.set_tracking_uri(uri)
    existing = mlflow.get_experiment_by_name(experiment)
    if existing is not None:
        experiment_id = existing.experiment_id
    else:
        experiment_id = mlflow.create_experiment(experiment, artifact_location=artifact_location(uri))
    mlflow.MlflowClient().set_experiment_tag(experiment_id, *MLFLOW_EXPERIMENT_KIND)
    mlflow.set_experiment(experiment_id=experiment_id)
    return experiment_id
